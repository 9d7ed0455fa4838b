"""The four-phase curriculum of the paper (section 4.3), advancing on success-rate thresholds.

Phases (``task_for_phase`` gives the sim's ``TaskConfig``, from the registry ``sim_server.tasks``):
  1. buildings, no wind;
  2. random wind from the wind server: direction 0-360 deg, speed ``speed_range_ms`` (1.3-20 m/s);
  3. headwinds against the flight direction; after a timeout the same environment (layout, wind, drone state)
     is retried; the stuck penalty is on;
  4. everything together: iterations cycle through the phase-1/2/3 tasks in the ratio none : random : headwind
     = 1 : 2 : 2 (``PHASE4_CYCLE``; one task per iteration, because ``set_task`` applies to all envs), and the
     learning rate follows cosine cycles with warm restarts (lr_max -> lr_min every ``lr_cycle_iterations``,
     the paper's "variable learning rate" to leave local optima).

Advance rule (``Curriculum.end_iteration``): in phase k < 4, once at least ``min_iterations_per_phase``
iterations and ``window_episodes`` finished episodes were seen in the phase, advance when the success rate over
the last ``window_episodes`` episodes is >= ``advance_success[k - 1]``. The window is cleared on advancing.
With ``fixed_phase_iterations = (n1, n2, n3)`` the thresholds are ignored and phase k lasts exactly ``n_k``
iterations (a schedule: two runs compared sample for sample, e.g. ``benchmarks.fig12``).
The state is a plain dict (``state_dict``/``load_state_dict``) stored in every checkpoint, so ``--resume``
continues in the same phase with the same window.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from sim_server.config import TaskConfig
from sim_server.tasks import task
from trainer.config import CurriculumConfig

# phase-4 task cycle, one entry per iteration
PHASE4_CYCLE: tuple[str, ...] = ("random", "headwind", "none", "random", "headwind")


def phase_needs_wind(phase: int) -> bool:
    """Phases 2-4 fly in wind: the env needs a wind source (the trainer rebuilds it with one at the boundary)."""
    if not 1 <= phase <= 4:
        raise ValueError(f"phase must be 1..4, got {phase}")
    return phase >= 2


def task_for_phase(phase: int, iteration_in_phase: int, cfg: CurriculumConfig) -> TaskConfig:
    """The registered task (``sim_server.tasks``) of ``phase`` (1..4) at its ``iteration_in_phase``-th iteration,
    with the curriculum's inlet speed range."""
    if phase in (1, 2, 3):
        return task(f"phase{phase}", speed_range_ms=tuple(cfg.speed_range_ms))
    if phase == 4:
        mode = PHASE4_CYCLE[iteration_in_phase % len(PHASE4_CYCLE)]
        return task(f"phase4/{mode}", speed_range_ms=tuple(cfg.speed_range_ms))
    raise ValueError(f"phase must be 1..4, got {phase}")


def learning_rate_for(phase: int, iteration_in_phase: int, cfg: CurriculumConfig) -> float:
    """Constant ``lr_max`` in phases 1-3; cosine with warm restarts in phase 4."""
    if phase < 4:
        return cfg.lr_max
    period = max(1, cfg.lr_cycle_iterations)
    frac = (iteration_in_phase % period) / period
    return cfg.lr_min + 0.5 * (cfg.lr_max - cfg.lr_min) * (1.0 + math.cos(math.pi * frac))


class Curriculum:
    """Phase bookkeeping. Call ``end_iteration`` once per training iteration with that iteration's outcomes."""

    def __init__(self, cfg: CurriculumConfig) -> None:
        if len(cfg.advance_success) != 3:
            raise ValueError(f"advance_success needs 3 thresholds (1->2, 2->3, 3->4), got {cfg.advance_success}")
        if cfg.fixed_phase_iterations and (len(cfg.fixed_phase_iterations) != 3
                                           or min(cfg.fixed_phase_iterations) < 1):
            raise ValueError("fixed_phase_iterations needs 3 positive iteration counts (phases 1, 2, 3), got "
                             f"{cfg.fixed_phase_iterations}")
        self.cfg = cfg
        self.phase = cfg.start_phase
        self.iterations_in_phase = 0
        self.window: deque[int] = deque(maxlen=cfg.window_episodes)
        self.episodes_in_phase = 0
        self.history: list[dict[str, Any]] = []

    @property
    def success_rate(self) -> float:
        """Success rate over the current window (nan when empty)."""
        return sum(self.window) / len(self.window) if self.window else float("nan")

    def task(self) -> TaskConfig:
        return task_for_phase(self.phase, self.iterations_in_phase, self.cfg)

    def learning_rate(self) -> float:
        return learning_rate_for(self.phase, self.iterations_in_phase, self.cfg)

    def end_iteration(self, iteration: int, n_success: int, n_episodes: int) -> bool:
        """Record one iteration (``n_success`` of ``n_episodes`` finished episodes succeeded); True if advanced."""
        if not 0 <= n_success <= n_episodes:
            raise ValueError(f"need 0 <= n_success <= n_episodes, got {n_success}, {n_episodes}")
        self.window.extend([1] * n_success + [0] * (n_episodes - n_success))
        self.episodes_in_phase += n_episodes
        self.iterations_in_phase += 1
        if self.phase >= 4:
            return False
        threshold = self.cfg.advance_success[self.phase - 1]
        if self.cfg.fixed_phase_iterations:
            threshold = float("nan")
            advance = self.iterations_in_phase >= self.cfg.fixed_phase_iterations[self.phase - 1]
        else:
            advance = (self.iterations_in_phase >= self.cfg.min_iterations_per_phase
                       and len(self.window) >= self.cfg.window_episodes and self.success_rate >= threshold)
        if advance:
            self.history.append({"iteration": iteration, "from_phase": self.phase, "to_phase": self.phase + 1,
                                 "success_rate": self.success_rate, "threshold": threshold,
                                 "episodes_in_phase": self.episodes_in_phase})
            self.phase += 1
            self.iterations_in_phase = 0
            self.episodes_in_phase = 0
            self.window.clear()
            return True
        return False

    def state_dict(self) -> dict[str, Any]:
        return {"phase": self.phase, "iterations_in_phase": self.iterations_in_phase,
                "window": list(self.window), "episodes_in_phase": self.episodes_in_phase,
                "history": list(self.history)}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.phase = int(d["phase"])
        self.iterations_in_phase = int(d["iterations_in_phase"])
        self.window = deque((int(x) for x in d["window"]), maxlen=self.cfg.window_episodes)
        self.episodes_in_phase = int(d["episodes_in_phase"])
        self.history = list(d["history"])
