"""benchmarks.wind_accuracy end to end on a tiny model: the test split and the Manhattan cases are scored."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from benchmarks.wind_accuracy import AccuracyConfig, main, metrics


def test_metrics_hand_computed() -> None:
    """Truth |U| = 1 everywhere, prediction 1.5 on half the cells: relative L2 sqrt(0.5 * 0.25) = 0.354; strong
    zone (>= 1.2) predicted on half, true nowhere: IoU 0."""
    tx, ty, air = np.ones((2, 4)), np.zeros((2, 4)), np.ones((2, 4), bool)
    ux = np.ones((2, 4))
    ux[0] = 1.5
    m = metrics([(ux, np.zeros((2, 4)))], [(tx, ty, air)], AccuracyConfig())
    assert abs(m["rel_l2_mean"] - np.sqrt(0.125)) < 1e-9
    assert m["strong_iou"] == 0.0 and m["speed_mae_ms_at_10"] == 2.5


def test_quick_surrogate_only_run_writes_test_and_manhattan(tiny_checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "acc.json"
    assert main(["--quick", "--surrogate-only", "--checkpoint", str(tiny_checkpoint), "--out", str(out),
                 "--precision", "fp32"]) == 0
    res = json.loads(out.read_text())
    assert res["test_cases"] == 2 and "superposition_rel_l2_mean" not in res
    assert set(res["manhattan"]) == {"nw_5ms", "nw_10ms", "se_5ms", "se_10ms"}
    assert all(0 < r["rel_l2_mean"] < 10 for r in res["manhattan"].values())
