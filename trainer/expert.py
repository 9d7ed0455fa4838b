"""A privileged planning pilot: the teacher for imitation (trainer/imitation.py) and a reference for evaluation.

The expert sees what the policy does not: the whole layout and the local wind. Per episode it plans, on a
``cell_m`` grid over the district, the cost-to-go to the target from EVERY cell (Dijkstra from the target on the
8-connected grid, ``scipy.sparse.csgraph``), so that it can label any state the student visits (DAgger needs
labels off the expert's own path). Cell cost = length x (1 + ``soft_cost`` x closeness to the nearest building
or district edge inside ``clearance_soft_m``); cells nearer than ``clearance_hard_m`` to a building are blocked
(the narrowest gap between buildings is 9.1 m, so the hard clearance must stay below 4.5 m).

Action (the sim's action space, sim_server/dynamics.py): follow the predecessor chain ``lookahead_m`` towards the
target, fly there at ``cruise_frac`` x top speed (slower in sharp turns and near the target), as an AIRSPEED
command = desired ground velocity - local wind (clipped to the speed limit); climb towards the target altitude.
Batched over envs (one numpy gather per look-ahead hop); plans are cached by (layout, target cell).

A map-informed, non-privileged variant (``plan_fields`` + ``local_wind``): the planner plans in a field it is
GIVEN (the wind server's prediction of the district, an analytic model's, still air) while the drone flies in the env's own field
(the OpenFOAM truth), and it estimates the local wind from that given field at its position ("plan") or from the
drift the drone measures (obs 81-82, "drift") instead of reading the truth ("truth", the privileged default).
It knows only the building map and a predicted wind: what the wind server's promise is worth to a pilot.

A forecast-planning teacher (``plan_forecast``): in an env with the forecast observation, the planner plans in the
forecast THAT EPISODE's pilot reads (``Scene.forecast_ux_ms``, the wind server's field for the weather report) and
corrects for ``local_wind`` ("truth" as a teacher: the wind the student feels; "plan": the forecast at the drone,
which is the route block's own command, sim_server/forecast_route.py). Its labels differ from the route block's
command only by the local wind, which the student can infer from the felt wind; the privileged teacher's also by
the route through the true field, which no observation tells.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sim_server.route import RouteConfig, cell_of, ground_speed, plan_to, route_command, route_graph, wall_push

__all__ = ["LOCAL_WINDS", "ExpertConfig", "PlanningExpert", "ground_speed"]


@dataclass(frozen=True)
class ExpertConfig(RouteConfig):
    """Planning-pilot settings (metres, m/s): the route's (``sim_server.route.RouteConfig``) and the plan cache."""

    cache_plans: int = 256


LOCAL_WINDS = ("truth", "plan", "drift")
_FAR_RECT = np.array([-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3])    # padding footprint, never the nearest


class PlanningExpert:
    """Labels actions for the envs of a vectorised env (``sim_server.vec_env.DistrictVecEnv`` or a wrapper of
    it), from its privileged view (``env.privileged()``, ``env.scenes(ids)``; with or without workers)."""

    def __init__(self, env: Any, cfg: ExpertConfig = ExpertConfig(),
                 plan_fields: Sequence[tuple[np.ndarray, np.ndarray]] | None = None, local_wind: str = "truth",
                 plan_forecast: bool = False) -> None:
        """``plan_fields``: per env (ux, uy) (G, G) [iy, ix] m/s, the field to plan in instead of the one flown
        (module docstring); ``plan_forecast``: plan in each episode's forecast instead (module docstring);
        ``local_wind``: the wind the airspeed command corrects for, one of ``LOCAL_WINDS`` ("drift" needs
        :attr:`drift_ms` set before each :meth:`actions`)."""
        if not (hasattr(env, "privileged") and hasattr(env, "scenes")):
            raise TypeError(f"PlanningExpert needs an env with privileged() and scenes() (DistrictVecEnv), got "
                            f"{type(env).__name__}")
        self.env, self.cfg = env, cfg
        self.n = int(env.num_envs)
        if local_wind not in LOCAL_WINDS or (local_wind == "plan" and plan_fields is None and not plan_forecast):
            raise ValueError(f"PlanningExpert: local_wind must be one of {LOCAL_WINDS} ('plan' needs plan_fields "
                             f"or plan_forecast), got {local_wind!r}")
        if plan_forecast and plan_fields is not None:
            raise ValueError("PlanningExpert: give plan_fields or plan_forecast, not both")
        self.local_wind, self.plan_forecast = local_wind, bool(plan_forecast)
        self._plan: tuple[np.ndarray, np.ndarray] | None = None
        if plan_fields is not None:
            if len(plan_fields) != self.n or len({f[0].shape for f in plan_fields}) != 1:
                raise ValueError(f"PlanningExpert: need one plan field per env ({self.n}), all of one grid shape; "
                                 f"got {len(plan_fields)} of shapes {sorted({f[0].shape for f in plan_fields})}")
            self._plan = (np.stack([np.asarray(f[0], np.float32) for f in plan_fields]),
                          np.stack([np.asarray(f[1], np.float32) for f in plan_fields]))
        self.drift_ms: np.ndarray | None = None       # (N, 2) measured drift, for local_wind "drift"
        self.top_ms = env.cfg.drone.top_airspeed_ms
        self.climb_ms = env.cfg.drone.max_climb_ms
        self._graphs: OrderedDict[tuple[int, int], tuple[Any, ...]] = OrderedDict()
        self._plans: OrderedDict[tuple[tuple[int, int], int], np.ndarray] = OrderedDict()
        self._key: list[tuple[tuple[int, int], int] | None] = [None] * self.n   # (field key, target cell)
        self._pred: np.ndarray | None = None          # (N, cells) predecessor towards the target, -1 at the target
        self._g = 0
        self.wall_dist_m = np.full(self.n, np.inf)   # distance to the nearest building at the last ``actions``
        self._scene_id = np.full(self.n, -1, np.int64)
        self._scenes: list[Any] = [None] * self.n
        self.rects = np.tile(_FAR_RECT, (self.n, 1, 1))     # (N, B, 4) footprints of each env's scene
        self.valid = np.zeros((self.n, 1), bool)
        self.state = env.privileged()

    def _refresh(self) -> None:
        """Read the privileged state; fetch the scenes of the envs whose layout or field changed."""
        st = self.state = self.env.privileged()
        changed = np.flatnonzero(st.scene_id != self._scene_id)
        if not changed.size:
            return
        from sim_server.privileged import content_key

        for i, sc in zip(changed.tolist(), self.env.scenes(changed)):
            if self.plan_forecast:         # plan in this episode's forecast (None: a calm report)
                sc = self._forecast_scene(i, sc)
            elif self._plan is not None:   # plan in the given field, not in the one flown
                ux, uy = self._plan[0][i], self._plan[1][i]
                sc = replace(sc, wind_ux_ms=ux, wind_uy_ms=uy, field_key=content_key(ux, uy))
            self._scenes[i] = sc
            m = sc.rects_m.shape[0]
            if m > self.rects.shape[1]:
                grow = m - self.rects.shape[1]
                self.rects = np.concatenate([self.rects, np.tile(_FAR_RECT, (self.n, grow, 1))], axis=1)
                self.valid = np.concatenate([self.valid, np.zeros((self.n, grow), bool)], axis=1)
            self.rects[i] = _FAR_RECT
            self.rects[i, :m] = sc.rects_m
            self.valid[i] = False
            self.valid[i, :m] = True
        self._scene_id[changed] = st.scene_id[changed]

    def _forecast_scene(self, i: int, sc: Any) -> Any:
        """Scene ``sc`` of env ``i`` with its forecast as the field to plan in; the forecast also becomes row ``i``
        of the plan arrays (zeros for a calm report) that ``local_wind="plan"`` reads."""
        from sim_server.privileged import content_key

        fx, fy = sc.forecast_ux_ms, sc.forecast_uy_ms
        if sc.wind_ux_ms is not None and fx is None and sc.inlet_speed_ms > 0:
            raise ValueError("PlanningExpert(plan_forecast=True): the env gives no forecast; it needs the forecast "
                             "observation (SimConfig.forecast.enabled)")
        grid = fx if fx is not None else sc.wind_ux_ms
        if grid is not None:
            shape = grid.shape
            if self._plan is None or self._plan[0].shape[1:] != shape:
                self._plan = (np.zeros((self.n, *shape), np.float32), np.zeros((self.n, *shape), np.float32))
        if self._plan is not None:
            self._plan[0][i] = 0.0 if fx is None else fx
            self._plan[1][i] = 0.0 if fy is None else fy
        return replace(sc, wind_ux_ms=fx, wind_uy_ms=fy, field_key=0 if fx is None else content_key(fx, fy))

    # ------------------------------------------------------------------ planning
    @property
    def route_cfg(self) -> RouteConfig:
        """The route settings (``sim_server/route.py``): the expert's config is one."""
        return self.cfg

    def _graph(self, env_id: int) -> tuple[Any, np.ndarray, int]:
        """(reversed cost graph, blocked mask (g, g) [iy, ix], g) of env ``env_id``'s layout and wind field.

        Edge cost = travel time (s) x clearance factor; the travel time uses the best ground speed along the edge
        in the local wind (``ground_speed``), so the plan is wind-aware: it prefers sheltered and downwind
        routes. Entry [b, a] holds the cost of flying a -> b, so Dijkstra from the target gives cost-to-go."""
        sc = self._scenes[env_id]
        key = self._field_key(env_id)
        if key in self._graphs:
            self._graphs.move_to_end(key)
            return self._graphs[key]
        out = route_graph(sc.rects_m, float(sc.district_size_m), sc.wind_ux_ms, sc.wind_uy_ms, self.top_ms,
                          self.route_cfg)
        self._graphs[key] = out
        while len(self._graphs) > 64:
            self._graphs.popitem(last=False)
        return out

    def _cell_of(self, env_ids: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        return cell_of(x_m, y_m, self.state.district_size_m[env_ids], self._g)

    def replan(self, env_ids: np.ndarray | None = None) -> None:
        """Plan for ``env_ids`` (default: every env whose layout or target changed since the last call)."""
        if env_ids is None:
            self._refresh()
        tgt = self.state.target_w_m
        ids = np.arange(self.n) if env_ids is None else np.asarray(env_ids)
        for i in ids:
            graph, blocked, g = self._graph(int(i))
            if self._pred is None or self._g != g:
                self._g = g
                self._pred = np.full((self.n, g * g), -1, np.int32)
                self._key = [None] * self.n
            t_cell = int(self._cell_of(np.array([i]), tgt[i:i + 1, 0], tgt[i:i + 1, 1])[0])
            key = (self._field_key(int(i)), t_cell)
            if self._key[i] == key:
                continue
            pred = self._plans.get(key)
            if pred is None:
                _, pred = plan_to(graph, blocked, t_cell)
                self._plans[key] = pred
                while len(self._plans) > self.cfg.cache_plans:
                    self._plans.popitem(last=False)
            else:
                self._plans.move_to_end(key)
            self._pred[i] = pred
            self._key[i] = key

    def _stale(self) -> np.ndarray:
        if self._pred is None:
            return np.arange(self.n)
        tgt = self.state.target_w_m
        cells = self._cell_of(np.arange(self.n), tgt[:, 0], tgt[:, 1])
        return np.array([i for i in range(self.n)
                         if self._key[i] != (self._field_key(i), int(cells[i]))], np.int64)

    def _field_key(self, i: int) -> tuple[int, int]:
        """Cache key of env ``i``'s layout and wind field (content keys of its scene: equal layouts and fields
        share graphs and plans, in any process)."""
        sc = self._scenes[i]
        return sc.layout_key, sc.field_key

    def _repulsion(self, pos: np.ndarray) -> np.ndarray:
        """(N, 2) m/s push away from the nearest building face inside ``repel_radius_m``."""
        push, self.wall_dist_m = wall_push(pos, self.rects, self.valid, self.state.district_size_m, self.top_ms,
                                           self.route_cfg)
        return push

    # ------------------------------------------------------------------ acting
    def _local_wind(self, pos: np.ndarray, size_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(wx, wy) (N,) m/s the airspeed command corrects for (``local_wind``)."""
        if self.local_wind == "truth":
            return self.state.wind_at_drone_ms[:, 0], self.state.wind_at_drone_ms[:, 1]
        if self.local_wind == "drift":
            if self.drift_ms is None:
                raise RuntimeError("PlanningExpert: local_wind 'drift' needs drift_ms set before actions()")
            return self.drift_ms[:, 0], self.drift_ms[:, 1]
        if self._plan is None:          # plan_forecast before any windy scene: every env is calm
            return np.zeros(self.n), np.zeros(self.n)
        ux, uy = self._plan
        g = ux.shape[-1]
        fx = np.clip(pos[:, 0] / (size_m / g) - 0.5, 0.0, g - 1.0)     # cell centres at (i + 0.5) dx
        fy = np.clip(pos[:, 1] / (size_m / g) - 0.5, 0.0, g - 1.0)
        x0, y0 = np.minimum(fx.astype(np.int64), g - 2), np.minimum(fy.astype(np.int64), g - 2)
        tx, ty = fx - x0, fy - y0
        rows = np.arange(self.n)

        def bilinear(f: np.ndarray) -> np.ndarray:
            return ((1 - ty) * ((1 - tx) * f[rows, y0, x0] + tx * f[rows, y0, x0 + 1])
                    + ty * ((1 - tx) * f[rows, y0 + 1, x0] + tx * f[rows, y0 + 1, x0 + 1]))
        return bilinear(ux), bilinear(uy)

    def actions(self) -> np.ndarray:
        """(N, 3) float32 actions in [-1, 1] for the envs' current states (plans refreshed where stale)."""
        self._refresh()
        stale = self._stale()
        if stale.size:
            self.replan(stale)
        st, g = self.state, self._g
        pred_all = self._pred
        if pred_all is None:
            raise RuntimeError("PlanningExpert.actions: no plan was made (the env has no envs: num_envs must be >= 1)")
        rows = np.arange(self.n)
        pos = st.pos_w_m
        cell_m = st.district_size_m / g
        cur = self._cell_of(rows, pos[:, 0], pos[:, 1])
        return route_command(pos, st.target_w_m, pred_all, cur, g, cell_m,
                             self._local_wind(pos, st.district_size_m), self._repulsion(pos), self.top_ms,
                             self.climb_ms, self.route_cfg)
