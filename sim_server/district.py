"""District geometry helpers: layouts (seeded or from a file), heights, spawn/target points, box vertices.

All coordinates are metres in the env's own district frame (origin at the SW corner, x east, y north, z up).
Spawn rule (paper Sec. 4.2): pick one of the four sides at random; the start is a uniform point along that side,
``spawn_margin_m`` inside the edge, and the target a uniform point along the opposite side; both at least
``spawn_clearance_m`` from every building, altitudes uniform in ``spawn_alt_range_m``. Where a side has no such
point (a street grid with blocks up to the edge), start/target are drawn among the open street and avenue
mouths of that side, with the clearance the street allows (at least ``spawn_min_clearance_m``).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np

from protocol.layout import Layout, load_layout_file, random_layout

# Box vertex order (used by the observation): bit 0 -> x max, bit 1 -> y max, bit 2 -> z top.
VERTEX_BITS = np.array([[(k >> 0) & 1, (k >> 1) & 1, (k >> 2) & 1] for k in range(8)], dtype=np.int64)


def heights_of(layout: Layout, default_height_m: float) -> np.ndarray:
    """(n,) building heights in metres; ``default_height_m`` where the layout has none (2D data sets)."""
    if layout.heights_m is None:
        return np.full(layout.n_buildings, float(default_height_m))
    return np.asarray(layout.heights_m, dtype=np.float64)


def box_vertices(rects_m: np.ndarray, heights_m: np.ndarray) -> np.ndarray:
    """(..., 8, 3) vertices of boxes ``[xmin, ymin, xmax, ymax]`` x [0, h] in the VERTEX_BITS order."""
    r = np.asarray(rects_m, dtype=np.float64)
    h = np.asarray(heights_m, dtype=np.float64)
    xs = np.stack([r[..., 0], r[..., 2]], axis=-1)
    ys = np.stack([r[..., 1], r[..., 3]], axis=-1)
    zs = np.stack([np.zeros_like(h), h], axis=-1)
    return np.stack([xs[..., VERTEX_BITS[:, 0]], ys[..., VERTEX_BITS[:, 1]], zs[..., VERTEX_BITS[:, 2]]], axis=-1)


def rect_distance(px: np.ndarray, py: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """2D distance from points (..., ) to rectangles (..., B, 4), broadcast to (..., B); 0 inside."""
    dx = np.maximum(np.maximum(rects[..., 0] - px[..., None], px[..., None] - rects[..., 2]), 0.0)
    dy = np.maximum(np.maximum(rects[..., 1] - py[..., None], py[..., None] - rects[..., 3]), 0.0)
    return np.sqrt(dx * dx + dy * dy)


class LayoutProvider:
    """Layouts by seed (``random_layout``) with an LRU cache, one fixed layout file for every draw, or one fixed
    layout per env (``env_layouts``, ``Layout`` objects, or ``env_layout_files``: env i flies entry ``i % len``; a
    batch flying many cases at once)."""

    def __init__(self, layout_file: str | None, seed0: int, n_layouts: int, cache: int,
                 env_layout_files: tuple[str, ...] = (), pool: Any = None, pool_envs: int | None = None,
                 env_layouts: Sequence[Layout] | None = None) -> None:
        """``pool``: a ``sim_server.cfd_pool.CfdPool`` to draw the layouts from (its cases' own layouts); with
        ``pool_envs`` only envs ``0 .. pool_envs - 1`` do, the others draw random layouts. ``env_layouts``
        (objects) take the place of ``env_layout_files`` (files); give one or the other."""
        self.pool = pool
        self.pool_envs = pool_envs
        self.fixed: Layout | None = None
        self.fixed_wind = None
        if layout_file:
            self.fixed, self.fixed_wind = load_layout_file(layout_file)
        per_file: dict[str, Layout] = {}
        for f in env_layout_files:
            if f not in per_file:
                per_file[f] = load_layout_file(f)[0]
        self.per_env: list[Layout] = [per_file[f] for f in env_layout_files]
        if env_layouts is not None:
            if self.per_env:
                raise ValueError("LayoutProvider: give env_layouts (objects) or env_layout_files (files), not both")
            self.per_env = list(env_layouts)
        self.seed0, self.n_layouts, self.cache_size = int(seed0), int(n_layouts), int(cache)
        self._cache: OrderedDict[int, Layout] = OrderedDict()

    def draw(self, rng: np.random.Generator, env_id: int = 0) -> Layout:
        if self.pool is not None and (self.pool_envs is None or int(env_id) < self.pool_envs):
            return self.pool.draw(rng)
        if self.per_env:
            return self.per_env[int(env_id) % len(self.per_env)]
        if self.fixed is not None:
            return self.fixed
        return self.get(self.seed0 + int(rng.integers(self.n_layouts)))

    def warm(self, count: int | None = None) -> int:
        """Generate (cache) the first ``count`` layouts of the pool now (default: all, up to the cache size);
        each random layout takes ~3 ms. Returns how many are cached."""
        if self.fixed is not None or self.per_env or (self.pool is not None and self.pool_envs is None):
            return 1
        n = min(self.n_layouts, self.cache_size, count if count is not None else self.n_layouts)
        for k in range(n):
            self.get(self.seed0 + k)
        return len(self._cache)

    def get(self, seed: int) -> Layout:
        lay = self._cache.get(seed)
        if lay is None:
            lay = random_layout(seed)
            self._cache[seed] = lay
            if len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(seed)
        return lay


def open_side_points(layout: Layout, side: int, margin_m: float, clearance_m: float, min_clearance_m: float,
                     step_m: float = 0.5) -> np.ndarray:
    """(k, 2) open points on the line ``margin_m`` inside side ``side`` (0 W, 1 E, 2 S, 3 N), scanned every
    ``step_m``: those at least ``clearance_m`` from every building; when there are none (a street grid whose
    blocks run to the edge), the centre of every open gap on the line (a street or avenue mouth: the point of
    largest clearance of each run of air) that is at least ``min_clearance_m`` from the buildings. Empty when
    the line holds no such point."""
    size = layout.district_size_m
    along = np.arange(margin_m, size - margin_m + 1e-9, step_m)
    across = np.full(along.size, margin_m if side % 2 == 0 else size - margin_m)
    x, y = (across, along) if side < 2 else (along, across)
    rects = layout.buildings_m
    if rects.shape[0] == 0:
        return np.stack([x, y], axis=1)
    d = rect_distance(x, y, rects).min(axis=1)
    ok = d >= clearance_m
    if not ok.any():
        air = d > 0.0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], air.astype(np.int8), [0]])))
        centres = [a + int(np.argmax(d[a:b])) for a, b in zip(edges[::2], edges[1::2])]
        ok = np.zeros(along.size, bool)
        ok[[c for c in centres if d[c] >= min_clearance_m]] = True
    return np.stack([x[ok], y[ok]], axis=1)


def sample_start_target(rng: np.random.Generator, layout: Layout, margin_m: float, clearance_m: float,
                        alt_range_m: tuple[float, float], n_candidates: int = 64, min_clearance_m: float = 3.0,
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(3,) start and (3,) target points on opposite sides of the district, clear of buildings.

    First ``n_candidates`` uniform points along the side (the training rule; the first one ``clearance_m`` clear
    of buildings wins). When none is clear, one of the side's open points (``open_side_points``: clear points,
    else the street and avenue mouths with the clearance the street allows) is drawn uniformly. Raises
    RuntimeError only when a side has no open point at all."""
    size = layout.district_size_m
    rects = layout.buildings_m
    side = int(rng.integers(4))          # 0 west, 1 east, 2 south, 3 north (the start's side)
    pts = []
    for s in (side, side ^ 1):
        along = rng.uniform(margin_m, size - margin_m, n_candidates)
        across = np.full(n_candidates, margin_m if s % 2 == 0 else size - margin_m)
        x, y = (across, along) if s < 2 else (along, across)
        if rects.shape[0]:
            ok = rect_distance(x, y, rects).min(axis=1) >= clearance_m
        else:
            ok = np.ones(n_candidates, bool)
        if ok.any():
            k = int(np.argmax(ok))
            xy = (x[k], y[k])
        else:
            open_pts = open_side_points(layout, s, margin_m, clearance_m, min_clearance_m)
            if open_pts.shape[0] == 0:
                raise RuntimeError(f"no open point along side {s} (0 W, 1 E, 2 S, 3 N) of the layout, {margin_m} m "
                                   f"inside the edge, with at least {min_clearance_m} m to the buildings: the "
                                   "buildings close that side; open a street to the edge or lower "
                                   "spawn_margin_m / spawn_min_clearance_m")
            xy = tuple(open_pts[int(rng.integers(open_pts.shape[0]))])
        pts.append(np.array([xy[0], xy[1], rng.uniform(*alt_range_m)]))
    return pts[0], pts[1]


def padded_rects(layouts: list[Layout], n_max: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(N, B, 4) rects padded with empty far-away rectangles and the (N, B) valid mask."""
    b = n_max or max(1, max(l.n_buildings for l in layouts))
    out = np.tile(np.array([-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3]), (len(layouts), b, 1))
    valid = np.zeros((len(layouts), b), bool)
    for i, l in enumerate(layouts):
        out[i, : l.n_buildings] = l.buildings_m
        valid[i, : l.n_buildings] = True
    return out, valid
