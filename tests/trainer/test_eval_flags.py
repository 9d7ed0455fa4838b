"""``python -m trainer.evaluate``'s flags come from ``flight.config.EvalConfig``'s fields: the same flags, defaults
and choices as the hand-written parser they replaced (recorded here), and the parsed config is the dataclass."""

from __future__ import annotations

import dataclasses

from flight.config import EvalConfig
from trainer.eval_cli import build_parser, parse_config

# flag -> (default, choices) of the parser before it was derived from EvalConfig
BEFORE = {
    "--checkpoint": ("checkpoints/policy.pt", None), "--episodes": (200, None),
    "--escape": ("config", ["config", "on", "off"]), "--feasibility": (True, None), "--no-feasibility": (True, None),
    "--layout": (None, None), "--map-filter": (0, None), "--max-episode-s": (None, None), "--num-envs": (25, None),
    "--out": ("runs/eval", None), "--perception": (None, ["oracle", "camera"]),
    "--pilot": ("policy", ["policy", "expert", "hybrid"]), "--plot-outcomes": (None, None), "--plots": (6, None),
    "--seed": (0, None), "--shield": ("config", ["config", "on", "off"]), "--stochastic": (False, None),
    "--wind": ("surrogate", ["surrogate", "none", "uniform", "analytic"]),
    "--wind-endpoint": ("tcp/127.0.0.1:7447", None), "--wind-field": (None, None),
    "--wind-precision": ("fp32", ["fp32", "bf16", "auto"]), "--workers": (1, None),
}


def test_same_flags_defaults_and_choices_as_before() -> None:
    now = {}
    for a in build_parser()._actions:
        for flag in a.option_strings:
            if flag.startswith("--") and flag != "--help":
                now[flag] = (a.default, list(a.choices) if a.choices else None)
    missing = sorted(set(BEFORE) - set(now))
    assert not missing, f"flags lost: {missing}"
    assert {f: now[f] for f in BEFORE} == BEFORE
    # a bool field also gets its --no- form; --device came later (where the policy runs, default the CPU)
    # and --forecast-error (a forecast-reading pilot's weather-report error; default: the checkpoint's)
    assert set(now) - set(BEFORE) <= {"--no-stochastic", "--device", "--forecast-error"}
    assert now["--device"] == ("cpu", None) and now["--forecast-error"] == (None, None)


def test_the_parsed_config_is_the_dataclass() -> None:
    assert parse_config([]) == EvalConfig()
    cfg = parse_config(["--episodes", "12", "--max-episode-s", "30", "--no-feasibility", "--stochastic",
                        "--perception", "camera"])
    assert cfg == dataclasses.replace(EvalConfig(), episodes=12, max_episode_s=30.0, feasibility=False,
                                      stochastic=True, perception="camera")
