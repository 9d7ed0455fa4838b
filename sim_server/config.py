"""Frozen configs of the district simulator (one per component; ``dataclasses.asdict`` -> JSON beside results).

Units: metres, seconds, kilograms, newtons; frames: the district frame of docs/DESIGN.md (origin at the district's
south-west corner, x east, y north, z up). Every env lives in its own district, placed at its own offset in one shared
PyBullet world; all values here are in the env's own district frame.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from protocol.layout import DEFAULT_GRID_N, INLET_SPEED_RANGE_MS
from sim_server.forecast import ForecastConfig

WIND_MODES = ("none", "random", "headwind")
PERCEPTION_MODES = ("oracle", "camera")
WIND_SOURCES = ("none", "uniform", "field", "cfd_pool")


@dataclass(frozen=True)
class DroneConfig:
    """DJI Mavic 2 Pro class quadrotor as a point mass with a bounded airspeed controller (sim_server/dynamics.py).

    The horizontal action sets the desired AIRSPEED velocity ``a_xy * top_airspeed_ms`` (|a_xy| <= 1); thrust is
    limited to ``thrust_margin`` x the drag at top airspeed, so the still-air top speed is ``top_airspeed_ms``, a
    tailwind adds to the ground speed, and a headwind stronger than ``top_airspeed_ms`` pushes the drone back.
    """

    mass_kg: float = 0.907
    top_airspeed_ms: float = 13.4          # 30 mph (paper Sec. 4.1)
    max_climb_ms: float = 5.0              # vertical speed limit (Mavic 2: 5 m/s ascent)
    drag_area_m2: float = 0.06             # Cd * A; drag at 13.4 m/s = 6.44 N (a ~36 deg tilt)
    air_density_kgm3: float = 1.196        # as the paper's CFD (Sec. 4.4)
    thrust_margin: float = 1.25            # horizontal thrust limit / drag at top airspeed
    max_vertical_thrust_g: float = 2.0     # vertical thrust limit in units of m g
    kp_xy_per_s: float = 2.0               # horizontal airspeed loop gain (time constant 0.5 s)
    kp_z_per_s: float = 3.0                # vertical speed loop gain
    radius_m: float = 0.25                 # collision sphere (0.32 x 0.24 m frame + props)
    ceiling_m: float = 61.0                # 200 ft; enforced by the controller as a geofence
    floor_m: float = 2.0                   # lowest altitude the controller allows (geofence)
    geofence_gain_per_s: float = 1.0       # |v_z| allowed = gain * distance to the fence


@dataclass(frozen=True)
class RewardConfig:
    """Paper Eq. 4-11. ``w_*`` are the beta weights (uniform = all 1.0; the paper's sum(beta)=1 normalisation is
    a global factor 1/6, i.e. ``scale=1/6``). See sim_server/reward.py for the exact definitions."""

    w_distance: float = 1.0
    w_target: float = 1.0
    w_wind: float = 1.0
    w_collision: float = 1.0
    w_stuck: float = 1.0
    w_timeout: float = 1.0
    w_time: float = 1.0
    scale: float = 1.0
    distance_gain: float = 100.0        # Eq. 5 factor
    target_reward: float = 10.0         # Eq. 6
    wind_reward: float = 10.0           # Eq. 7
    collision_penalty: float = -10.0    # Eq. 8 (also applied for leaving the district)
    stuck_coef: float = -0.1            # Eq. 9: stuck_coef * min(dis_wind, stuck_dis_cap_m) / 20 per step
    stuck_dis_cap_m: float = 20.0
    timeout_penalty: float = -10.0      # Eq. 10
    time_penalty: float = -0.001        # Eq. 11, per step
    strong_wind_frac: float = 0.75      # strong wind zone: local |U| >= frac * top airspeed (10.05 m/s)
    target_radius_m: float = 10.0       # success: 3D distance to the target below this


@dataclass(frozen=True)
class PerceptionConfig:
    """Front camera (yaw along the horizontal velocity when faster than ``yaw_min_speed_ms``, otherwise kept;
    initialised towards the target) and the 3-nearest-visible-building perception (sim_server/perception.py)."""

    mode: str = "oracle"                 # "oracle" | "camera"
    hfov_deg: float = 77.0               # horizontal field of view
    max_range_m: float = 300.0           # camera far plane; buildings beyond are not seen
    n_rays: int = 48                     # oracle 2D ray fan over the FOV (1.6 deg apart)
    n_buildings: int = 3
    width_px: int = 64
    height_px: int = 48
    near_m: float = 0.5
    yaw_min_speed_ms: float = 1.0
    footprint_prior_m: float = 59.4      # camera mode: prior footprint side (mean of 40-79 m)
    min_side_m: float = 39.6             # camera mode: smallest building side (shorter visible extents = clipped)
    height_prior_m: float = 91.5         # camera mode: prior height when the roof is out of view (mean 61-122 m)
    min_pixels: int = 4                  # camera mode: smallest 2D box kept


@dataclass(frozen=True)
class TaskConfig:
    """Curriculum phase settings (paper Sec. 4.3), applied at each env's next reset (``DistrictVecEnv.set_task``).

    wind_mode: "none" (phase 1), "random" (phase 2/4: direction U(0, 360) deg, speed U(speed_range_ms)),
    "headwind" (phase 3: blowing from the target towards the start, +- ``headwind_jitter_deg``).
    retry_on_timeout: after a timeout the same env is retried with layout, wind, target and the drone's state
    (position, velocity, strong-wind memory) retained, at most ``max_retries`` times in a row.
    stuck_penalty: enable Eq. 9. max_episode_s: time limit (timeout -> Eq. 10, truncation for PPO).
    """

    wind_mode: str = "random"
    speed_range_ms: tuple[float, float] = INLET_SPEED_RANGE_MS
    retry_on_timeout: bool = False
    stuck_penalty: bool = False
    max_episode_s: float = 180.0
    headwind_jitter_deg: float = 15.0
    max_retries: int = 3

    def __post_init__(self) -> None:
        if self.wind_mode not in WIND_MODES:
            raise ValueError(f"TaskConfig.wind_mode: {self.wind_mode!r} is not one of {WIND_MODES}")
        lo, hi = self.speed_range_ms
        object.__setattr__(self, "speed_range_ms", (float(lo), float(hi)))
        if not (0.0 <= lo <= hi):
            raise ValueError(f"TaskConfig.speed_range_ms: need 0 <= lo <= hi, got {self.speed_range_ms}")
        if not self.max_episode_s > 0:
            raise ValueError(f"TaskConfig.max_episode_s: must be > 0, got {self.max_episode_s}")


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator. ``control_hz`` / ``physics_hz`` fix the step: one env step (one action) is
    ``physics_hz / control_hz`` PyBullet steps (default 5 Hz control, 40 Hz physics: 8 substeps, 0.2 s per action,
    a 914 m crossing at top speed is ~340 steps).

    Layouts: ``layout_file`` (one DESIGN.md JSON for every env) or ``random_layout(seed)`` with seeds drawn from
    ``[layout_seed0, layout_seed0 + n_layouts)``: a finite pool, because pybullet cannot free a collision shape,
    so each distinct district's body is built once and parked when unused (~32 KB and ~0.075 us per physics step
    per parked district); layouts are cached (``layout_cache`` entries).
    Heights missing in a layout file default to ``default_height_m`` (taller than the ceiling, so that visibility
    stays 2D). ``wind_source`` builds the default wind source when ``DistrictVecEnv(cfg, wind=None)``:
    "none" | "uniform" | "field" (``wind_field_file``, an npz with Ux, Uy, dx_m for the ``layout_file``) |
    "cfd_pool" (the OpenFOAM fields of ``cfd_pool_file``, ``sim_server.cfd_pool``).
    ``cfd_pool_file``: layouts are drawn from that pool of CFD cases (each at ``cfd_pool_symmetries`` of its D4
    symmetries) and each episode's wind direction is its case's; with ``wind_source="cfd_pool"`` it also flies
    their OpenFOAM fields (any other source, e.g. the wind service, computes its own field for those layouts).
    ``cfd_pool_env_fraction`` < 1 keeps the pool to the first ``round(f * num_envs)`` envs (at least one, and at
    least one env left off it): the others draw random layouts and fly the wind source passed to the env (e.g. the
    wind service), side by side.
    """

    num_envs: int = 64
    seed: int = 0
    control_hz: float = 5.0
    physics_hz: float = 40.0
    layout_file: str | None = None
    env_layout_files: tuple[str, ...] = ()   # env i flies env_layout_files[i % len] (overrides layout_file)
    layout_seed0: int = 0
    n_layouts: int = 1024
    layout_cache: int = 1024
    default_height_m: float = 100.0
    wind_source: str = "uniform"
    wind_field_file: str | None = None
    cfd_pool_file: str | None = None
    cfd_pool_symmetries: int = 8
    cfd_pool_env_fraction: float = 1.0  # share of the envs on the pool (the rest: random layouts, other wind)
    wind_grid_n: int = DEFAULT_GRID_N
    spawn_margin_m: float = 15.0        # spawn/target this far inside the district edge
    spawn_clearance_m: float = 8.0      # and at least this far from any building
    spawn_min_clearance_m: float = 3.0  # where no point is that clear (street grids): street mouths this clear
    spawn_alt_range_m: tuple[float, float] = (10.0, 50.0)
    device: str = "cpu"
    workers: int = 1                    # DistrictVecEnv worker processes (sim_server/workers.py); 1 = in-process
    drone: DroneConfig = field(default_factory=DroneConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    forecast: ForecastConfig = field(default_factory=ForecastConfig)   # the "forecast" observation (off: 87 values)

    def __post_init__(self) -> None:
        n_sub = self.physics_hz / self.control_hz
        if abs(n_sub - round(n_sub)) > 1e-9 or round(n_sub) < 1:
            raise ValueError(f"SimConfig: physics_hz / control_hz must be a positive integer, got {n_sub}")
        if self.num_envs < 1:
            raise ValueError(f"SimConfig.num_envs: must be >= 1, got {self.num_envs}")
        if self.env_layout_files and self.workers > 1:
            raise ValueError("SimConfig.env_layout_files assigns layouts by global env id; use workers=1 with it")
        if self.wind_source not in WIND_SOURCES:
            raise ValueError(f"SimConfig.wind_source: {self.wind_source!r} is not one of {WIND_SOURCES}")
        if self.perception.mode not in PERCEPTION_MODES:
            raise ValueError(f"PerceptionConfig.mode: {self.perception.mode!r} is not one of {PERCEPTION_MODES}")
        if self.wind_source == "cfd_pool" and not self.cfd_pool_file:
            raise ValueError("SimConfig: wind_source='cfd_pool' needs cfd_pool_file (python -m wind_server.data.pool)")
        if self.cfd_pool_file and (self.layout_file or self.env_layout_files):
            raise ValueError("SimConfig: cfd_pool_file draws the layouts; drop layout_file / env_layout_files")
        if not 1 <= self.cfd_pool_symmetries <= 8:
            raise ValueError(f"SimConfig.cfd_pool_symmetries: must be in 1..8, got {self.cfd_pool_symmetries}")
        if not 0.0 < self.cfd_pool_env_fraction <= 1.0:
            raise ValueError("SimConfig.cfd_pool_env_fraction: must be in (0, 1], got "
                             f"{self.cfd_pool_env_fraction}")
        if self.cfd_pool_env_fraction < 1.0 and not self.cfd_pool_file:
            raise ValueError("SimConfig: cfd_pool_env_fraction < 1 needs cfd_pool_file (python -m wind_server.data.pool)")
        if self.forecast.enabled and self.workers > 1:
            raise ValueError("SimConfig: the forecast observation asks the wind server from the trainer's process; "
                             "use workers=1 with forecast.enabled")
        if self.wind_source == "field" and not self.wind_field_file:
            raise ValueError("SimConfig: wind_source='field' needs wind_field_file (an npz with Ux, Uy, dx_m)")

    def pool_envs(self, num_envs: int | None = None) -> int:
        """How many envs (the first ones) draw their layouts from the CFD pool; 0 without a pool."""
        n = int(num_envs if num_envs is not None else self.num_envs)
        if not self.cfd_pool_file:
            return 0
        if self.cfd_pool_env_fraction >= 1.0:
            return n
        return max(1, min(n - 1, round(self.cfd_pool_env_fraction * n)))   # a split keeps an env on each side

    @property
    def substeps(self) -> int:
        return int(round(self.physics_hz / self.control_hz))

    @property
    def dt_control_s(self) -> float:
        return 1.0 / self.control_hz

    @property
    def dt_physics_s(self) -> float:
        return 1.0 / self.physics_hz

    def max_episode_steps(self, task: TaskConfig | None = None) -> int:
        t = task or self.task
        return int(math.ceil(t.max_episode_s * self.control_hz))

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> "SimConfig":
        """Inverse of ``dataclasses.asdict`` (nested configs rebuilt)."""
        subs = {"drone": DroneConfig, "reward": RewardConfig, "perception": PerceptionConfig, "task": TaskConfig,
                "forecast": ForecastConfig}
        kw: dict[str, Any] = {}
        names = {f.name for f in fields(SimConfig)}
        for k, v in d.items():
            if k not in names:
                raise ValueError(f"SimConfig: unknown key {k!r}")
            if k in subs and isinstance(v, dict):
                v = subs[k](**{kk: tuple(vv) if isinstance(vv, list) else vv for kk, vv in v.items()})
            elif isinstance(v, list):
                v = tuple(v)
            kw[k] = v
        return SimConfig(**kw)


def with_overrides(cfg: SimConfig, **kw: Any) -> SimConfig:
    """``dataclasses.replace`` shorthand (configs are frozen)."""
    return replace(cfg, **kw)
