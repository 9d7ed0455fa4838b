"""The learned pilot with a map-informed planner behind it: the policy flies; a drone that is stuck is handed over.

The stuck test is the stuck recovery's (trainer/escape.py: less than ``min_progress_m`` closer to the target in
the last ``window_s``); from then on, for the rest of its episode, that env flies the planner of
trainer/expert.py in its map-informed form (it plans in a given field, the wind server's prediction, and
corrects for that field's wind at its position or for the drift it measures, never for the simulator's wind),
through the same safety filter. Evaluation-time only, like the recovery.
It sits where :func:`flight.loop.fly_episodes` expects a pilot (``pilot(obs)``, ``pilot.reset(dones)``).
"""

from __future__ import annotations

from typing import Any

import torch

from sim_server.observation import DISTRICT_KEY
from trainer.escape import StuckEscape


class HybridPilot:
    """``policy`` (a ``PaperLSTMPolicy`` or any pilot) until the drone is stuck, then ``planner`` (an
    ``ExpertPilot``) for the rest of that env's episode. ``handed`` (N,) bool marks the envs handed over."""

    def __init__(self, policy: Any, planner: Any, num_envs: int, control_hz: float, *, window_s: float,
                 min_progress_m: float, top_airspeed_ms: float, max_climb_ms: float) -> None:
        self.policy, self.planner = policy, planner
        self.detector = StuckEscape(num_envs, control_hz, window_s=window_s, min_progress_m=min_progress_m,
                                    detour_s=0.0, terminal_m=0.0, top_airspeed_ms=top_airspeed_ms,
                                    max_climb_ms=max_climb_ms)
        self.handed = torch.zeros(num_envs, dtype=torch.bool)
        self.handovers = 0                      # envs handed over so far (diagnostics)

    def __call__(self, obs: Any, stochastic_output: bool = False) -> torch.Tensor:
        a = self.policy(obs, stochastic_output=stochastic_output) if stochastic_output else self.policy(obs)
        self.detector(obs["policy"], a, obs[DISTRICT_KEY])     # the test only: no manoeuvre is configured
        new = self.detector.stuck & ~self.handed
        self.handovers += int(new.sum())
        self.handed |= new
        if bool(self.handed.any()):
            p = torch.as_tensor(self.planner(obs), dtype=a.dtype)
            a = torch.where(self.handed.unsqueeze(-1), p, a)
        return a

    def reset(self, dones: Any = None) -> None:
        """Forget the envs whose episode ended (all with ``dones`` None)."""
        self.policy.reset(dones)
        if dones is None:
            ids = torch.arange(self.handed.shape[0])
        else:
            ids = torch.nonzero(torch.as_tensor(dones).reshape(-1) > 0).reshape(-1)
        if ids.numel():
            self.handed[ids] = False
            self.detector.clear(ids)
