"""Wind-aware routes on a grid over the district: the cost graph, cost-to-go and the look-ahead direction.

One definition, used twice: by the privileged planning pilot (``trainer/expert.py``: the true field) and by the
``forecast`` observation (``sim_server/forecast.py``: the surrogate's forecast and the building map, what a
deployed drone has). Cells are ``cell_m`` squares, centres at ((ix + 0.5) cell, (iy + 0.5) cell), flattened
``iy * g + ix``. The command (:func:`route_command`): follow the predecessor chain ``lookahead_m`` towards the target at
``cruise_frac`` x top speed (slower in sharp turns and near the target), as an AIRSPEED command = desired ground
velocity - local wind (clipped to the speed limit), pushed away from walls inside ``repel_radius_m``; climb
towards the target altitude. Edge cost = travel time (s) at the best ground speed along the edge in the given wind, times a
clearance factor (1 + ``soft_cost`` x closeness to the nearest building or district edge); cells nearer than
``clearance_hard_m`` to a building are blocked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

_NEIGHBOURS = ((1, 0), (0, 1), (1, 1), (1, -1))   # each undirected edge once (di, dj)


@dataclass(frozen=True)
class RouteConfig:
    """Route-grid settings (metres)."""

    cell_m: float = 4.0
    clearance_hard_m: float = 2.0
    clearance_soft_m: float = 12.0
    soft_cost: float = 6.0
    edge_clearance_m: float = 12.0      # the district edge counts as a wall (leaving it ends the episode)
    lookahead_m: float = 16.0
    repel_radius_m: float = 7.0         # inside this distance to a wall, push away from it
    repel_gain: float = 1.0             # push at the wall, as a fraction of top speed
    cruise_frac: float = 1.0            # of top airspeed, as ground speed
    turn_slow_frac: float = 0.55        # ground-speed factor in a 90-degree turn (linear in the turn's cosine)
    arrive_radius_m: float = 30.0       # slow down linearly inside this distance to the target
    climb_gain_per_s: float = 0.6       # climb command = gain x altitude error, m/s


def ground_speed(ux: np.ndarray | float, uy: np.ndarray | float, wx: np.ndarray, wy: np.ndarray,
                 top_ms: float) -> np.ndarray:
    """Best ground speed (m/s) along the unit direction (ux, uy) in wind (wx, wy) with airspeed <= ``top_ms``:
    the positive root of |v u - w| = top, i.e. v = u.w + sqrt(top^2 - |w|^2 + (u.w)^2); 0 where the drone
    cannot make headway along u (cross/head wind too strong)."""
    along = ux * wx + uy * wy
    disc = top_ms ** 2 - (wx * wx + wy * wy) + along * along
    v = along + np.sqrt(np.maximum(disc, 0.0))
    return np.where(disc >= 0.0, np.maximum(v, 0.0), 0.0)


def grid_cells(size_m: float, cell_m: float) -> int:
    """Cells per side of a district of side ``size_m`` on a ``cell_m`` grid."""
    return int(np.ceil(size_m / cell_m))


def route_graph(rects_m: np.ndarray, size_m: float, wind_ux_ms: np.ndarray | None, wind_uy_ms: np.ndarray | None,
                top_ms: float, cfg: RouteConfig) -> tuple[Any, np.ndarray, int]:
    """(reversed cost graph (csr), blocked mask (g, g) [iy, ix], g) of footprints ``rects_m`` (B, 4) [xmin, ymin,
    xmax, ymax] in a district of side ``size_m`` and the wind (G, G) [iy, ix] m/s (None: still air). Entry [b, a]
    holds the cost of flying a -> b, so Dijkstra from the target gives cost-to-go."""
    c = cfg
    size = float(size_m)
    g = grid_cells(size, c.cell_m)
    cell = size / g
    centres = (np.arange(g) + 0.5) * cell
    free = np.ones((g, g), np.uint8)
    for x0, y0, x1, y1 in rects_m:   # per building at setup, not per step
        free[np.ix_((centres >= y0) & (centres <= y1), (centres >= x0) & (centres <= x1))] = 0
    dist = np.minimum(cv2.distanceTransform(free, cv2.DIST_L2, 5), 1e6) * cell   # metres to the nearest building
    edge = np.minimum.outer(np.minimum(centres, size - centres), np.minimum(centres, size - centres))
    blocked = (dist < c.clearance_hard_m + 0.5 * cell).ravel()
    close = np.clip(1.0 - dist / c.clearance_soft_m, 0.0, 1.0) ** 2
    close_e = np.clip(1.0 - edge / c.edge_clearance_m, 0.0, 1.0) ** 2
    w = (1.0 + c.soft_cost * np.maximum(close, close_e)).ravel()
    if wind_ux_ms is not None and wind_uy_ms is not None:
        wx = cv2.resize(wind_ux_ms, (g, g), interpolation=cv2.INTER_LINEAR).ravel()
        wy = cv2.resize(wind_uy_ms, (g, g), interpolation=cv2.INTER_LINEAR).ravel()
    else:
        wx = wy = np.zeros(g * g, np.float32)
    idx = np.arange(g * g).reshape(g, g)
    rows, cols, vals = [], [], []
    for di, dj in _NEIGHBOURS:
        a = idx[max(0, -di): g - max(0, di), max(0, -dj): g - max(0, dj)].ravel()
        b = idx[max(0, di): g - max(0, -di), max(0, dj): g - max(0, -dj)].ravel()
        ok = ~blocked[a] & ~blocked[b]
        a, b = a[ok], b[ok]
        length = cell * float(np.hypot(di, dj))
        ux, uy = dj / np.hypot(di, dj), di / np.hypot(di, dj)
        mx, my = 0.5 * (wx[a] + wx[b]), 0.5 * (wy[a] + wy[b])
        factor = 0.5 * (w[a] + w[b])
        for sgn, src, dst in ((1.0, a, b), (-1.0, b, a)):
            vg = ground_speed(sgn * ux, sgn * uy, mx, my, top_ms)
            rows.append(dst)
            cols.append(src)
            vals.append(length / np.maximum(vg, 0.3) * factor)
    graph = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(g * g, g * g)).tocsr()
    return graph, blocked.reshape(g, g), g


def plan_to(graph: Any, blocked: np.ndarray, target_cell: int) -> tuple[np.ndarray, np.ndarray]:
    """(cost-to-go (g*g,) float, inf where unreachable; predecessor towards the target (g*g,) int32, -1 at the
    target and where unreachable) of the graph of :func:`route_graph`. A target next to a wall starts from the
    nearest free cell."""
    g = blocked.shape[0]
    src = int(target_cell)
    if blocked.ravel()[src]:
        free = np.flatnonzero(~blocked.ravel())
        ty, tx = divmod(src, g)
        src = int(free[np.argmin((free // g - ty) ** 2 + (free % g - tx) ** 2)])
    cost, p = dijkstra(graph, directed=True, indices=src, return_predecessors=True)
    return cost, np.where(p < 0, -1, p).astype(np.int32)


def cell_of(x_m: np.ndarray, y_m: np.ndarray, size_m: np.ndarray, g: int) -> np.ndarray:
    """Flat cell index (iy * g + ix) of points (x_m, y_m) in districts of side ``size_m`` (broadcast), clipped."""
    cell = size_m / g
    ix = np.clip((x_m / cell).astype(np.int64), 0, g - 1)
    iy = np.clip((y_m / cell).astype(np.int64), 0, g - 1)
    return iy * g + ix


def follow(pred: np.ndarray, start: np.ndarray, hops: int) -> list[np.ndarray]:
    """The predecessor chain from cells ``start`` (N,) for ``hops`` steps: a list of hops + 1 (N,) cell arrays,
    staying put at the target (``pred`` (N, g*g), -1 there)."""
    rows = np.arange(start.shape[0])
    chain = [start]
    for _ in range(hops):
        nxt = pred[rows, chain[-1]]
        chain.append(np.where(nxt < 0, chain[-1], nxt))
    return chain


def cell_centres(cidx: np.ndarray, g: int, cell_m: np.ndarray) -> np.ndarray:
    """(N, 2) world-frame centres (m) of flat cells ``cidx`` (N,) with cell sides ``cell_m`` (N,)."""
    iy, ix = np.divmod(cidx, g)
    return np.stack([(ix + 0.5) * cell_m, (iy + 0.5) * cell_m], axis=1)


def wall_push(pos_m: np.ndarray, rects_m: np.ndarray, valid: np.ndarray, size_m: np.ndarray, top_ms: float,
              cfg: RouteConfig) -> tuple[np.ndarray, np.ndarray]:
    """((N, 2) m/s push away from the nearest building face inside ``repel_radius_m``, (N,) distance (m) to the
    nearest wall, the district edge included) for drones at ``pos_m`` (N, >=2) among footprints (N, B, 4)."""
    n = pos_m.shape[0]
    r = rects_m
    qx = np.clip(pos_m[:, 0:1], r[:, :, 0], r[:, :, 2])
    qy = np.clip(pos_m[:, 1:2], r[:, :, 1], r[:, :, 3])
    dx, dy = pos_m[:, 0:1] - qx, pos_m[:, 1:2] - qy
    d = np.where(valid, np.hypot(dx, dy), np.inf)
    k = np.argmin(d, axis=1)
    rows = np.arange(n)
    dk = d[rows, k]
    edge = np.minimum(np.minimum(pos_m[:, 0], size_m - pos_m[:, 0]), np.minimum(pos_m[:, 1], size_m - pos_m[:, 1]))
    away = np.stack([dx[rows, k], dy[rows, k]], axis=1) / np.maximum(dk, 1e-6)[:, None]
    push = cfg.repel_gain * top_ms * np.clip(1.0 - dk / cfg.repel_radius_m, 0.0, 1.0)
    return away * push[:, None], np.minimum(dk, edge)


def route_command(pos_m: np.ndarray, target_m: np.ndarray, pred: np.ndarray, start: np.ndarray, g: int,
                  cell_m: np.ndarray, wind_ms: tuple[np.ndarray, np.ndarray], push_ms: np.ndarray, top_ms: float,
                  climb_ms: float, cfg: RouteConfig) -> np.ndarray:
    """(N, 3) float32 actions in [-1, 1] (the simulator's: airspeed x, y / top, climb / max climb) that follow
    the plan ``pred`` (N, g*g) from cells ``start`` (N,) for drones at ``pos_m`` (N, 3) flying to ``target_m``,
    correcting for the local wind ``wind_ms`` ((N,), (N,)) and adding the wall push ``push_ms`` (N, 2)."""
    n = pos_m.shape[0]
    rows = np.arange(n)
    hops = max(1, int(round(cfg.lookahead_m / float(cell_m.mean()))))
    chain = follow(pred, start, 2 * hops)
    p1, p2 = cell_centres(chain[hops], g, cell_m), cell_centres(chain[2 * hops], g, cell_m)
    unreachable = (pred[rows, start] < 0) & (chain[hops] == start)
    d_t = target_m[:, :2] - pos_m[:, :2]
    dist_t = np.linalg.norm(d_t, axis=1)
    near = dist_t < 2.0 * float(cell_m.mean())
    aim = np.where((near | unreachable)[:, None], target_m[:, :2], p1)
    v1 = aim - pos_m[:, :2]
    n1 = np.linalg.norm(v1, axis=1, keepdims=True)
    u1 = v1 / np.maximum(n1, 1e-6)
    v2 = p2 - p1
    u2 = v2 / np.maximum(np.linalg.norm(v2, axis=1, keepdims=True), 1e-6)
    cos_turn = np.clip(np.sum(u1 * u2, axis=1), 0.0, 1.0)
    speed = top_ms * cfg.cruise_frac * (cfg.turn_slow_frac + (1.0 - cfg.turn_slow_frac) * cos_turn)
    speed = np.minimum(speed, top_ms * np.clip(dist_t / cfg.arrive_radius_m, 0.15, 1.0))
    wx, wy = wind_ms
    vg_max = ground_speed(u1[:, 0], u1[:, 1], wx, wy, top_ms)
    speed = np.minimum(speed, np.maximum(0.95 * vg_max, 0.0))
    v_ground = u1 * speed[:, None] + push_ms
    v_air = v_ground - np.stack([wx, wy], axis=1)
    hopeless = vg_max <= 0.0          # the wind along the path beats the drone: full airspeed along it
    v_air[hopeless] = u1[hopeless] * top_ms
    a = np.empty((n, 3), np.float32)
    a_xy = v_air / top_ms
    norm = np.linalg.norm(a_xy, axis=1, keepdims=True)
    a[:, :2] = a_xy / np.maximum(norm, 1.0)
    a[:, 2] = np.clip(cfg.climb_gain_per_s * (target_m[:, 2] - pos_m[:, 2]) / climb_ms, -1.0, 1.0)
    return a
