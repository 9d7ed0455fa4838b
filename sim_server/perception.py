"""Oracle perception: the exact boxes of the 3 nearest buildings visible in the front camera's field of view.

Visibility is exactly 2D here: every building is taller than the 61 m ceiling, so nothing is seen over a roof and a
building is visible iff a horizontal ray from the drone, inside the horizontal FOV and within ``max_range_m``,
reaches it before any other building. Batched over envs in numpy:

1. Candidates: per env, the buildings whose angular interval (from the drone's position, relative to the camera
   yaw) overlaps the FOV and whose nearest point is within range; the ``max_candidates`` nearest are kept
   (a building farther than that many others is only counted visible if it is among them: exact while fewer than
   ``max_candidates - 3`` nearer candidates are hidden, which is the usual case).
2. A fan of ``n_rays`` rays over the FOV against the candidates' rectangles (slab test, float32): the first hit of
   each ray marks that building visible.
3. The 3 visible buildings with the smallest 2D distance to the drone, nearest first; -1 where fewer are seen.

Camera mode (sim_server/camera.py) produces the same output from a rendered depth + segmentation image.
"""

from __future__ import annotations

import numpy as np

from sim_server.config import PerceptionConfig
from sim_server.district import box_vertices, rect_distance


class OraclePerception:
    def __init__(self, cfg: PerceptionConfig, max_candidates: int = 10) -> None:
        self.cfg = cfg
        self.k = int(max_candidates)
        half = np.deg2rad(cfg.hfov_deg) / 2
        self.half_fov = half
        self.ray_rel = np.linspace(-half, half, cfg.n_rays).astype(np.float32)

    def visible_nearest(self, pos_m: np.ndarray, yaw_rad: np.ndarray, rects: np.ndarray, valid: np.ndarray,
                        ) -> np.ndarray:
        """(N, n_buildings) int64 building indices, nearest first, -1 padded.

        pos_m (N, 3) district frame; yaw_rad (N,) camera yaw (CCW from +x); rects (N, B, 4); valid (N, B)."""
        idx, first, t_first, dist = self.fan(pos_m, yaw_rad, rects, valid)
        n, k = idx.shape
        rows = np.arange(n)[:, None]
        seen = np.zeros((n, k), bool)
        rr, cc = np.nonzero(t_first <= self.cfg.max_range_m)
        seen[rr, first[rr, cc]] = True
        d_seen = np.where(seen, dist[rows, idx], np.inf)
        m = self.cfg.n_buildings
        order = np.argsort(d_seen, axis=1)[:, :m]
        out = np.take_along_axis(idx, order, 1)
        out[~np.isfinite(np.take_along_axis(d_seen, order, 1))] = -1
        if out.shape[1] < m:
            out = np.concatenate([out, np.full((n, m - out.shape[1]), -1)], axis=1)
        return out

    def fan(self, pos_m: np.ndarray, yaw_rad: np.ndarray, rects: np.ndarray, valid: np.ndarray,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ray fan: candidate building ids (N, K), per-ray first-hit candidate slot (N, R), its distance in
        metres (N, R; inf for a miss) and the 2D drone-to-building distances (N, B)."""
        n, b = valid.shape
        px, py = pos_m[:, 0], pos_m[:, 1]
        dist = rect_distance(px, py, rects)                                   # (N, B)
        # angular interval of each rectangle relative to the yaw
        cx = (rects[:, :, [0, 2, 2, 0]] - px[:, None, None]).astype(np.float32)
        cy = (rects[:, :, [1, 1, 3, 3]] - py[:, None, None]).astype(np.float32)
        c, s = np.cos(yaw_rad).astype(np.float32)[:, None, None], np.sin(yaw_rad).astype(np.float32)[:, None, None]
        ang = np.arctan2(cy * c - cx * s, cx * c + cy * s)                  # corner bearings in the camera frame
        a0, a1 = ang.min(axis=2), ang.max(axis=2)
        wraps = (a1 - a0) > np.pi                                            # straddles the back direction
        inside = dist <= 0.0
        cand = valid & ~wraps & (a1 >= -self.half_fov) & (a0 <= self.half_fov) & (dist <= self.cfg.max_range_m)
        cand |= valid & inside
        d_c = np.where(cand, dist, np.inf)
        k = min(self.k, b)
        if k < b:
            idx = np.argpartition(d_c, k - 1, axis=1)[:, :k]
        else:
            idx = np.broadcast_to(np.arange(b), (n, b)).copy()
        rows = np.arange(n)[:, None]
        r = rects[rows, idx].astype(np.float32)                              # (N, K, 4)
        ok = np.isfinite(d_c[rows, idx])                                    # (N, K)
        # ray fan (N, R) against (N, K)
        th = yaw_rad[:, None].astype(np.float32) + self.ray_rel[None, :]
        dx, dy = np.cos(th), np.sin(th)
        dx = np.where(np.abs(dx) < 1e-9, 1e-9, dx)
        dy = np.where(np.abs(dy) < 1e-9, 1e-9, dy)
        ix, iy = (1.0 / dx)[:, :, None], (1.0 / dy)[:, :, None]
        ox, oy = px.astype(np.float32)[:, None, None], py.astype(np.float32)[:, None, None]
        tx1 = (r[:, None, :, 0] - ox) * ix
        tx2 = (r[:, None, :, 2] - ox) * ix
        ty1 = (r[:, None, :, 1] - oy) * iy
        ty2 = (r[:, None, :, 3] - oy) * iy
        tnear = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
        tfar = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
        hit = (tnear <= tfar) & (tfar >= 0.0) & ok[:, None, :]
        t = np.where(hit, np.maximum(tnear, 0.0), np.inf)                     # (N, R, K)
        first = t.argmin(axis=2)                                             # (N, R)
        t_first = np.take_along_axis(t, first[:, :, None], 2)[:, :, 0]
        return idx, first, t_first, dist


def boxes_of(indices: np.ndarray, rects: np.ndarray, heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, M, 8, 3) vertices (district frame, m) of the buildings ``indices`` (N, M) and the (N, M) valid mask."""
    n, m = indices.shape
    ok = indices >= 0
    safe = np.where(ok, indices, 0)
    rows = np.arange(n)[:, None]
    v = box_vertices(rects[rows, safe], heights[rows, safe])
    v[~ok] = 0.0
    return v, ok
