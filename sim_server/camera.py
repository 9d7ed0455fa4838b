"""Camera perception: a front depth + segmentation camera (PyBullet ER_TINY_RENDERER) -> OpenCV 2D boxes -> 3D
boxes (8 vertices) of the 3 nearest visible buildings. Same output as the oracle (sim_server/perception.py).

Camera: at the drone, yaw as the oracle's (along the horizontal velocity, see PerceptionConfig), pitch 0,
``hfov_deg`` horizontal FOV, ``width_px`` x ``height_px``, far plane ``max_range_m``. The segmentation id plays the
2D instance detector (link index = building); the geometry comes only from the depth pixels.

Lifting (documented method; the district's buildings are axis-aligned boxes standing on the ground):

1. ``cv2.boundingRect`` of each building's mask gives its 2D box; its pixels inside are lifted to 3D with the
   linearised depth (``far*near / (far - (far - near) d)``, the distance along the optical axis).
2. Each lifted pixel is assigned to a face by the image-row gradient of its 3D point: a step mostly in y means the
   pixel is on an x-face (x = const), mostly in x a y-face. A face's coordinate is the median of its pixels.
3. Footprint completion: the visible face(s) give the near side(s). With a corner in view (both faces seen) each
   face's far end gives the other dimension (the x-face spans the full y extent unless clipped by the FOV or an
   occluder; an extent below ``min_side_m``, the smallest building side, counts as clipped and takes the prior). With one face seen, its visible width gives one dimension and the unseen depth is the footprint
   prior ``footprint_prior_m`` (59.4 m, the mean side of the 40-79 m buildings).
4. Height: the highest lifted point when the roof edge is in the image, otherwise max(highest point,
   ``height_prior_m``); bottom at the ground (z = 0).
5. The 3 buildings with the nearest lifted points (horizontal distance) are reported, nearest first.

``compare_to_oracle`` measures the vertex error (metres) and the wrong-building rate against the oracle.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pybullet as p

from protocol.layout import DISTRICT_SIZE_M
from sim_server.config import PerceptionConfig
from sim_server.district import box_vertices

_OBJ_MASK = (1 << 24) - 1



class CameraPerception:
    """Renders each env in its own small DIRECT client (its district's buildings as the links of one body,
    district frame): TinyRenderer's cost grows with every body in the client, so sharing the physics world (all envs'
    districts) made a 64x48 image 3.8 ms instead of ~0.7 ms."""

    def __init__(self, cfg: PerceptionConfig, num_envs: int) -> None:
        self.cfg = cfg
        w, h = cfg.width_px, cfg.height_px
        self.tan_h = math.tan(math.radians(cfg.hfov_deg) / 2)
        self.tan_v = self.tan_h * h / w
        self.vfov_deg = math.degrees(2 * math.atan(self.tan_v))
        self.proj = p.computeProjectionMatrixFOV(self.vfov_deg, w / h, cfg.near_m, cfg.max_range_m)
        u = (np.arange(w) + 0.5 - w / 2) / (w / 2) * self.tan_h     # right
        v = (h / 2 - np.arange(h) - 0.5) / (h / 2) * self.tan_v     # up
        self.ray_u, self.ray_v = np.meshgrid(u, v)                  # (H, W)
        self.hscale = np.sqrt(1.0 + self.ray_u ** 2)                # optical-axis depth -> horizontal distance
        self.cids = [p.connect(p.DIRECT) for _ in range(num_envs)]
        self.bodies: list[list[int]] = [[] for _ in range(num_envs)]
        self._shapes: list[dict[bytes, list[int]]] = [{} for _ in range(num_envs)]
        self.size_m = np.full(num_envs, DISTRICT_SIZE_M)
        self.last_images: list[tuple[np.ndarray, np.ndarray]] = []

    def set_buildings(self, env_id: int, rects_m: np.ndarray, heights_m: np.ndarray,
                      district_size_m: float = DISTRICT_SIZE_M) -> None:
        """The env's district as ONE fixed-base multibody with a link per building (render clients never step;
        one createMultiBody is ~1 ms against ~7 ms for 49 bodies). Box shapes are cached per layout."""
        c = self.cids[env_id]
        for b in self.bodies[env_id]:
            p.removeBody(b, physicsClientId=c)
        self.bodies[env_id] = []
        r = np.asarray(rects_m, np.float64).reshape(-1, 4)
        h = np.asarray(heights_m, np.float64)
        nb = r.shape[0]
        if nb:
            key = r.tobytes() + h.tobytes()
            cache = self._shapes[env_id]
            shapes = cache.get(key)
            half = np.stack([(r[:, 2] - r[:, 0]) / 2, (r[:, 3] - r[:, 1]) / 2, h / 2], 1)
            ctr = np.stack([(r[:, 0] + r[:, 2]) / 2, (r[:, 1] + r[:, 3]) / 2, h / 2], 1)
            if shapes is None:
                shapes = [p.createCollisionShape(p.GEOM_BOX, halfExtents=x.tolist(), physicsClientId=c) for x in half]
                cache[key] = shapes
            body = p.createMultiBody(
                0, -1, -1, [0, 0, 0], linkMasses=[0.0] * nb, linkCollisionShapeIndices=shapes,
                linkVisualShapeIndices=[-1] * nb, linkPositions=ctr.tolist(), linkOrientations=[[0, 0, 0, 1]] * nb,
                linkInertialFramePositions=[[0, 0, 0]] * nb, linkInertialFrameOrientations=[[0, 0, 0, 1]] * nb,
                linkParentIndices=[0] * nb, linkJointTypes=[p.JOINT_FIXED] * nb, linkJointAxis=[[0, 0, 1]] * nb,
                physicsClientId=c)
            self.bodies[env_id] = [body]
        self.size_m[env_id] = district_size_m

    def render(self, env_id: int, eye_m: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) linear depth in metres along the optical axis and (H, W) building index (-1: none)."""
        c = self.cfg
        fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        view = p.computeViewMatrix(eye_m.tolist(), (eye_m + fwd).tolist(), [0, 0, 1])
        _, _, _, depth, seg = p.getCameraImage(c.width_px, c.height_px, view, self.proj, shadow=0,
                                               renderer=p.ER_TINY_RENDERER,
                                               flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
                                               physicsClientId=self.cids[env_id])
        depth = np.asarray(depth, np.float64).reshape(c.height_px, c.width_px)
        seg = np.asarray(seg, np.int64).reshape(c.height_px, c.width_px)
        far, near = c.max_range_m, c.near_m
        z = far * near / (far - (far - near) * depth)
        body = self.bodies[env_id][0] if self.bodies[env_id] else -2
        bid = np.where((seg >= 0) & ((seg & _OBJ_MASK) == body), (seg >> 24) - 1, -1)   # link index = building
        return z, bid

    def perceive(self, pos_m: np.ndarray, yaw_rad: np.ndarray, rects: np.ndarray, heights: np.ndarray,
                 valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) building ids (the detector's instance ids, for evaluation), (N, 3, 8, 3) estimated vertices in
        the district frame, (N, 3) valid mask."""
        n, m = pos_m.shape[0], self.cfg.n_buildings
        ids = np.full((n, m), -1, np.int64)
        verts = np.zeros((n, m, 8, 3))
        ok = np.zeros((n, m), bool)
        self.last_images = []
        for i in range(n):
            z, bid = self.render(i, pos_m[i], float(yaw_rad[i]))
            self.last_images.append((z, bid))
            for k, (b, box) in enumerate(self.lift(z, bid, pos_m[i], float(yaw_rad[i]), self.size_m[i])[:m]):
                ids[i, k] = b
                verts[i, k] = box
                ok[i, k] = True
        return ids, verts, ok

    def lift(self, z: np.ndarray, bid: np.ndarray, eye_m: np.ndarray, yaw: float, size_m: float,
             ) -> list[tuple[int, np.ndarray]]:
        """Estimated (8, 3) boxes of the ``n_buildings`` nearest visible buildings, nearest first."""
        c = self.cfg
        cy, sy = math.cos(yaw), math.sin(yaw)
        hit = bid >= 0
        if not hit.any():
            return []
        # horizontal distance of each pixel's point: z * |fwd + u * right|
        dist = z * self.hscale
        b_hit = bid[hit]
        counts = np.bincount(b_hit)
        uniq = np.nonzero(counts >= c.min_pixels)[0]
        if uniq.size == 0:
            return []
        dmin = np.array([dist[bid == b].min() for b in uniq.tolist()])
        found = []
        for j in np.argsort(dmin)[: c.n_buildings].tolist():
            if not np.isfinite(dmin[j]):
                break
            b = int(uniq[j])
            mask = (bid == b).astype(np.uint8)
            x0, y0, w, h = cv2.boundingRect(mask)                    # the 2D box
            sub = mask[y0:y0 + h, x0:x0 + w].astype(bool)
            zz = z[y0:y0 + h, x0:x0 + w]
            uu = self.ray_u[y0:y0 + h, x0:x0 + w]
            X = eye_m[0] + zz * (cy + uu * sy)
            Y = eye_m[1] + zz * (sy - uu * cy)
            top = float((eye_m[2] + zz * self.ray_v[y0:y0 + h, x0:x0 + w])[sub].max())
            rect = np.clip(self._footprint(X, Y, sub, eye_m), 0.0, size_m)
            hgt = top if y0 > 0 else max(top, c.height_prior_m)     # roof edge in view?
            found.append((b, _box(rect, hgt)))
        return found

    def close(self) -> None:
        for c in self.cids:
            try:
                p.disconnect(physicsClientId=c)
            except p.error:
                pass
        self.cids = []

    def _footprint(self, X: np.ndarray, Y: np.ndarray, sub: np.ndarray, eye: np.ndarray) -> np.ndarray:
        """[xmin, ymin, xmax, ymax] from the lifted pixels (method in the module docstring)."""
        prior = self.cfg.footprint_prior_m
        pair = sub[:, 1:] & sub[:, :-1]
        Xl, Yl = X[:, :-1], Y[:, :-1]
        step_y = np.abs(Y[:, 1:] - Yl) > np.abs(X[:, 1:] - Xl)
        xf, yf = pair & step_y, pair & ~step_y           # x = const face / y = const face
        has_x, has_y = int(xf.sum()) >= 2, int(yf.sum()) >= 2
        if has_x:
            x_f = float(Xl[xf].mean())                    # a face is planar: mean = median
            sx = 1.0 if eye[0] < x_f else -1.0            # the building extends away from the drone
        if has_y:
            y_f = float(Yl[yf].mean())
            sy = 1.0 if eye[1] < y_f else -1.0
        if has_x and has_y:
            yx, xy = Y[:, 1:][xf], X[:, 1:][yf]
            y_far = float(yx.max()) if sy > 0 else float(yx.min())
            x_far = float(xy.max()) if sx > 0 else float(xy.min())
            if abs(y_far - y_f) < self.cfg.min_side_m:    # clipped or a sliver: no building is that thin
                y_far = y_f + sy * prior
            if abs(x_far - x_f) < self.cfg.min_side_m:
                x_far = x_f + sx * prior
            return np.array([min(x_f, x_far), min(y_f, y_far), max(x_f, x_far), max(y_f, y_far)])
        Xs, Ys = X[sub], Y[sub]
        if has_x:
            x_far = x_f + sx * prior
            return np.array([min(x_f, x_far), float(Ys.min()), max(x_f, x_far), float(Ys.max())])
        if has_y:
            y_far = y_f + sy * prior
            return np.array([float(Xs.min()), min(y_f, y_far), float(Xs.max()), max(y_f, y_far)])
        cx, cy = float(np.median(Xs)), float(np.median(Ys))
        return np.array([cx - prior / 2, cy - prior / 2, cx + prior / 2, cy + prior / 2])


def _box(rect: np.ndarray, h: float) -> np.ndarray:
    """(8, 3) vertices of one box in the VERTEX_BITS order (fast path of district.box_vertices)."""
    x0, y0, x1, y1 = rect.tolist()
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x0, y1, 0.0], [x1, y1, 0.0],
                     [x0, y0, h], [x1, y0, h], [x0, y1, h], [x1, y1, h]])


def compare_to_oracle(cam_ids: np.ndarray, cam_verts: np.ndarray, cam_ok: np.ndarray, oracle_ids: np.ndarray,
                      rects: np.ndarray, heights: np.ndarray) -> dict[str, float]:
    """Vertex error of camera boxes against the true boxes of the same buildings (mean over the 8 vertices, m),
    and the wrong-building rate (oracle slots whose building differs from the camera's in that slot)."""
    n, m = oracle_ids.shape
    errs, wrong, slots = [], 0, 0
    for i in range(n):
        for k in range(m):
            o = int(oracle_ids[i, k])
            if o >= 0:
                slots += 1
                wrong += int(cam_ids[i, k] != o)
            if cam_ok[i, k] and cam_ids[i, k] >= 0:
                b = int(cam_ids[i, k])
                true = box_vertices(rects[i, b], heights[i, b])
                errs.append(float(np.linalg.norm(cam_verts[i, k] - true, axis=1).mean()))
    return {"vertex_error_m_mean": float(np.mean(errs)) if errs else float("nan"),
            "vertex_error_m_median": float(np.median(errs)) if errs else float("nan"),
            "wrong_building_rate": wrong / slots if slots else float("nan"),
            "n_boxes": len(errs), "n_oracle_slots": slots}
