"""The validation engine: paired episodes across fields, the bootstrap gap, and the quick benchmark end to end
(one test layout, one Manhattan case: what CI runs)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.flight import FlightCase, bootstrap_gap, fly_cases
from protocol.layout import WindCondition, load_layout_file, random_layout
from protocol.schemas import WindField

REPO = Path(__file__).resolve().parents[2]


def test_bootstrap_gap_hand_computed() -> None:
    # two layouts, surrogate always succeeds, OpenFOAM half the time in each: the gap is 0.5 in every resample
    a = {"A": [1.0, 1.0], "B": [1.0, 1.0, 1.0, 1.0]}
    b = {"A": [1.0, 0.0], "B": [0.0, 1.0, 0.0, 1.0]}
    point, lo, hi = bootstrap_gap(a, b, n_boot=200)
    assert point == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    # episode-weighted: layout A gap 1 (1 episode), B gap 0 (3 episodes) -> 0.25
    point, lo, hi = bootstrap_gap({"A": [1.0], "B": [1.0, 1.0, 1.0]}, {"A": [0.0], "B": [1.0, 1.0, 1.0]})
    assert point == pytest.approx(0.25) and lo == pytest.approx(0.0) and hi == pytest.approx(1.0)


def test_same_start_targets_in_every_field_and_by_every_pilot() -> None:
    lay_a, lay_b = random_layout(5), random_layout(6)
    cases = [FlightCase("a", "A", lay_a, 30.0, 8.0), FlightCase("b", "B", lay_b, 200.0, 8.0)]
    calm = [WindField.uniform(WindCondition(c.angle_deg, 0.5)) for c in cases]
    strong = [WindField.uniform(WindCondition(c.angle_deg, 12.0)) for c in cases]
    runs = [fly_cases("expert", cases, f, 2, seed=3, max_episode_s=4.0) for f in (calm, strong)]
    runs.append(fly_cases("policy", cases, strong, 2, seed=3, max_episode_s=4.0))
    for r in runs[1:]:
        np.testing.assert_array_equal(r.starts_m, runs[0].starts_m)
        np.testing.assert_array_equal(r.targets_m, runs[0].targets_m)
    assert [x["case"] for x in runs[0].records] == ["a", "a", "b", "b"]
    assert len({tuple(s) for s in runs[0].starts_m}) == 4          # four different episodes


def test_manhattan_case_flies_in_trainer_evaluate(tmp_path: Path) -> None:
    field = REPO / "data" / "manhattan" / "cfd" / "nw_10ms.npz"
    cmd = [sys.executable, "-m", "trainer.evaluate", "--episodes", "2", "--seed", "1", "--num-envs", "2",
           "--layout", "data/manhattan/manhattan.json", "--wind-field", str(field), "--out", str(tmp_path),
           "--max-episode-s", "6", "--plots", "1", "--pilot", "expert"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.strip().splitlines()[-1])["episodes"] == 2
    lay, _ = load_layout_file(REPO / "data" / "manhattan" / "manhattan.json")
    assert lay.n_buildings == 48


def test_quick_validation_benchmark_writes_the_issue_keys(tmp_path: Path) -> None:
    out = tmp_path / "validation.json"
    res = subprocess.run([sys.executable, "-m", "benchmarks.validation", "--quick", "--out", str(out)], cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    d = json.loads(out.read_text())
    for k in ("policy_success_cfd", "policy_success_surrogate", "success_gap", "success_gap_ci95",
              "planner_success_cfd", "planner_success_surrogate", "planner_success_gap", "collision_gap",
              "planner_collision_gap", "cases", "manhattan", "by_speed"):
        assert k in d, k
    assert d["test_layouts"] == 1 and set(d["manhattan"]) == {"nw_5ms"}
    assert d["success_gap"] == pytest.approx(d["policy_success_surrogate"] - d["policy_success_cfd"])
    assert out.with_suffix(".png").is_file()


def test_fig12_flies_the_shipped_pilots(tmp_path: Path) -> None:
    out = tmp_path / "fig12.json"
    res = subprocess.run([sys.executable, "-m", "benchmarks.fig12", "--shipped", "--quick", "--out", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    d = json.loads(out.read_text())
    assert set(d["flights"]) >= {"phase1_start", "analytic_trained", "surrogate_trained",
                                 "surrogate_minus_analytic_success_cfd"}
    assert d["training"]["analytic"]["samples"] == d["training"]["surrogate"]["samples"] == 600 * 64 * 64
    assert out.with_suffix(".png").is_file()


def test_table1_quick_has_every_row_and_column(tmp_path: Path) -> None:
    out = tmp_path / "table1.json"
    res = subprocess.run([sys.executable, "-m", "benchmarks.table1", "--quick", "--out", str(out)], cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = json.loads(out.read_text())["rows"]
    assert set(rows) == {"analytic", "surrogate", "superposition", "openfoam"}
    for name in ("analytic", "surrogate"):
        (t,) = rows[name]["transfer"].values()
        assert t["sequential_delay_s"] > t["prefetch_delay_s"]      # the prefetch hides part of the wait
    assert rows["surrogate"]["rel_l2_test"] < rows["analytic"]["rel_l2_test"] < rows["superposition"]["rel_l2_test"]
    assert rows["openfoam"]["ms_per_case"] > 1000 * rows["surrogate"]["ms_per_case"]


def test_paired_gap_groups_records_by_layout() -> None:
    from benchmarks.flight import paired_gap

    rec = lambda g, o: {"group": g, "outcome": o}  # noqa: E731
    a = [rec("A", "success"), rec("A", "success"), rec("B", "success"), rec("M", "timeout")]
    b = [rec("A", "success"), rec("A", "timeout"), rec("B", "collision"), rec("M", "success")]
    point, lo, hi = paired_gap(a, b, "success", 500, 0, skip_groups=("M",))
    assert point == pytest.approx((2 + 1 - 1 - 0) / 3)          # episode-weighted over A (2) and B (1)
    assert lo <= point <= hi
    point, lo, hi = paired_gap(a, b, "collision", 0, 0)
    assert point == pytest.approx(-0.25) and np.isnan(lo) and np.isnan(hi)


def test_split_val_flies_the_surrogates_validation_layouts_not_the_test_ones() -> None:
    from benchmarks.validation import ValidationConfig, test_cases
    from wind_server.data.splits import assign_split

    val = test_cases(ValidationConfig(split="val"))
    assert len(val) == 44 and {assign_split(c.layout_key) for c, _ in val} == {"val"}
    with pytest.raises(ValueError, match="unknown"):
        test_cases(ValidationConfig(split="train"))
