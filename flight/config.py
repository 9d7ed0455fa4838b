"""``EvalConfig``: everything an evaluation of a pilot needs, typed and frozen (``python -m trainer.evaluate``'s
flags are derived from its fields; ``eval.json`` records it as ``args``).

Units: seconds (``max_episode_s``); paths are strings relative to the working directory. ``pilot``: ``policy``
(the checkpoint's actor), ``expert`` (the privileged planner), ``hybrid`` (the policy until it is stuck, then the
planner). ``shield`` / ``escape``: ``config`` takes the checkpoint's setting, ``on`` / ``off`` force it.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.config import DEFAULT_ENDPOINT

WIND_CHOICES = ("surrogate", "none", "uniform", "analytic")
PRECISION_CHOICES = ("fp32", "bf16", "auto")
PILOT_CHOICES = ("policy", "expert", "hybrid")
TRISTATE = ("config", "on", "off")
PERCEPTION_CHOICES = ("oracle", "camera")


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation: which pilot, in which districts and wind, how many episodes, what is written."""

    checkpoint: str = "checkpoints/policy.pt"
    episodes: int = 200
    seed: int = 0
    layout: str | None = None
    wind_field: str | None = None
    wind: str = "surrogate"
    out: str = "runs/eval"
    num_envs: int = 25
    plots: int = 6
    plot_outcomes: str | None = None
    wind_endpoint: str = DEFAULT_ENDPOINT
    wind_precision: str = "fp32"
    pilot: str = "policy"
    map_filter: int = 0
    shield: str = "config"
    escape: str = "config"
    stochastic: bool = False
    max_episode_s: float | None = None
    feasibility: bool = True
    perception: str | None = None
    workers: int = 1
    device: str = "cpu"
    forecast_error: str | None = None

    def __post_init__(self) -> None:
        from protocol.device import device_problem

        if device_problem(self.device) is not None:
            raise ValueError(f"EvalConfig.device: {self.device!r}: expected {device_problem(self.device)}")
        for name, allowed in (("wind", WIND_CHOICES), ("wind_precision", PRECISION_CHOICES),
                              ("pilot", PILOT_CHOICES), ("shield", TRISTATE), ("escape", TRISTATE)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"EvalConfig.{name}: {getattr(self, name)!r} is not one of {allowed}")
        if self.perception is not None and self.perception not in PERCEPTION_CHOICES:
            raise ValueError(f"EvalConfig.perception: {self.perception!r} is not one of {PERCEPTION_CHOICES} or None")
