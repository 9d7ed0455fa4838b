"""Named tasks: one registry of the frozen ``TaskConfig`` every run flies, selected by name with typed overrides.

    from sim_server.tasks import task, TASKS
    task("phase3")                                  # headwinds, retries after a timeout, the stuck penalty
    task("eval/random", max_episode_s=120.0)        # a typed override (any TaskConfig field)

Training (the paper's curriculum, Sec. 4.3): ``phase1`` still air; ``phase2`` random wind (direction U(0, 360)
deg, speed U(``INLET_SPEED_RANGE_MS``)); ``phase3`` headwinds against the flight with retries and the stuck penalty
(Eq. 9); phase 4 cycles through ``phase4/none``, ``phase4/random`` and ``phase4/headwind`` (the windy two with
retries and the stuck penalty). Evaluation (``eval/none``, ``eval/random``, ``eval/headwind``): the same winds,
no retry (a timeout is a failure), no stuck penalty. ``cfd_validation``: fixed (layout, field) cases, each env
in its own field (the wind mode only marks the episodes windy). Unknown names and fields are refused with the list
of known ones.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any

from sim_server.config import TaskConfig

TASKS: MappingProxyType[str, TaskConfig] = MappingProxyType({
    "phase1": TaskConfig(wind_mode="none"),
    "phase2": TaskConfig(wind_mode="random"),
    "phase3": TaskConfig(wind_mode="headwind", retry_on_timeout=True, stuck_penalty=True),
    "phase4/none": TaskConfig(wind_mode="none"),
    "phase4/random": TaskConfig(wind_mode="random", retry_on_timeout=True, stuck_penalty=True),
    "phase4/headwind": TaskConfig(wind_mode="headwind", retry_on_timeout=True, stuck_penalty=True),
    "eval/none": TaskConfig(wind_mode="none"),
    "eval/random": TaskConfig(wind_mode="random"),
    "eval/headwind": TaskConfig(wind_mode="headwind"),
    "cfd_validation": TaskConfig(wind_mode="random"),
})


def task(name: str, **overrides: Any) -> TaskConfig:
    """The registered task ``name`` with ``overrides`` (TaskConfig fields; ``None`` values keep the default)."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; registered: {sorted(TASKS)}")
    known = {f.name for f in dataclasses.fields(TaskConfig)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise TypeError(f"task {name!r}: {bad} are not TaskConfig fields; known: {sorted(known)}")
    given = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(TASKS[name], **given) if given else TASKS[name]


def eval_task(wind_mode: str, **overrides: Any) -> TaskConfig:
    """The evaluation task of a wind mode (``none``, ``random``, ``headwind``)."""
    return task(f"eval/{wind_mode}", **overrides)
