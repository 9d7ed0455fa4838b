"""A safety filter on the policy's velocity command, computed from the drone's own 87-value observation only.

Why: the learned pilot's failures are dominated by collisions and leaving the district (docs/TRAINING.md), while
the few metres that decide a crash are a small input change for the network. A control-barrier-style filter is
the standard remedy in safe RL for drones: it leaves the command alone far from obstacles and removes only the
part that would close on a wall faster than the wall distance allows. It sees what the policy sees (the 3
perceived building boxes, the district edges from the position, the wind drift), nothing privileged.

Rule (district frame, per env, horizontal only). With the command's airspeed ``v_des = a_xy * top_airspeed`` and
the wind estimate ``w = drift * top_airspeed`` (obs 81-82: the drift equals the wind in steady flight), the
predicted ground velocity is ``v = v_des + w``. For each obstacle with unit direction ``u`` (drone -> nearest
point of a box footprint, or the outward normal of a district edge) at distance ``d``::

    v . u <= gain_per_s * (d - margin_m)          (approach no faster than the distance allows)

A violated constraint is removed by ``v_des -= (v . u - limit) u``; the obstacles are taken one after the other
(``passes`` sweeps). For the drone's airspeed loop (time constant tau = 0.5 s) the closed loop
``tau e'' + e' + gain e = 0`` of the gap ``e = d - margin`` is critically damped at ``gain = 1 / (4 tau)`` =
0.5 /s: the gap closes without overshoot. Finally ``|a_xy| <= 1`` as the sim clips it. The vertical command is
untouched (buildings are taller than the 61 m ceiling).

With ``ShieldConfig.map_keep`` > 0 (off by default) the filter also respects the nearest building footprints of
the district's map (:class:`MapFootprints`), for a drone that flies with its map as the wind server does: then a
wall the camera misses still bounds the command.

The filter is part of the environment for the learner (``ShieldedEnv`` wraps the vectorised env, so PPO and
DAgger train with it and evaluation flies with it) and is set by ``ShieldConfig`` in the training config.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from sim_server.observation import BOX_SCALE_M, BOX_SLICE, DISTRICT_KEY, DRIFT_SLICE, N_BOX, POS_SLICE
from trainer.config import ShieldConfig
from trainer.escape import StuckEscape

POS_START, DRIFT_START = POS_SLICE.start, DRIFT_SLICE.start
N_BOXES, N_VERTICES = N_BOX, 8


def _side(district_m: torch.Tensor | float, raw: torch.Tensor) -> torch.Tensor:
    """Each row's district side as an (N, 1) tensor of ``raw``'s dtype (a float: the same for every row)."""
    side = torch.as_tensor(district_m, dtype=raw.dtype)
    return side.reshape(-1, 1).expand(raw.shape[0], 1) if side.numel() == 1 else side.reshape(raw.shape[0], 1)


def box_rects_w(raw: torch.Tensor, district_m: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
    """The 3 perceived boxes' footprints in the district frame from the RAW observation (N, 87) and each env's
    district side ``district_m`` (N, 1) m: rects (N, 3, 4) = (x_min, y_min, x_max, y_max) m, and present (N, 3)."""
    n = raw.shape[0]
    v = raw[:, BOX_SLICE].reshape(n, N_BOXES, N_VERTICES, 3)
    ok = v.abs().sum(dim=(2, 3)) > 0
    pos = (raw[:, POS_START:POS_START + 2] * _side(district_m, raw)).unsqueeze(1)   # (N, 1, 2)
    lo, hi = v[..., :2].amin(dim=2) * BOX_SCALE_M + pos, v[..., :2].amax(dim=2) * BOX_SCALE_M + pos
    return torch.cat([lo, hi], dim=-1), ok


def obstacle_directions(raw: torch.Tensor, district_m: torch.Tensor | float, rects_w: torch.Tensor | None = None,
                        rects_ok: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Unit directions u (N, K, 2) drone -> obstacle, distances d (N, K) m and a present mask (N, K) for the
    footprints ``rects_w`` (N, M, 4) (default: the 3 perceived boxes; nearest point of each) followed by the W,
    E, S, N district edges (K = M + 4), from the RAW observation (N, 87)."""
    n = raw.shape[0]
    if rects_w is None or rects_ok is None:
        rects_w, rects_ok = box_rects_w(raw, district_m)
    side = _side(district_m, raw)                                                   # (N, 1)
    pos = raw[:, POS_START:POS_START + 2] * side                                     # (N, 2)
    p = pos.unsqueeze(1)
    q = torch.minimum(torch.maximum(p, rects_w[..., :2]), rects_w[..., 2:]) - p      # drone -> nearest point
    d_box = torch.sqrt((q * q).sum(dim=-1))
    u_box = q / d_box.clamp_min(1e-6).unsqueeze(-1)
    L = side[:, 0]
    d_edge = torch.stack([pos[:, 0], L - pos[:, 0], pos[:, 1], L - pos[:, 1]], dim=-1)
    u_edge = torch.tensor([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]], dtype=raw.dtype).expand(n, 4, 2)
    u = torch.cat([u_box, u_edge], dim=1)
    d = torch.cat([d_box, d_edge], dim=1)
    ok = torch.cat([rects_ok, torch.ones(n, 4, dtype=torch.bool)], dim=1)
    return u, d, ok


def clip_actions(actions: torch.Tensor) -> torch.Tensor:
    """(N, 3) actions as the sim applies them: clipped to [-1, 1], the horizontal part scaled to norm <= 1."""
    a = actions.clamp(-1.0, 1.0)
    return torch.cat([a[:, :2] / torch.clamp(a[:, :2].norm(dim=-1, keepdim=True), min=1.0), a[:, 2:]], dim=-1)


def shield_actions(raw: torch.Tensor, actions: torch.Tensor, cfg: ShieldConfig, *,
                   district_m: torch.Tensor | float, top_airspeed_ms: float,
                   rects_w: torch.Tensor | None = None, rects_ok: torch.Tensor | None = None) -> torch.Tensor:
    """The filtered actions (N, 3) for RAW observations (N, 87) and policy actions (N, 3) (module docstring);
    ``district_m`` (N, 1) each env's district side, ``top_airspeed_ms`` the drone's (``DroneConfig``);
    ``rects_w`` / ``rects_ok`` (N, M, 4) / (N, M): the footprints to respect (default: the 3 perceived boxes)."""
    a = clip_actions(actions)
    u, d, ok = obstacle_directions(raw.to(a.dtype), district_m, rects_w, rects_ok)
    top = float(top_airspeed_ms)
    v_des = a[:, :2] * top
    wind = raw[:, DRIFT_START:DRIFT_START + 2].to(a.dtype) * top
    limit = cfg.gain_per_s * (d - cfg.margin_m)                                     # (N, K) m/s
    for _ in range(cfg.passes):
        for k in range(u.shape[1]):
            excess = ((v_des + wind) * u[:, k]).sum(dim=-1) - limit[:, k]
            excess = torch.where(ok[:, k], excess.clamp_min(0.0), torch.zeros_like(excess))
            v_des = v_des - excess.unsqueeze(-1) * u[:, k]
    xy = v_des / top
    xy = xy / torch.clamp(xy.norm(dim=-1, keepdim=True), min=1.0)
    return torch.cat([xy, a[:, 2:]], dim=-1)


class FootprintMemory:
    """The footprints perceived in each env's last ``steps`` observations (district frame), so that a wall that
    leaves the camera's view beside the drone is still respected; cleared per env at its episode's end.
    Of the remembered footprints the ``keep`` nearest (after de-duplication by distance) become constraints."""

    def __init__(self, num_envs: int, steps: int, keep: int = 4) -> None:
        self.steps, self.keep = steps, keep
        self.rects = torch.zeros(num_envs, steps * N_BOXES, 4)
        self.ok = torch.zeros(num_envs, steps * N_BOXES, dtype=torch.bool)
        self._slot = 0

    def add(self, raw: torch.Tensor, district_m: torch.Tensor | float) -> None:
        r, ok = box_rects_w(raw, district_m)
        j = slice(self._slot * N_BOXES, (self._slot + 1) * N_BOXES)
        self.rects[:, j], self.ok[:, j] = r, ok
        self._slot = (self._slot + 1) % self.steps

    def clear(self, env_ids: torch.Tensor) -> None:
        self.ok[env_ids] = False

    def nearest(self, raw: torch.Tensor, district_m: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, keep, 4) rects and (N, keep) mask: the nearest distinct remembered footprints."""
        pos = (raw[:, POS_START:POS_START + 2] * _side(district_m, raw)).unsqueeze(1)
        q = torch.minimum(torch.maximum(pos, self.rects[..., :2]), self.rects[..., 2:]) - pos
        d = torch.where(self.ok, (q * q).sum(dim=-1), torch.full_like(q[..., 0], float("inf")))
        d_sorted, order = torch.sort(d, dim=1)
        rects = torch.gather(self.rects, 1, order.unsqueeze(-1).expand(-1, -1, 4))
        dup = torch.zeros_like(d_sorted, dtype=torch.bool)      # the same building from several steps: adjacent
        dup[:, 1:] = (rects[:, 1:] - rects[:, :-1]).abs().amax(dim=-1) < 0.5
        d_sorted = torch.where(dup, torch.full_like(d_sorted, float("inf")), d_sorted)
        d2, order2 = torch.sort(d_sorted, dim=1)
        k = min(self.keep, d2.shape[1])
        rects = torch.gather(rects, 1, order2[:, :k].unsqueeze(-1).expand(-1, -1, 4))
        return rects, torch.isfinite(d2[:, :k])


class MapFootprints:
    """Each env's building footprints from the district's map (``env.scenes``: the layout, which a deployed drone
    has as the wind server does), refreshed when an env's scene changes; :meth:`nearest` gives the ``keep``
    nearest to the observed position. For ``ShieldConfig.map_keep`` > 0: a filter that does not depend on the
    camera seeing the wall."""

    FAR = (-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3)    # padding footprint, never among the nearest

    def __init__(self, env: Any, keep: int) -> None:
        if not (hasattr(env, "privileged") and hasattr(env, "scenes")):
            raise TypeError(f"ShieldConfig.map_keep needs an env with privileged() and scenes() (DistrictVecEnv), "
                            f"got {type(env).__name__}")
        self.env, self.keep = env, int(keep)
        n = int(env.num_envs)
        self.rects = torch.tensor(self.FAR).repeat(n, 1, 1)           # (N, B, 4) m, district frame
        self.ok = torch.zeros(n, 1, dtype=torch.bool)
        self._scene_id = torch.full((n,), -1, dtype=torch.int64)

    def _refresh(self) -> None:
        sid = torch.from_numpy(np.array(self.env.privileged().scene_id, dtype=np.int64))
        changed = torch.nonzero(sid != self._scene_id).reshape(-1)
        if not changed.numel():
            return
        for i, sc in zip(changed.tolist(), self.env.scenes(changed.numpy())):    # at resets only
            r = torch.from_numpy(np.array(sc.rects_m, dtype=np.float32)).reshape(-1, 4)
            if r.shape[0] > self.rects.shape[1]:
                grow = r.shape[0] - self.rects.shape[1]
                self.rects = torch.cat([self.rects, torch.tensor(self.FAR).repeat(self.rects.shape[0], grow, 1)], 1)
                self.ok = torch.cat([self.ok, torch.zeros(self.ok.shape[0], grow, dtype=torch.bool)], 1)
            self.rects[i] = torch.tensor(self.FAR)
            self.rects[i, :r.shape[0]] = r
            self.ok[i] = False
            self.ok[i, :r.shape[0]] = True
        self._scene_id = sid

    def nearest(self, raw: torch.Tensor, district_m: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, keep, 4) footprints and (N, keep) mask: the map's ``keep`` nearest to each env's observed position."""
        self._refresh()
        pos = (raw[:, POS_START:POS_START + 2] * _side(district_m, raw)).unsqueeze(1)
        q = torch.minimum(torch.maximum(pos, self.rects[..., :2]), self.rects[..., 2:]) - pos
        d = torch.where(self.ok, q.norm(dim=-1), torch.full_like(q[..., 0], float("inf")))
        k = min(self.keep, d.shape[1])
        order = torch.topk(d, k, dim=1, largest=False).indices
        rects = torch.gather(self.rects, 1, order.unsqueeze(-1).expand(-1, -1, 4))
        return rects, torch.gather(self.ok, 1, order)


class ShieldedEnv:
    """The vectorised env with :func:`shield_actions` between the learner and the simulator; every other
    attribute is the wrapped env's. Keeps the last raw observation and a :class:`FootprintMemory` of the
    footprints perceived in the last ``ShieldConfig.memory_steps`` steps of each episode (and, with
    ``ShieldConfig.map_keep``, a :class:`MapFootprints` of the district's map). With
    ``ShieldConfig.escape`` the stuck recovery (trainer/escape.py, evaluation only) edits the commands first."""

    def __init__(self, env: Any, cfg: ShieldConfig) -> None:
        self._env = env
        self.shield_cfg = cfg
        self.top_airspeed_ms = float(env.cfg.drone.top_airspeed_ms)
        self.memory = FootprintMemory(env.num_envs, cfg.memory_steps, cfg.memory_keep)
        self.map = MapFootprints(env, cfg.map_keep) if cfg.map_keep > 0 else None
        self.escape: StuckEscape | None = None
        if cfg.escape:
            self.escape = StuckEscape(env.num_envs, env.cfg.control_hz, window_s=cfg.escape_window_s,
                                      min_progress_m=cfg.escape_progress_m, detour_s=cfg.escape_detour_s,
                                      terminal_m=cfg.escape_terminal_m, growth=cfg.escape_growth,
                                      top_airspeed_ms=self.top_airspeed_ms,
                                      max_climb_ms=float(env.cfg.drone.max_climb_ms))
        self._keep(env.get_observations())

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)

    def _keep(self, obs: Any) -> None:
        self._last, self._side = obs["policy"], obs[DISTRICT_KEY]

    def get_observations(self) -> Any:
        obs = self._env.get_observations()
        self._keep(obs)
        return obs

    def set_task(self, task: Any) -> Any:
        out = self._env.set_task(task)      # resets the envs: forget, and refresh the observation
        every = torch.arange(self.memory.ok.shape[0])
        self.memory.clear(every)
        if self.escape is not None:
            self.escape.clear(every)
        self.get_observations()
        return out

    def step(self, actions: torch.Tensor) -> Any:
        cfg = self.shield_cfg
        self.memory.add(self._last, self._side)
        rects, ok = self.memory.nearest(self._last, self._side)
        if self.map is not None:
            m_rects, m_ok = self.map.nearest(self._last, self._side)
            rects, ok = torch.cat([rects, m_rects], dim=1), torch.cat([ok, m_ok], dim=1)
        if self.escape is not None:
            actions = self.escape(self._last, actions, self._side)
        out = self._env.step(shield_actions(self._last, actions, cfg, district_m=self._side,
                                            top_airspeed_ms=self.top_airspeed_ms, rects_w=rects, rects_ok=ok))
        self._keep(out[0])
        done = torch.nonzero(out[2] > 0).reshape(-1)
        if done.numel():
            self.memory.clear(done)
            if self.escape is not None:
                self.escape.clear(done)
        return out
