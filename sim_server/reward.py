"""Reward, paper Eq. 4-11, batched; every term returned separately (already multiplied by its weight and scale).

Definitions (per env step t, distances 3D in metres):

* distance (Eq. 5): ``distance_gain * (dis_{t-1} - dis_t) / dis_0`` (positive when approaching; sums to ~100 over
  an episode that reaches the target). dis_0 is the distance at the episode start (or at a retry).
* target (Eq. 6): +10 when ``dis_t < target_radius_m`` (the episode ends with success).
* wind (Eq. 7): +10 on success when the episode had a strong-wind zone to avoid (the straight start-to-target line
  crosses a strong-wind zone) and the drone never entered a strong-wind zone.
* collision (Eq. 8): -10 when the drone touches a building or the ground, or leaves the district (x or y outside
  [0, L], or z above ceiling + 5 m); the episode ends.
* stuck (Eq. 9, only with ``TaskConfig.stuck_penalty``): ``-0.1 * min(dis_wind, 20) / 20`` per step while in a
  strong-wind zone, where dis_wind is the path length (m) flown since entering the current zone: lingering (being
  pushed back and forth, Fig. 9(d)) makes it grow to the full -0.1 per step.
* timeout (Eq. 10): -10 when the step limit is reached without success or crash (a truncation for PPO).
* time (Eq. 11): -0.001 per step.

Strong-wind zone: local wind speed at the drone ``|U| >= strong_wind_frac * top_airspeed`` (default 0.75 x 13.4 =
10.05 m/s): there the drone keeps at most 3.35 m/s of ground speed against the wind.
"""

from __future__ import annotations

import numpy as np

from sim_server.config import RewardConfig

TERMS = ("distance", "target", "wind", "collision", "stuck", "timeout", "time")


def reward_terms(cfg: RewardConfig, *, dis_prev: np.ndarray, dis_now: np.ndarray, dis0: np.ndarray,
                 reached: np.ndarray, crashed: np.ndarray, timeout: np.ndarray, in_strong: np.ndarray,
                 dis_wind_m: np.ndarray, stuck_on: np.ndarray, wind_bonus_ok: np.ndarray,
                 ) -> dict[str, np.ndarray]:
    """(N,) float64 per term; ``stuck_on`` (N,) bool per env (its TaskConfig); ``wind_bonus_ok`` (N,) bool:
    a strong zone was on the direct route and the drone has never entered one."""
    s = cfg.scale
    out = {
        "distance": s * cfg.w_distance * cfg.distance_gain * (dis_prev - dis_now) / np.maximum(dis0, 1e-6),
        "target": s * cfg.w_target * cfg.target_reward * reached,
        "wind": s * cfg.w_wind * cfg.wind_reward * (reached & wind_bonus_ok),
        "collision": s * cfg.w_collision * cfg.collision_penalty * crashed,
        "stuck": s * cfg.w_stuck * cfg.stuck_coef * np.minimum(dis_wind_m, cfg.stuck_dis_cap_m) / 20.0
        * (in_strong & stuck_on),
        "timeout": s * cfg.w_timeout * cfg.timeout_penalty * timeout,
        "time": np.full(dis_now.shape, s * cfg.w_time * cfg.time_penalty),
    }
    return {k: v.astype(np.float64) for k, v in out.items()}
