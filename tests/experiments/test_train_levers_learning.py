"""experiments.train_levers_learning: a variant trains for its wall-clock budget in the real loop, the summary's
figures are read off the curves by hand, and --combine merges result files (one PNG panel per seed)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from experiments.train_levers_learning import LearningBenchConfig, combine, run_variant, summarize


def test_variant_trains_for_its_budget() -> None:
    bc = LearningBenchConfig(minutes=0.01, num_envs=4, num_steps_per_env=4)
    curve = run_variant("overlap_epochs_2", bc)
    assert curve and curve[-1]["minutes"] >= 0.01
    assert [c["samples"] for c in curve] == [16 * (k + 1) for k in range(len(curve))]
    with pytest.raises(ValueError, match="swaps the network"):
        run_variant("builtin", bc)


def _c(rewards: list[float], dt: float, n: int) -> list[dict[str, float]]:
    return [{"iteration": k, "samples": (k + 1) * n, "minutes": (k + 1) * dt, "mean_reward": r,
             "success_rate": 0.5, "episodes": 2} for k, r in enumerate(rewards)]


def test_summary_hand_computed() -> None:
    curves = {"reference": _c([1.0, 2.0, 3.0], 1.0, 100), "overlap_epochs_2": _c([1.0, 4.0, 5.0, 6.0, 7.0, 8.0], 0.5, 100)}
    s = summarize(curves)
    fast = s["overlap_epochs_2"]
    assert fast["mean_reward_end"] == 8.0
    assert fast["mean_reward_at_reference_minutes"] == 8.0        # reference ends at 3 min: the fast loop's last
    assert fast["mean_reward_at_reference_samples"] == 5.0        # 300 samples: its 3rd iteration
    assert fast["samples_per_s"] == pytest.approx(600 / 180.0)
    assert s["reference"]["success_last_20_iterations"] == 0.5


def test_combine_keeps_summaries_and_draws_a_panel_per_seed(tmp_path: Path) -> None:
    files = []
    for seed in (0, 1):
        p = tmp_path / f"s{seed}.json"
        curves = {"reference": _c([1.0, 2.0], 1.0, 10)}
        p.write_text(json.dumps({"summary": summarize(curves), "curves": curves,
                                 "config": {"seed": seed, "seeds": [seed], "minutes": 2.0}}))
        files.append(str(p))
    out = tmp_path / "all.json"
    combine(files, out)
    runs = json.loads(out.read_text())["runs"]
    assert [r["config"]["seed"] for r in runs] == [0, 1] and all("curves" not in r for r in runs)
    assert out.with_suffix(".png").stat().st_size > 0
    assert not math.isnan(runs[0]["summary"]["reference"]["mean_reward_end"])
