"""Drone force model, batched over envs in numpy (the forces are then applied in PyBullet, which integrates).

Model (district frame, SI units), per physics substep for each drone with ground velocity ``vel_w_ms`` in local
wind ``wind_w_ms`` (horizontal field value, no vertical wind):

* Airspeed ``v_air = vel - wind``; aerodynamic drag ``D = -0.5 rho CdA |v_air| v_air`` (quadratic, 3D).
* Action ``a`` (3,) clipped to [-1, 1]; the horizontal part is scaled down to norm <= 1. Desired airspeed velocity
  ``v_des_xy = a_xy * top_airspeed``; desired climb rate ``v_des_z = a_z * max_climb`` limited by the altitude
  geofence (``floor_m`` .. ``ceiling_m``, DJI-style height limit): ``|v_z|`` toward a fence <= gain * distance.
* Horizontal thrust ``F_xy = 0.5 rho CdA |v_des| v_des + m kp_xy (v_des - v_air)_xy`` (drag feed-forward plus a
  P loop on airspeed), norm-limited to ``thrust_margin * D(top_airspeed)``. In still air this converges to exactly
  the commanded airspeed, so the top speed is ``top_airspeed``; a tailwind w adds w to the ground speed; a headwind
  stronger than the top speed gives a negative ground speed along the command (the paper's Fig. 9(d) trap).
* Vertical thrust ``F_z = m g + m kp_z (v_des_z - v_z)`` clipped to [0, max_vertical_thrust_g * m g].
* Total external force = thrust + drag (gravity is PyBullet's).

The vertical wind profile is flat: the 2D field (the CFD slice) applies unchanged at every altitude 0-61 m.
"""

from __future__ import annotations

import numpy as np

from sim_server.config import DroneConfig

G_MS2 = 9.81


def clip_actions(actions: np.ndarray) -> np.ndarray:
    """(N, 3) actions clipped to [-1, 1] with the horizontal part scaled to norm <= 1 (float64 copy)."""
    a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
    n_xy = np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2)
    s = 1.0 / np.maximum(n_xy, 1.0)
    a[:, 0] *= s
    a[:, 1] *= s
    return a


class ForceModel:
    """Precomputed constants of :class:`DroneConfig`; ``desired`` once per action, ``force`` every substep."""

    def __init__(self, cfg: DroneConfig) -> None:
        self.cfg = cfg
        self.k_drag = 0.5 * cfg.air_density_kgm3 * cfg.drag_area_m2          # N / (m/s)^2
        self.f_xy_max_n = cfg.thrust_margin * self.k_drag * cfg.top_airspeed_ms ** 2
        self.f_z_max_n = cfg.max_vertical_thrust_g * cfg.mass_kg * G_MS2
        self.m = cfg.mass_kg

    def desired(self, actions_clipped: np.ndarray, pos_w_m: np.ndarray) -> np.ndarray:
        """(N, 3) desired [airspeed vx, airspeed vy, climb rate] m/s from clipped actions and positions."""
        c = self.cfg
        v_des = np.empty_like(actions_clipped)
        v_des[:, :2] = actions_clipped[:, :2] * c.top_airspeed_ms
        vz = actions_clipped[:, 2] * c.max_climb_ms
        z = pos_w_m[:, 2]
        up = np.maximum(c.geofence_gain_per_s * (c.ceiling_m - z), 0.0)
        down = np.maximum(c.geofence_gain_per_s * (z - c.floor_m), 0.0)
        v_des[:, 2] = np.clip(vz, -down, up)
        return v_des

    def force(self, v_des: np.ndarray, vel_w_ms: np.ndarray, wind_xy_ms: np.ndarray) -> np.ndarray:
        """(N, 3) external force in newtons (thrust + drag), world frame."""
        v_air = vel_w_ms.copy()
        v_air[:, 0] -= wind_xy_ms[:, 0]
        v_air[:, 1] -= wind_xy_ms[:, 1]
        speed_air = np.sqrt((v_air * v_air).sum(axis=1))
        f = (-self.k_drag * speed_air)[:, None] * v_air                          # drag
        vd = v_des[:, :2]
        sd = np.sqrt((vd * vd).sum(axis=1))
        t_xy = (self.k_drag * sd)[:, None] * vd + (self.m * self.cfg.kp_xy_per_s) * (vd - v_air[:, :2])
        nt = np.sqrt((t_xy * t_xy).sum(axis=1))
        t_xy *= (np.minimum(1.0, self.f_xy_max_n / np.maximum(nt, 1e-9)))[:, None]
        t_z = self.m * G_MS2 + self.m * self.cfg.kp_z_per_s * (v_des[:, 2] - vel_w_ms[:, 2])
        f[:, :2] += t_xy
        f[:, 2] += np.clip(t_z, 0.0, self.f_z_max_n)
        return f
