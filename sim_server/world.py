"""One PyBullet DIRECT world holding every env of a process: each env's district at its own offset.

Layout choices (measured with pybullet 3.2.7 on the development CPU; see benchmarks/sim_speed.py):

* Each env's buildings are ONE static body: a concave triangle mesh of all its boxes (12 triangles each,
  ``GEOM_FORCE_CONCAVE_TRIMESH``, useMaximalCoordinates). Measured alternatives: 49 separate bodies cost ~10 ms
  per district to build; a compound (``createCollisionShapeArray``) silently keeps only its FIRST 16 children in
  pybullet 3.2.7, so it needs 4 bodies (~0.33 ms each to create, the main cost of a reset).
* pybullet cannot free a collision shape once a body used it (``removeCollisionShape`` reports it as used), and
  every body in the world costs ~0.075 us per physics step even when parked out of the way. So the mesh
  SHAPES are cached per distinct layout (key: bytes of rects and heights; tens of KB each, never freed) and a layout
  change removes the env's bodies and creates new ones from the cached shapes: memory is bounded by the layout
  pool (``SimConfig.n_layouts``) and the world only ever holds the districts in use.
* Drones are 0.25 m spheres (mass 0.907 kg, Bullet damping 0) in collision group 2 / mask 1, the districts in
  group 1 / mask 3 (set explicitly: Bullet's default group for statics is 2, which made drones pass through; mask
  bit 1 lets rays hit them): drones hit buildings but never each other. There is no ground body (an infinite
  plane overlaps every drone and cost ~1.7 us per drone-substep): ground contact is z < radius.
* Per physics substep the only per-drone call is ``applyExternalForce`` (the drag needs the velocity: it is
  predicted in numpy with Bullet's own contact-free update, v += (F/m + g) dt, x += v dt, and the true position and
  velocity are read back from PyBullet once per action; a test checks they agree).
  Contacts come from one world-wide ``getContactPoints()`` per substep.
* The camera mode renders in a separate small client per env (sim_server/camera.py): TinyRenderer's cost grows
  with every body in the client (3.8 ms per 64x48 image with 16 districts in one world, ~0.7 ms with one).

Env ``i`` has offset ``offsets_m[i]`` (world = district + offset). Districts are ``spacing_m`` apart, so that a
camera with a far plane below ``spacing_m - district size`` never sees another env's district.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from protocol.layout import DISTRICT_SIZE_M
from sim_server.config import DroneConfig

_QUADS = [(0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
_BOX_TRIANGLES = np.array([[q[0], q[1], q[2], q[0], q[2], q[3]] for q in _QUADS]).reshape(-1)
"""Triangle indices of a box with vertices 0-3 at the bottom (CCW) and 4-7 on top."""


class PyBulletWorld:
    def __init__(self, num_envs: int, drone: DroneConfig, dt_physics_s: float, district_size_m: float = DISTRICT_SIZE_M,
                 spacing_m: float | None = None) -> None:
        self.n = int(num_envs)
        self.dt = float(dt_physics_s)
        self.radius_m = float(drone.radius_m)
        self.mass_kg = float(drone.mass_kg)
        self.cid = p.connect(p.DIRECT)
        c = self.cid
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(self.dt, physicsClientId=c)
        p.setPhysicsEngineParameter(numSubSteps=0, physicsClientId=c)
        spacing = float(spacing_m or district_size_m + 700.0)
        cols = int(math.ceil(math.sqrt(self.n)))
        idx = np.arange(self.n)
        self.offsets_m = np.stack([(idx % cols) * spacing, (idx // cols) * spacing, np.zeros(self.n)], axis=1)
        sph = p.createCollisionShape(p.GEOM_SPHERE, radius=drone.radius_m, physicsClientId=c)
        self.drone_ids: list[int] = []
        for i in range(self.n):
            d = p.createMultiBody(drone.mass_kg, sph, -1, basePosition=(self.offsets_m[i] + [1.0, 1.0, 30.0]).tolist(),
                                  physicsClientId=c)
            p.setCollisionFilterGroupMask(d, -1, 2, 1, physicsClientId=c)
            p.changeDynamics(d, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
            self.drone_ids.append(d)
        self._drone_of_body = {d: i for i, d in enumerate(self.drone_ids)}
        self.city: list[tuple[list[int], int, bytes] | None] = [None] * self.n
        self._shapes: dict[bytes, list[int]] = {}
        self.pos_w_m = np.zeros((self.n, 3))     # world frame (with offset)
        self.vel_w_ms = np.zeros((self.n, 3))

    # ----- layouts -----
    def set_buildings(self, env_id: int, rects_m: np.ndarray, heights_m: np.ndarray) -> None:
        """Replace env ``env_id``'s district by boxes ``[xmin, ymin, xmax, ymax]`` x [0, h] (district frame)."""
        c = self.cid
        rects_m = np.asarray(rects_m, np.float64).reshape(-1, 4)
        heights_m = np.asarray(heights_m, np.float64)
        key = rects_m.tobytes() + heights_m.tobytes()
        old = self.city[env_id]
        if old is not None:
            if old[2] == key:
                return
            for body in old[0]:
                p.removeBody(body, physicsClientId=c)
            self.city[env_id] = None
        if rects_m.shape[0] == 0:
            return
        shapes = self._shapes.get(key)
        if shapes is None:
            shapes = self._make_shapes(rects_m, heights_m)
            self._shapes[key] = shapes
        base = self.offsets_m[env_id].tolist()
        bodies = []
        for cs in shapes:
            body = p.createMultiBody(0, cs, -1, basePosition=base, useMaximalCoordinates=True, physicsClientId=c)
            p.setCollisionFilterGroupMask(body, -1, 1, 3, physicsClientId=c)
            bodies.append(body)
        self.city[env_id] = (bodies, -1, key)

    def _make_shapes(self, rects_m: np.ndarray, heights_m: np.ndarray) -> list[int]:
        """One static concave triangle mesh (12 triangles per box) for the whole district."""
        r, h = rects_m, heights_m
        nb = r.shape[0]
        x = np.stack([r[:, 0], r[:, 2], r[:, 2], r[:, 0]], 1)
        y = np.stack([r[:, 1], r[:, 1], r[:, 3], r[:, 3]], 1)
        verts = np.zeros((nb, 8, 3))
        verts[:, :4, 0], verts[:, 4:, 0] = x, x
        verts[:, :4, 1], verts[:, 4:, 1] = y, y
        verts[:, 4:, 2] = h[:, None]
        idx = (_BOX_TRIANGLES[None, :] + 8 * np.arange(nb)[:, None]).reshape(-1)
        return [p.createCollisionShape(p.GEOM_MESH, vertices=verts.reshape(-1, 3).tolist(), indices=idx.tolist(),
                                       flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=self.cid)]

    # ----- drones -----
    def reset_drones(self, env_ids: np.ndarray, pos_m: np.ndarray, vel_ms: np.ndarray) -> None:
        """Place drones (district-frame positions, m; velocities m/s), orientation identity."""
        c = self.cid
        for j, i in enumerate(env_ids.tolist()):
            w = pos_m[j] + self.offsets_m[i]
            d = self.drone_ids[i]
            p.resetBasePositionAndOrientation(d, w.tolist(), (0, 0, 0, 1), physicsClientId=c)
            p.resetBaseVelocity(d, vel_ms[j].tolist(), (0, 0, 0), physicsClientId=c)
            self.pos_w_m[i] = w
            self.vel_w_ms[i] = vel_ms[j]

    def substep(self, force_n: np.ndarray) -> np.ndarray:
        """Apply (N, 3) world forces at the drones, step once; updates velocity/position estimates.
        Returns (N,) bool: drone touched a building (PyBullet contact) or the ground (z < radius; there is no
        ground body: an infinite plane overlaps every drone and costs ~1.7 us per drone-substep)."""
        c = self.cid
        apply = p.applyExternalForce
        frame = p.WORLD_FRAME
        fl = force_n.tolist()
        pl = self.pos_w_m.tolist()
        for i, d in enumerate(self.drone_ids):
            apply(d, -1, fl[i], pl[i], frame, physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        # Bullet's own update without contacts (semi-implicit Euler, damping 0): v += (F/m + g) dt; x += v dt.
        # The true state is read back once per action (read_state); contacts end the episode anyway.
        self.vel_w_ms += force_n * (self.dt / self.mass_kg)
        self.vel_w_ms[:, 2] -= 9.81 * self.dt
        self.pos_w_m += self.vel_w_ms * self.dt
        hit = self.pos_w_m[:, 2] < self.radius_m
        cps = p.getContactPoints(physicsClientId=c)
        if cps:
            for cp in cps:
                for b in (cp[1], cp[2]):
                    j = self._drone_of_body.get(b)
                    if j is not None:
                        hit[j] = True
        return hit

    def read_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact positions and velocities from PyBullet (world frame), also stored as the new estimates."""
        c = self.cid
        getp, getv = p.getBasePositionAndOrientation, p.getBaseVelocity
        ids = self.drone_ids
        self.pos_w_m = np.array([getp(d, physicsClientId=c)[0] for d in ids])
        self.vel_w_ms = np.array([getv(d, physicsClientId=c)[0] for d in ids])
        return self.pos_w_m, self.vel_w_ms

    def close(self) -> None:
        if self.cid is not None and self.cid >= 0:
            try:
                p.disconnect(physicsClientId=self.cid)
            finally:
                self.cid = -1

