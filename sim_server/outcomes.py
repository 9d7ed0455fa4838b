"""How an episode ends: the one definition of the outcome names, their order and their log keys.

The simulator writes one 0/1 value per finished episode under ``Outcome.X.metric_key`` in ``extras["log"]``
(``Metrics/success_rate`` ...; sim_server/vec_env.py); every counter, evaluation and benchmark reads the names
from here, so an outcome is spelled one way everywhere (records, JSON, plots).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any


class Outcome(StrEnum):
    """An episode's end: the target reached, a building or the ground hit, the district left, the time up."""

    SUCCESS = "success"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    OUT_OF_BOUNDS = "out_of_bounds"

    @property
    def metric_key(self) -> str:
        """The per-episode 0/1 entry of the simulator's ``extras["log"]``."""
        return f"Metrics/{self.value}_rate"


OUTCOMES: tuple[str, ...] = tuple(o.value for o in Outcome)
"""The outcome names in their report order (success, collision, timeout, out_of_bounds)."""


def outcome_of(log: dict[str, Any], j: int) -> str:
    """The outcome of the ``j``-th episode that ended on a step, from that step's ``extras["log"]`` (numpy
    arrays); ``"unknown"`` when no outcome flag is set."""
    return next((o.value for o in Outcome if log[o.metric_key][j] > 0.5), "unknown")


def parse_outcomes(text: str | None, flag: str = "--plot-outcomes") -> tuple[str, ...]:
    """``"timeout,collision"`` -> ("timeout", "collision"); raises ValueError naming ``flag`` and the unknown
    names."""
    if not text:
        return ()
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in OUTCOMES]
    if bad:
        raise ValueError(f"{flag}: unknown outcome(s) {bad}; choose from {list(OUTCOMES)}")
    return names
