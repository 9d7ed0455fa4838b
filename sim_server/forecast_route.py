"""The route block of the ``forecast`` observation: where the forecast and the building map say to fly.

Per env and episode, the cost-to-go to the target is planned on a grid over the district in the FORECAST wind and
the building map (``sim_server/route.py``, the same wind-aware cost as the map planner's), never in the field
flown. Per control step it gives, beside the forecast patch (``sim_server/forecast.py``):

* the cost-to-go at the P x P patch points, relative to the drone's own: (ctg(point) - ctg(drone)) / (the patch
  radius flown at top airspeed), clipped to [-2, 2]; 2 outside the district. Cells the plan cannot reach (inside
  or next to a building) take the cost of the nearest reachable cell plus the time to fly there at the soft
  clearance cost, so a building reads as a hill;
* the plan's look-ahead direction (unit, target frame): towards the cell ``lookahead_m`` down the route (towards
  the target itself within two cells of it);
* the plan's command: the action the map planner would give (``sim_server.route.route_command``: the route, the
  forecast's wind at the drone as the wind to correct for, the push away from walls), in the simulator's action
  frame (airspeed x, y / top speed, climb / max climb). A deployed drone can compute it on board; it is never
  computed from the field flown.

Plans are made lazily at the first observation of a new (episode, target cell) and cached by the content of
(layout, forecast, target cell), so evaluation replays and equal scenes plan once.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from scipy.ndimage import distance_transform_edt

from sim_server.route import (
    RouteConfig,
    cell_centres,
    follow,
    plan_to,
    route_command,
    route_graph,
    wall_push,
)

ROUTE_CLIP = 2.0


class RouteGuide:
    """Cost-to-go patches and route directions for N envs, shaped (num_envs, ...)."""

    def __init__(self, num_envs: int, cfg: RouteConfig, top_speed_ms: float, max_climb_ms: float,
                 cache: int = 128) -> None:
        self.n, self.cfg, self.top_ms, self.climb_ms = int(num_envs), cfg, float(top_speed_ms), float(max_climb_ms)
        self.cache = int(cache)
        self._scene: list[tuple[np.ndarray, float, np.ndarray | None, np.ndarray | None, int] | None] = [None] * self.n
        self._serial = np.zeros(self.n, np.int64)
        self._size = np.zeros(self.n)                                  # district side of each env's scene, m
        self._plan_serial = np.full(self.n, -1, np.int64)               # (serial, target cell) of the plan held
        self._plan_cell = np.full(self.n, -1, np.int64)
        self._g = np.ones(self.n, np.int64)
        self._cost: np.ndarray = np.zeros((self.n, 1), np.float32)     # (N, g_max^2) filled cost-to-go, s
        self._pred: np.ndarray = np.full((self.n, 1), -1, np.int32)
        self._near: np.ndarray = np.zeros((self.n, 1), np.int32)       # nearest reachable cell of each cell
        self._graphs: OrderedDict[int, tuple[object, np.ndarray, int]] = OrderedDict()
        self._plans: OrderedDict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()

    def set_scene(self, i: int, rects_m: np.ndarray, size_m: float, ux_ms: np.ndarray | None,
                  uy_ms: np.ndarray | None) -> None:
        """Env ``i``'s new episode: footprints (B, 4), district side, and the FORECAST field (None: still air)."""
        from sim_server.privileged import content_key

        parts = [np.asarray(rects_m, np.float64), np.array([size_m])]
        if ux_ms is not None and uy_ms is not None:
            parts += [np.asarray(ux_ms, np.float32), np.asarray(uy_ms, np.float32)]
        self._scene[i] = (np.asarray(rects_m, np.float64), float(size_m), ux_ms, uy_ms, content_key(*parts))
        self._serial[i] += 1
        self._size[i] = float(size_m)

    def _graph(self, i: int) -> tuple[object, np.ndarray, int]:
        sc = self._scene[i]
        assert sc is not None
        if sc[4] in self._graphs:
            self._graphs.move_to_end(sc[4])
            return self._graphs[sc[4]]
        out = route_graph(sc[0], sc[1], sc[2], sc[3], self.top_ms, self.cfg)
        self._graphs[sc[4]] = out
        while len(self._graphs) > 16:
            self._graphs.popitem(last=False)
        return out

    def _plan(self, i: int, target_cell: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sc = self._scene[i]
        assert sc is not None
        key = (sc[4], target_cell)
        hit = self._plans.get(key)
        if hit is not None:
            self._plans.move_to_end(key)
            return hit
        graph, blocked, g = self._graph(i)
        cost, pred = plan_to(graph, blocked, target_cell)
        reach = np.isfinite(cost).reshape(g, g)
        if not reach.any():
            reach[:] = True
            cost = np.zeros_like(cost)
        dist_c, (iy, ix) = distance_transform_edt(~reach, return_indices=True)
        near = (iy * g + ix).ravel().astype(np.int32)
        cell = sc[1] / g
        detour_s = dist_c.ravel() * cell / self.top_ms * (1.0 + self.cfg.soft_cost)
        filled = (np.where(np.isfinite(cost), cost, 0.0)[near] + detour_s).astype(np.float32)
        out = (filled, pred, near)
        self._plans[key] = out
        while len(self._plans) > self.cache:
            self._plans.popitem(last=False)
        return out

    def _refresh(self, target_m: np.ndarray) -> None:
        """(Re)plan every env whose episode or target cell changed since its plan (a Python loop over those
        envs only: one Dijkstra each)."""
        missing = [i for i in range(self.n) if self._scene[i] is None] if (self._size == 0).any() else []
        if missing:
            raise RuntimeError(f"RouteGuide: env {missing[0]} has no scene; call set_scene at each new episode")
        g = np.ceil(self._size / self.cfg.cell_m).astype(np.int64)
        cell = self._size / g
        t = (np.clip((target_m[:, 1] / cell).astype(np.int64), 0, g - 1) * g
             + np.clip((target_m[:, 0] / cell).astype(np.int64), 0, g - 1))
        stale = np.flatnonzero((self._plan_serial != self._serial) | (self._plan_cell != t))
        for i in stale.tolist():
            gi = int(g[i])
            filled, pred, near = self._plan(i, int(t[i]))
            if gi * gi > self._cost.shape[1]:
                grow = gi * gi - self._cost.shape[1]
                self._cost = np.pad(self._cost, ((0, 0), (0, grow)))
                self._pred = np.pad(self._pred, ((0, 0), (0, grow)), constant_values=-1)
                self._near = np.pad(self._near, ((0, 0), (0, grow)))
            self._cost[i, :gi * gi], self._pred[i, :gi * gi], self._near[i, :gi * gi] = filled, pred, near
            self._g[i] = gi
            self._plan_serial[i], self._plan_cell[i] = self._serial[i], t[i]

    def observe(self, px_m: np.ndarray, py_m: np.ndarray, pos_m: np.ndarray, target_m: np.ndarray,
                size_m: np.ndarray, heading_rad: np.ndarray, patch_radius_m: float, wind_ms: np.ndarray,
                rects_m: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """((N, K) relative cost-to-go at the patch points (px_m, py_m) (N, K) world frame, (N, 2) look-ahead
        direction in the target frame, (N, 3) the plan's command) for drones at ``pos_m`` (N, 3) flying to
        ``target_m`` (N, 3), the forecast's wind at the drone ``wind_ms`` (N, 2), footprints (N, B, 4)."""
        self._refresh(target_m)
        g = self._g
        cell = size_m / g
        rows = np.arange(self.n)

        def cells(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            gg, cc = (g[:, None], cell[:, None]) if x.ndim == 2 else (g, cell)
            ix = np.clip((x / cc).astype(np.int64), 0, gg - 1)
            iy = np.clip((y / cc).astype(np.int64), 0, gg - 1)
            return iy * gg + ix

        cur = cells(pos_m[:, 0], pos_m[:, 1])
        c0 = self._cost[rows, cur]
        cp = np.take_along_axis(self._cost, cells(px_m, py_m), axis=1)
        scale = patch_radius_m / self.top_ms
        rel = np.clip((cp - c0[:, None]) / max(scale, 1e-6), -ROUTE_CLIP, ROUTE_CLIP)
        out = (px_m < 0) | (py_m < 0) | (px_m > size_m[:, None]) | (py_m > size_m[:, None])
        rel[out] = ROUTE_CLIP
        start = self._near[rows, cur]
        push, _ = wall_push(pos_m, rects_m, valid, size_m, self.top_ms, self.cfg)
        aim = np.empty((self.n, 2))
        command = np.empty((self.n, 3), np.float32)
        for gk in np.unique(g).tolist():            # one batch per grid size (one, unless districts differ)
            m = g == gk
            hops = max(1, int(round(self.cfg.lookahead_m / float(cell[m].mean()))))
            aim[m] = cell_centres(follow(self._pred[m, :gk * gk], start[m], hops)[-1], gk, cell[m])
            command[m] = route_command(pos_m[m], target_m[m], self._pred[m, :gk * gk], start[m], gk, cell[m],
                                       (wind_ms[m, 0], wind_ms[m, 1]), push[m], self.top_ms, self.climb_ms, self.cfg)
        d_t = target_m[:, :2] - pos_m[:, :2]
        near_t = np.linalg.norm(d_t, axis=1) < 2.0 * cell
        aim = np.where(near_t[:, None], target_m[:, :2], aim)
        v = aim - pos_m[:, :2]
        v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-6)
        c, s = np.cos(heading_rad), np.sin(heading_rad)
        direction = np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)
        return rel.astype(np.float32), direction.astype(np.float32), command
