"""Stuck recovery: a rule on top of the learned pilot that breaks its "local entrapment" (the paper's Fig. 9d).

Why: the shipped policy's remaining failures are time-outs, and most of them are not slow flights but the drone
stuck for good (docs/TRAINING.md, "Where the policy fails": with a 600 s limit only 9 of 144 successes took longer than 180 s):
hovering in the lee of a building in front of a jet, pressed against a wall, or 20-30 m short of the target.
This rule sees only what the policy sees (the 87-value observation) and acts only when the drone has stopped
closing on its target:

* progress ``p`` = the 3D distance to the target ``window_s`` ago minus now (m), from the observation's target
  offset (x, y, z / district side);
* ``p < min_progress_m`` after at least ``window_s`` of policy flight -> **stuck**:
  - within ``terminal_m`` of the target: fly straight at it for the rest of the episode (ground velocity
    ``offset / 2 s`` capped at the top airspeed, the observed wind drift subtracted, climb ``dz / 2 s``);
  - else a **detour**: full airspeed perpendicular to the target direction for ``detour_s`` (x ``growth`` = 1.5
    for each further detour of the episode, sides alternating, the first towards the district's centre, away
    from the edges), the policy's own climb command kept; then the policy flies again and the window restarts.

Settings (``ShieldConfig.escape_*``: window 10 s, 5 m, detours of 8 s, terminal approach within 50 m) were fixed
before any measurement; the first-side rule was chosen on the surrogate's validation layouts in OpenFOAM wind
(towards the centre +0.039 success, with the wind +0.035, the terminal approach alone +0.016; docs/PILOTS.md).

The safety filter (trainer/shield.py) filters the result as it filters the policy's commands, so the rule never
drives into a wall. State per env, shaped ``(num_envs, ...)``; ``clear(env_ids)`` at each episode's end.
"""

from __future__ import annotations

import torch

from sim_server.observation import DRIFT_SLICE, POS_SLICE, TARGET_SLICE

POLICY, DETOUR, TERMINAL = 0, 1, 2


class StuckEscape:
    """Per-env stuck detector and recovery manoeuvre (module docstring) for ``num_envs`` envs at ``control_hz``."""

    def __init__(self, num_envs: int, control_hz: float, *, window_s: float, min_progress_m: float,
                 detour_s: float, terminal_m: float, top_airspeed_ms: float, max_climb_ms: float,
                 growth: float = 1.5) -> None:
        if window_s <= 0 or detour_s < 0 or control_hz <= 0 or top_airspeed_ms <= 0 or max_climb_ms <= 0 \
                or growth < 1.0:
            raise ValueError(f"StuckEscape: need window_s, control_hz and the drone's speeds > 0, detour_s >= 0 and "
                             f"growth >= 1; got window_s={window_s}, detour_s={detour_s}, control_hz={control_hz}, "
                             f"top_airspeed_ms={top_airspeed_ms}, max_climb_ms={max_climb_ms}, growth={growth}")
        self.growth = float(growth)
        self.window = max(1, int(round(window_s * control_hz)))
        self.detour_steps = int(round(detour_s * control_hz))     # 0: no detours, only the terminal approach
        self.min_progress_m, self.terminal_m = float(min_progress_m), float(terminal_m)
        self.top, self.climb = float(top_airspeed_ms), float(max_climb_ms)
        self.dist = torch.zeros(num_envs, self.window + 1)      # ring of the last window + 1 distances (m)
        self.filled = torch.zeros(num_envs, dtype=torch.long)   # policy steps since the window restarted
        self.mode = torch.zeros(num_envs, dtype=torch.long)
        self.left = torch.zeros(num_envs, dtype=torch.long)     # detour steps left
        self.side = torch.zeros(num_envs)                       # +1 left of the target direction, -1 right, 0 unset
        self.detours = torch.zeros(num_envs, dtype=torch.long)  # detours so far this episode
        self.dir = torch.zeros(num_envs, 2)                     # the running detour's unit airspeed direction
        self._t = 0
        self.triggered = torch.zeros(num_envs, dtype=torch.long)   # manoeuvres started this episode (diagnostics)
        self.stuck = torch.zeros(num_envs, dtype=torch.bool)       # the stuck test of the last call (HybridPilot)

    def clear(self, env_ids: torch.Tensor) -> None:
        """Forget the episodes of ``env_ids`` (their next step is a new episode's first)."""
        for buf in (self.filled, self.mode, self.left, self.detours, self.triggered):
            buf[env_ids] = 0
        self.side[env_ids] = 0.0

    def __call__(self, raw: torch.Tensor, actions: torch.Tensor, district_m: torch.Tensor) -> torch.Tensor:
        """The actions (N, 3) to fly for RAW observations ``raw`` (N, 87), the policy's ``actions`` (N, 3) and
        each env's district side ``district_m`` (N, 1) m."""
        side_m = district_m.reshape(-1, 1).to(raw.dtype)
        off = raw[:, TARGET_SLICE] * side_m                                   # target - drone (N, 3) m
        d = off.norm(dim=-1)
        slot = self._t % (self.window + 1)
        self.dist[:, slot] = d
        past = self.dist[:, (self._t + 1) % (self.window + 1)]                # the distance window steps ago
        self._t += 1
        policy = self.mode == POLICY
        self.filled = torch.where(policy, self.filled + 1, self.filled)
        stuck = policy & (self.filled > self.window) & (past - d < self.min_progress_m)
        self.stuck = stuck
        terminal = stuck & (d < self.terminal_m)
        detour = stuck & ~terminal & (self.detour_steps > 0)
        self.mode[terminal] = TERMINAL
        self.triggered += (terminal | detour).long()
        if bool(detour.any()):
            self._start_detour(detour, off, raw)
        out = actions.clone()
        wind = raw[:, DRIFT_SLICE][:, :2] * self.top                          # observed drift ~ wind (m/s)
        m = self.mode == TERMINAL
        if bool(m.any()):
            v_ground = off[m, :2] / 2.0
            sp = v_ground.norm(dim=-1, keepdim=True)
            v_ground = v_ground * torch.clamp(self.top / sp.clamp_min(1e-6), max=1.0)
            a_xy = (v_ground - wind[m]) / self.top
            a_xy = a_xy / torch.clamp(a_xy.norm(dim=-1, keepdim=True), min=1.0)
            a_z = torch.clamp(off[m, 2:3] / 2.0 / self.climb, -1.0, 1.0)
            out[m] = torch.cat([a_xy, a_z], dim=-1).to(out.dtype)
        m = self.mode == DETOUR
        if bool(m.any()):
            out[m, :2] = self.dir[m].to(out.dtype)
            self.left[m] -= 1
            ended = m & (self.left <= 0)
            self.mode[ended] = POLICY
            self.filled[ended] = 0
        return out

    def _start_detour(self, mask: torch.Tensor, off: torch.Tensor, raw: torch.Tensor) -> None:
        u = off[mask, :2]
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        left = torch.stack([-u[:, 1], u[:, 0]], dim=-1)                     # the target direction turned +90 deg
        first = self.side[mask] == 0
        inward = 0.5 - raw[mask][:, POS_SLICE][:, :2]                       # towards the district centre (/ L)
        push = torch.where((inward * left).sum(dim=-1) >= 0, 1.0, -1.0)
        side = torch.where(first, push, -self.side[mask])
        self.side[mask] = side
        self.dir[mask] = left * side.unsqueeze(-1)
        n = self.detours[mask]
        self.left[mask] = torch.ceil(self.detour_steps * torch.pow(self.growth, n.to(torch.float32))).long()
        self.detours[mask] = n + 1
        self.mode[mask] = DETOUR
