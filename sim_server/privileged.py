"""Privileged state: the ground truth that the policy does not observe, read-only, typed, the same with or without
worker processes (Isaac Lab's privileged observation group is the model).

Who may read it: the planning pilot (``trainer/expert.py``, the DAgger teacher), the evaluation (paths, inlet,
the wind field for pictures) and benchmarks. The policy and the safety filter see only the observation.

* :class:`PrivilegedState` (every step, cheap): positions, velocities, start and target in each env's district
  frame, the district side, the wind at the drone, and ``scene_id``, a per-env counter that changes whenever the
  env gets a new layout or wind field (a retry keeps it).
* :class:`Scene` (per episode, on request): the layout's footprints and heights, the inlet wind and the wind
  field (and, with the forecast observation, the forecast the pilot reads), with content keys (``layout_key``,
  ``field_key``) that are equal for equal layouts / fields in any process, so a consumer can cache work per layout.

``DistrictVecEnv.privileged()`` returns the state after the last step (auto-resets included) and
``DistrictVecEnv.scenes(env_ids)`` the scenes; with ``SimConfig.workers > 1`` the workers send the state with
every step and the scenes when asked.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.array(a, copy=True)
    out.flags.writeable = False
    return out


def content_key(*arrays: np.ndarray) -> int:
    """A 63-bit key of the arrays' bytes (blake2b): equal content gives an equal key in every process."""
    h = hashlib.blake2b(digest_size=8)
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return int.from_bytes(h.digest(), "little") >> 1


@dataclass(frozen=True)
class PrivilegedState:
    """Per-step ground truth of N envs (arrays read-only; district frame, metres, m/s)."""

    pos_w_m: np.ndarray            # (N, 3) drone position
    vel_w_ms: np.ndarray           # (N, 3) drone ground velocity
    start_w_m: np.ndarray          # (N, 3) episode start
    target_w_m: np.ndarray         # (N, 3) episode target
    district_size_m: np.ndarray    # (N,) district side
    wind_at_drone_ms: np.ndarray   # (N, 2) the wind field at the drone (zeros in still air)
    scene_id: np.ndarray           # (N,) int64, changes when the env's layout or wind field changes

    @property
    def num_envs(self) -> int:
        return int(self.pos_w_m.shape[0])

    @staticmethod
    def concat(parts: list["PrivilegedState"]) -> "PrivilegedState":
        """The states of consecutive env slices (worker processes) as one."""
        names = PrivilegedState.__dataclass_fields__
        return PrivilegedState(**{k: _frozen(np.concatenate([getattr(p, k) for p in parts])) for k in names})


@dataclass(frozen=True)
class Scene:
    """One env's current episode scene (arrays read-only)."""

    district_size_m: float
    rects_m: np.ndarray            # (M, 4) building footprints x_min, y_min, x_max, y_max
    heights_m: np.ndarray          # (M,)
    inlet_speed_ms: float          # 0 in still air
    inlet_angle_deg: float         # direction the wind blows towards, degrees from +x
    wind_ux_ms: np.ndarray | None  # (G, G) [iy, ix] the field the drone flies in; None in still air
    wind_uy_ms: np.ndarray | None
    layout_key: int                # content key of (district side, footprints)
    field_key: int                 # content key of the field; 0 in still air
    # the forecast the pilot reads this episode (SimConfig.forecast: the wind server's field for the weather
    # report, on the same grid); None without a forecast observation or for a calm report
    forecast_ux_ms: np.ndarray | None = None
    forecast_uy_ms: np.ndarray | None = None


def state_of(core: Any) -> PrivilegedState:
    """The :class:`PrivilegedState` of a ``sim_server.core.DistrictCore`` (copies)."""
    wx, wy = core.grid.sample(core.pos[:, 0], core.pos[:, 1])
    wind = np.stack([wx, wy], axis=1) * core.grid.active[:, None]
    return PrivilegedState(pos_w_m=_frozen(core.pos), vel_w_ms=_frozen(core.vel), start_w_m=_frozen(core.start),
                           target_w_m=_frozen(core.target), district_size_m=_frozen(core.size_m),
                           wind_at_drone_ms=_frozen(wind), scene_id=_frozen(core.scene_serial))


def scene_of(core: Any, i: int) -> Scene:
    """Env ``i``'s :class:`Scene` of a ``sim_server.core.DistrictCore`` (copies)."""
    valid = core.valid[i]
    rects, heights = core.rects[i][valid], core.heights[i][valid]
    size = float(core.size_m[i])
    w = core.winds[i]
    active = bool(core.grid.active[i])
    ux: np.ndarray | None = None
    uy: np.ndarray | None = None
    field_key = 0
    if active:
        ux, uy = _frozen(core.grid.ux[i]), _frozen(core.grid.uy[i])
        field_key = content_key(ux, uy)
    fc = getattr(core, "forecast", None)
    fux = fuy = None
    if fc is not None and bool(fc.grid.active[i]):
        fux, fuy = _frozen(fc.grid.ux[i]), _frozen(fc.grid.uy[i])
    return Scene(district_size_m=size, rects_m=_frozen(rects), heights_m=_frozen(heights),
                 inlet_speed_ms=float(w.speed_ms) if w is not None and active else 0.0,
                 inlet_angle_deg=float(w.angle_deg) if w is not None and active else 0.0,
                 wind_ux_ms=ux, wind_uy_ms=uy, layout_key=content_key(np.array([size]), rects), field_key=field_key,
                 forecast_ux_ms=fux, forecast_uy_ms=fuy)
