"""benchmarks.wind_divergence: the divergence statistics by hand, and a run on the validation split."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.wind_divergence import divergence_stats, main


def test_divergence_stats_of_a_linear_field() -> None:
    """u_x = 2 ix, u_y = -0.5 iy + 0 (cells): div 1.5 everywhere, du_x/dx 2: RMS 1.5, ratio 0.75; a shear: 0."""
    iy, ix = np.mgrid[0:8, 0:8].astype(np.float64)
    solid = np.zeros((8, 8), np.uint8)
    rms, ratio = divergence_stats(2.0 * ix, -0.5 * iy, solid)
    assert rms == pytest.approx(1.5) and ratio == pytest.approx(0.75)
    assert divergence_stats(iy, np.zeros_like(iy), solid)[0] == pytest.approx(0.0)


def test_run_measures_the_truth_beside_the_shipped_model(tmp_path: Path) -> None:
    out = tmp_path / "div.json"
    assert main(["--split", "val", "--quick", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["cases"] == 8 and 0.0 < d["truth_div_ratio"] < 1.0
    assert d["wind_surrogate_div_rms"] > 0 and 0.0 < d["wind_surrogate_rel_l2"] < 1.0
