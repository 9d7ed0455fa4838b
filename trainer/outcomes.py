"""Episode outcomes counted from the sim's per-step ``extras["log"]`` (sim_server/vec_env.py docstring):
on steps where episodes end it holds one value per finished episode under ``Metrics/success_rate``,
``Metrics/collision_rate``, ``Metrics/timeout_rate``, ``Metrics/out_of_bounds_rate`` (0/1 each),
``Metrics/episode_time_s`` (s) and ``Metrics/path_m`` (m)."""

from __future__ import annotations

from typing import Any

import torch

from sim_server.outcomes import Outcome

OUTCOME_KEYS = {o.value: o.metric_key for o in Outcome}     # outcome name -> the sim's per-episode log key


class OutcomeCounter:
    """Counts finished episodes and their outcomes over one iteration (``reset`` at its start)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.episodes = 0
        self.counts = {k: 0 for k in OUTCOME_KEYS}

    @property
    def success(self) -> int:
        return self.counts["success"]

    def add(self, dones: torch.Tensor, extras: dict[str, Any], mask: torch.Tensor | None = None) -> None:
        """Count the episodes that ended this step; ``mask`` (one bool per ended episode, in env order) keeps
        only some of them (e.g. the student-flown ones during imitation)."""
        log = extras.get("log")
        if not log or OUTCOME_KEYS["success"] not in log:
            n_done = int((dones > 0).sum())
            if n_done:
                raise RuntimeError(f"{n_done} episodes ended but extras['log'] has no {OUTCOME_KEYS['success']!r}; "
                                   "the sim's VecEnv must log per-episode outcomes (sim_server/vec_env.py)")
            return
        succ = torch.as_tensor(log[OUTCOME_KEYS["success"]]).reshape(-1)
        keep = torch.ones(succ.numel(), dtype=torch.bool) if mask is None else torch.as_tensor(mask).reshape(-1)
        if keep.numel() != succ.numel():
            raise ValueError(f"mask has {keep.numel()} entries for {succ.numel()} ended episodes")
        self.episodes += int(keep.sum())
        for k, key in OUTCOME_KEYS.items():
            if key in log:
                self.counts[k] += int(torch.as_tensor(log[key]).reshape(-1)[keep].round().sum())

    def rates(self) -> dict[str, float]:
        n = self.episodes
        return {f"{k}_rate": (c / n if n else float("nan")) for k, c in self.counts.items()}
