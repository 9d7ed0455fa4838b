"""The ``forecast`` observation: what a deployed drone knows beside the paper's 87 values.

A search-and-rescue drone has the building map (public city data) and a weather report of the inlet wind, so it
can run the surrogate on board: its forecast of the district's wind. It never has the field it actually flies.
This module builds, per env and control step, an egocentric block of values from those:

Index range (P = ``patch_cells``, H = ``history_steps``) | content | normalisation
---------------------------------------------------------|---------|--------------
0 .. 2P^2-1   | the forecast wind (u, v) at a P x P patch of points around the drone, spaced ``cell_m``, in the   | / top airspeed
              | target frame (x' from the drone towards the target, y' to its left); point (r, c) lies at         |
              | x' = (c - (P-1)/2) cell_m, y' = (r - (P-1)/2) cell_m; order [u' patch row-major, v' patch]       |
2P^2 .. 3P^2-1 | the map's occupancy at the same points: 1 inside a building footprint or outside the district,  | 0 / 1
              | else 0                                                                                          |
3P^2 .. 3P^2+2H-1 | the felt wind: the wind drift of the last H control steps (newest first), target frame        | / top airspeed
3P^2+2H .. +2 | the weather report: inlet speed, and the report's direction (cos, sin) in the target frame       | / top airspeed, 1
+3 .. +P^2+7  | (``route``) the cost-to-go to the target, planned in the forecast and the map, at the patch      | see
              | points relative to the drone's; the plan's look-ahead direction (x', y'); the plan's command     | forecast_route.py
              | (the map planner's action: airspeed x, y, climb, the simulator's action frame)                   |

The report is the true inlet off by ``error_deg`` of direction and ``error_pct`` of speed, the signs drawn per
episode from a seeded stream of its own (``report_inlet``; the same rule as ``benchmarks.pilot_specs``), so a
paper-87 run's random draws are untouched. The forecast field comes from a ``Forecaster``: the wind server's
surrogate for the reported inlet (``ServedForecaster``; the deployment condition), or a local model (tests).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from protocol.layout import Layout, WindCondition
from protocol.schemas import WindField

if TYPE_CHECKING:
    from sim_server.wind import WindGrid

FORECAST_STREAM = 0x464F5245   # "FORE": second entropy word of the report-error stream
FORECAST_KEY = "forecast"      # the observation TensorDict's (N, ForecastConfig.dim) group
PRIVILEGED_KEY = "privileged"  # (N, ForecastConfig.privileged_dim): the critic's, never the actor's


@dataclass(frozen=True)
class ForecastConfig:
    """The forecast observation (off by default: the paper's 87 values alone)."""

    enabled: bool = False
    patch_cells: int = 11            # P: an odd number of points per side
    cell_m: float = 20.0             # their spacing: 11 x 20 m covers 200 m around the drone
    history_steps: int = 8           # H: felt-wind samples (1.6 s at 5 Hz)
    error_deg: float = 10.0          # the weather report's direction error (+- this, sign drawn per episode)
    error_pct: float = 15.0          # and speed error, percent
    route: bool = True               # the route block: cost-to-go patch and look-ahead, planned in the forecast
    route_cell_m: float = 4.0        # its planning grid (the map planner's, trainer/expert.py)
    # the critic's privileged group: the field FLOWN on the same patch (u, v, target frame, / top airspeed), for an
    # asymmetric actor-critic; the pilot's own groups never hold it (trainer.config.TrainConfig.critic_obs_groups)
    true_patch: bool = False

    def __post_init__(self) -> None:
        if self.patch_cells < 1 or self.patch_cells % 2 == 0:
            raise ValueError(f"ForecastConfig.patch_cells: need an odd number >= 1, got {self.patch_cells}")
        if not self.cell_m > 0 or self.history_steps < 1 or not self.route_cell_m > 0:
            raise ValueError(f"ForecastConfig: need cell_m > 0 and history_steps >= 1, got {self}")
        if not (0.0 <= self.error_deg <= 180.0 and 0.0 <= self.error_pct < 100.0):
            raise ValueError(f"ForecastConfig: need 0 <= error_deg <= 180 and 0 <= error_pct < 100, got {self}")

    @property
    def dim(self) -> int:
        p2 = self.patch_cells ** 2
        return 3 * p2 + 2 * self.history_steps + 3 + (p2 + 5 if self.route else 0)

    @property
    def privileged_dim(self) -> int:
        """Width of the critic's privileged group (0 without ``true_patch``)."""
        return 2 * self.patch_cells ** 2 if self.true_patch else 0


Forecaster = Callable[[Layout, WindCondition], "WindField | None"]
"""``forecaster(layout, reported_inlet) -> WindField`` (None: still air)."""


def parse_forecast_error(text: str) -> tuple[float, float]:
    """``"10,15"`` (``--forecast-error DEG,PCT``) -> (10.0, 15.0); raises ValueError saying what is expected."""
    parts = text.split(",")
    try:
        deg, pct = (float(p) for p in parts) if len(parts) == 2 else (float("nan"), float("nan"))
    except ValueError:
        deg = pct = float("nan")
    if not (0.0 <= deg <= 180.0 and 0.0 <= pct < 100.0):
        raise ValueError(f"expected DEG,PCT with 0 <= DEG <= 180 and 0 <= PCT < 100 (e.g. 10,15), got {text!r}")
    return deg, pct


def report_inlet(wind: WindCondition, signs: np.ndarray, error_deg: float, error_pct: float) -> WindCondition:
    """The weather report of inlet ``wind``: direction off by ``signs[0] * error_deg``, speed by
    ``signs[1] * error_pct`` percent (signs +-1); the inlet itself for (0, 0)."""
    if error_deg == 0.0 and error_pct == 0.0:
        return WindCondition(wind.angle_deg, wind.speed_ms)
    return WindCondition((wind.angle_deg + float(signs[0]) * error_deg) % 360.0,
                         wind.speed_ms * (1.0 + float(signs[1]) * error_pct / 100.0))


class ServedForecaster:
    """The wind server's forecast: ``client.solve(layout, reported inlet, model)`` (``protocol.client.WindClient``)."""

    def __init__(self, client: object, model: str = "surrogate") -> None:
        self.client, self.model = client, model

    def __call__(self, layout: Layout, wind: WindCondition) -> WindField | None:
        if wind.speed_ms <= 0.0:
            return None
        return self.client.solve(layout, wind, model=self.model)  # type: ignore[attr-defined]


class ScenarioForecaster:
    """Fixed forecasts per (layout, flown inlet): a benchmark's cases, each with the forecast its weather report
    gives (``flight.scenario.Scenario.plan_field``, whose ``wind`` is the report). Use with a zero report error:
    the env asks with the flown inlet, and the forecast's own inlet becomes the observation's report."""

    def __init__(self, items: list[tuple[Layout, WindCondition, WindField]]) -> None:
        """``items``: (layout, the inlet flown, the forecast read) per case."""
        self._by: dict[tuple[int, float, float], WindField] = {}
        for layout, flown, field in items:
            if field.wind is None:
                raise ValueError("ScenarioForecaster: every forecast needs its report (WindField.wind)")
            self._by.setdefault((id(layout), *self._key(flown)), field)

    @staticmethod
    def _key(w: WindCondition) -> tuple[float, float]:
        return round(w.angle_deg % 360.0, 6), round(w.speed_ms, 6)

    def __call__(self, layout: Layout, wind: WindCondition) -> WindField | None:
        f = self._by.get((id(layout), *self._key(wind)))
        if f is None:
            raise KeyError(f"ScenarioForecaster: no forecast for this layout at inlet {wind}; give every scenario "
                           "its forecast (Scenario.plan_field)")
        return f


def calm_forecaster(layout: Layout, wind: WindCondition) -> WindField | None:
    """The forecaster of still air (phase 1): every report is calm, so it is never asked for a field."""
    if wind.speed_ms > 0.0:
        raise RuntimeError(f"calm_forecaster asked for a forecast of {wind}: a windy episode needs a real forecaster "
                           "(the wind server's: ServedForecaster)")
    return None


def patch_offsets(cfg: ForecastConfig) -> tuple[np.ndarray, np.ndarray]:
    """(P*P,) x' and y' offsets (m, target frame) of the patch points, row-major (row = y', column = x')."""
    k = (np.arange(cfg.patch_cells) - (cfg.patch_cells - 1) / 2) * cfg.cell_m
    yy, xx = np.meshgrid(k, k, indexing="ij")
    return xx.reshape(-1), yy.reshape(-1)


def occupancy(px: np.ndarray, py: np.ndarray, rects: np.ndarray, valid: np.ndarray, size_m: np.ndarray
              ) -> np.ndarray:
    """(N, K) 1.0 where point (px, py) (N, K) lies in a valid footprint of its env (rects (N, B, 4) [xmin, ymin,
    xmax, ymax], valid (N, B)) or outside the district [0, size_m], else 0.0."""
    x, y = px[:, :, None], py[:, :, None]
    r = rects[:, None, :, :]
    inside = (x >= r[..., 0]) & (x <= r[..., 2]) & (y >= r[..., 1]) & (y <= r[..., 3]) & valid[:, None, :]
    out = (px < 0) | (py < 0) | (px > size_m[:, None]) | (py > size_m[:, None])
    return (inside.any(axis=2) | out).astype(np.float32)


def to_target_frame(vx: np.ndarray, vy: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame vectors (..., K) into the target frame of ``heading`` (N,) rad (x' along it, y' to its left)."""
    c, s = np.cos(heading), np.sin(heading)
    if vx.ndim == 2:
        c, s = c[:, None], s[:, None]
    return c * vx + s * vy, -s * vx + c * vy


class ForecastState:
    """The N envs' forecasts, reports and felt-wind histories, shaped (num_envs, ...); ``observe`` builds the block.

    ``install(i, layout, wind)`` at each new episode (draws the report, asks the forecaster, clears the history);
    ``push(drift_ms)`` after each control step."""

    def __init__(self, cfg: ForecastConfig, num_envs: int, forecaster: Forecaster, seed: int, grid_n: int,
                 top_speed_ms: float, max_climb_ms: float) -> None:
        from sim_server.forecast_route import RouteGuide
        from sim_server.route import RouteConfig
        from sim_server.wind import WindGrid

        self.cfg, self.n, self.forecaster = cfg, int(num_envs), forecaster
        self.rng = np.random.default_rng((int(seed), FORECAST_STREAM))
        self.grid = WindGrid(self.n, grid_n)
        self.reports: list[WindCondition | None] = [None] * self.n
        self.fields: list[WindField | None] = [None] * self.n
        self.history = np.zeros((self.n, cfg.history_steps, 2))
        self.ox, self.oy = patch_offsets(cfg)
        self.route = (RouteGuide(self.n, RouteConfig(cell_m=cfg.route_cell_m), top_speed_ms, max_climb_ms)
                      if cfg.route else None)

    def install(self, i: int, layout: Layout, wind: WindCondition) -> None:
        signs = self.rng.choice([-1.0, 1.0], size=2)
        rep = report_inlet(wind, signs, self.cfg.error_deg, self.cfg.error_pct)
        field = self.forecaster(layout, rep) if rep.speed_ms > 0.0 else None
        if field is not None and field.wind is not None:
            rep = field.wind        # the inlet the forecast was made for is the report (a scenario's own forecast)
        self.reports[i], self.fields[i] = rep, field
        self.grid.set_field(i, field, layout.district_size_m)
        self.history[i] = 0.0
        if self.route is not None:
            self.route.set_scene(i, layout.buildings_m, layout.district_size_m,
                                 None if field is None else field.ux, None if field is None else field.uy)

    def push(self, drift_ms: np.ndarray) -> None:
        """Add this step's wind drift (N, 3) world frame (x, y used) as the newest sample."""
        self.history[:, 1:] = self.history[:, :-1]
        self.history[:, 0] = drift_ms[:, :2]

    def observe(self, pos_m: np.ndarray, target_m: np.ndarray, rects: np.ndarray, valid: np.ndarray,
                size_m: np.ndarray, top_speed_ms: float, flown: WindGrid | None = None) -> np.ndarray:
        """(N, cfg.dim + cfg.privileged_dim) float32 block (module docstring) for drones at ``pos_m`` (N, 3) flying
        to ``target_m``; with ``cfg.true_patch``, the critic's privileged patch of ``flown`` (the env's own
        ``sim_server.wind.WindGrid``) follows the pilot's ``cfg.dim`` values."""
        d = target_m[:, :2] - pos_m[:, :2]
        heading = np.arctan2(d[:, 1], d[:, 0])
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        px = pos_m[:, :1] + c * self.ox[None, :] - s * self.oy[None, :]      # patch points, world frame (N, K)
        py = pos_m[:, 1:2] + s * self.ox[None, :] + c * self.oy[None, :]
        ux, uy = self.grid.sample_many(px, py)
        u_t, v_t = to_target_frame(ux, uy, heading)
        occ = occupancy(px, py, rects, valid, size_m)
        hx, hy = to_target_frame(self.history[..., 0], self.history[..., 1], heading)
        rep = np.zeros((self.n, 3))
        for i, r in enumerate(self.reports):       # the report is per episode: N scalars, no per-step work
            if r is not None and r.speed_ms > 0.0:
                rep[i] = (r.speed_ms, np.cos(np.radians(r.angle_deg)), np.sin(np.radians(r.angle_deg)))
        rc, rs = to_target_frame(rep[:, 1], rep[:, 2], heading)
        parts = [u_t / top_speed_ms, v_t / top_speed_ms, occ,
                 np.stack([hx, hy], axis=2).reshape(self.n, -1) / top_speed_ms,
                 np.stack([rep[:, 0] / top_speed_ms, rc, rs], axis=1)]
        if self.route is not None:
            radius_m = (self.cfg.patch_cells - 1) / 2 * self.cfg.cell_m or self.cfg.cell_m
            wx, wy = self.grid.sample_many(pos_m[:, :1], pos_m[:, 1:2])      # the forecast at the drone
            parts += list(self.route.observe(px, py, pos_m, target_m, size_m, heading, radius_m,
                                             np.concatenate([wx, wy], axis=1), rects, valid))
        if self.cfg.true_patch:
            if flown is None:
                raise ValueError("ForecastState.observe: ForecastConfig.true_patch needs the field flown (flown=)")
            tx, ty = flown.sample_many(px, py)
            tu, tv = to_target_frame(tx, ty, heading)
            parts += [tu / top_speed_ms, tv / top_speed_ms]
        return np.concatenate(parts, axis=1).astype(np.float32)
