"""Paired-by-case comparison of two validation runs: hand-computed differences, pooling and refusals."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from experiments.validation_compare import compare, main


def _run(gaps: dict[str, list[float]], episodes: int = 2, seed: int = 11) -> dict[str, Any]:
    """A validation JSON whose cases have policy success 1 - gap in OpenFOAM and 1 in the surrogate's field."""
    cases = []
    for layout, per_case in gaps.items():
        for k, g in enumerate(per_case):
            cases.append({"case": f"{layout}@{k}", "layout": layout, "surrogate_rel_l2": 0.3,
                          "policy_success_cfd": 1.0 - g, "policy_success_surrogate": 1.0,
                          "planner_success_cfd": 1.0, "planner_success_surrogate": 1.0})
    return {"cases": cases, "config": {"seed": seed, "episodes": episodes, "speeds_ms": [3.0],
                                       "surrogate_checkpoint": "x.pt", "max_episode_s": None, "quick": False}}


def test_hand_computed_difference_and_a_constant_shift_has_a_zero_width_interval() -> None:
    base = _run({"A": [0.5, 0.0], "B": [0.25]})
    cand = _run({"A": [0.0, -0.5], "B": [-0.25]})  # every case's gap 0.5 lower
    cand["config"]["surrogate_checkpoint"] = "y.pt"
    out = compare([(base, cand)], n_boot=200)
    f = out["figures"]["success_gap"]
    assert f["baseline"] == pytest.approx(0.25) and f["candidate"] == pytest.approx(-0.25)
    assert f["candidate_minus_baseline"] == pytest.approx(-0.5)
    assert f["ci95"] == pytest.approx([-0.5, -0.5])
    assert out["figures"]["planner_success_gap"]["candidate_minus_baseline"] == pytest.approx(0.0)
    assert out["config_differs"] == ["surrogate_checkpoint"] and out["layouts"] == 2


def test_pooled_seeds_weight_cases_by_their_episodes() -> None:
    # seed 11, 10 episodes a case: layout A changes by -0.2; seed 12, 5 episodes: A by +0.1; B by 0 in both (15
    # episodes): (10 * -0.2 + 5 * 0.1 + 15 * 0) / 30 = -0.05
    pairs = [(_run({"A": [0.2], "B": [0.0]}, 10), _run({"A": [0.0], "B": [0.0]}, 10)),
             (_run({"A": [0.0], "B": [0.0]}, 5, 12), _run({"A": [0.1], "B": [0.0]}, 5, 12))]
    d = compare(pairs, n_boot=100)["figures"]["success_gap"]["candidate_minus_baseline"]
    assert d == pytest.approx(-0.05)


def test_refuses_runs_that_are_not_the_same_flights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="seed"):
        compare([(_run({"A": [0.0]}), _run({"A": [0.0]}, seed=12))])
    with pytest.raises(ValueError, match="different test cases"):
        compare([(_run({"A": [0.0]}), _run({"B": [0.0]}))])
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_run({"A": [0.1], "B": [0.0]})))
    b.write_text(json.dumps(_run({"A": [0.0], "B": [0.0]})))
    assert main(["--baseline", str(a), "--candidate", f"{b},{b}"]) == 2
    assert "one candidate per baseline" in capsys.readouterr().err
    assert main(["--baseline", str(a), "--candidate", str(tmp_path / "missing.json")]) == 2
    out = tmp_path / "cmp.json"
    assert main(["--baseline", str(a), "--candidate", str(b), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["figures"]["success_gap"]["candidate_minus_baseline"] == pytest.approx(-0.05)
