"""The 87-value observation (paper Sec. 3.4), float32, the ONE place its layout is defined.

Index range | content (all relative to the drone where marked) | normalisation
------------|--------------------------------------------------|--------------
0-71   | 3 buildings x 8 vertices x (x, y, z): vertex - drone position, nearest visible building first,     | / 100 m
       | vertex k = (x max if k&1, y max if k&2, z = height if k&4 else 0); zeros for missing buildings     |
72-74  | target offset: target - drone position (x, y, z)                                                 | / district side L
75-77  | drone ground velocity (vx, vy, vz)                                                               | / top airspeed 13.4 m/s
78-80  | drone position in the district (x, y, z)                                                         | x, y / L; z / ceiling 61 m
81-83  | wind drift: mean ground velocity over the last action minus the commanded velocity                | / top airspeed 13.4 m/s
       | (``v_des_xy`` airspeed command, ``v_des_z`` climb command); in steady wind w this is (w_x, w_y, 0) |
84-86  | most recent strong-wind position (where the drone last stood in |U| >= strong threshold) - drone   | / 100 m
       | position; zeros before the first strong-wind encounter of the episode                             |

Every value is clipped to [-OBS_CLIP, OBS_CLIP]. Beside the 87 values, the vectorised env's observation
TensorDict carries each env's district side in metres (group ``DISTRICT_KEY``, shape (N, 1)): the mission area
is known to the pilot, and the safety filter and the network's edge features need it in metres.
"""

from __future__ import annotations

import numpy as np

OBS_DIM = 87
N_BOX = 3
BOX_SLICE = slice(0, 72)
TARGET_SLICE = slice(72, 75)
VEL_SLICE = slice(75, 78)
POS_SLICE = slice(78, 81)
DRIFT_SLICE = slice(81, 84)
STRONG_SLICE = slice(84, 87)
BOX_SCALE_M = 100.0
STRONG_SCALE_M = 100.0
OBS_CLIP = 10.0
DISTRICT_KEY = "district_m"   # the observation TensorDict's (N, 1) group: each env's district side, metres


def build_observation(*, box_vertices_m: np.ndarray, box_ok: np.ndarray, pos_m: np.ndarray, vel_ms: np.ndarray,
                      target_m: np.ndarray, drift_ms: np.ndarray, strong_pos_m: np.ndarray, has_strong: np.ndarray,
                      district_size_m: np.ndarray, top_speed_ms: float, ceiling_m: float) -> np.ndarray:
    """(N, 87) float32 observation (a fresh array).

    box_vertices_m (N, 3, 8, 3) district frame; box_ok (N, 3); pos_m, vel_ms, target_m, drift_ms, strong_pos_m
    (N, 3); has_strong (N,) bool; district_size_m (N,) metres."""
    n = pos_m.shape[0]
    obs = np.empty((n, OBS_DIM), np.float64)
    rel = (box_vertices_m - pos_m[:, None, None, :]) / BOX_SCALE_M
    rel[~box_ok] = 0.0
    obs[:, BOX_SLICE] = rel.reshape(n, 72)
    L = district_size_m[:, None]
    obs[:, TARGET_SLICE] = (target_m - pos_m) / L
    obs[:, VEL_SLICE] = vel_ms / top_speed_ms
    obs[:, 78] = pos_m[:, 0] / district_size_m
    obs[:, 79] = pos_m[:, 1] / district_size_m
    obs[:, 80] = pos_m[:, 2] / ceiling_m
    obs[:, DRIFT_SLICE] = drift_ms / top_speed_ms
    obs[:, STRONG_SLICE] = np.where(has_strong[:, None], (strong_pos_m - pos_m) / STRONG_SCALE_M, 0.0)
    np.clip(obs, -OBS_CLIP, OBS_CLIP, out=obs)
    return obs.astype(np.float32)
