"""benchmarks.wind_speed --quick end to end on the shipped checkpoint: the issue's keys and the precision check."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wind_server.surrogate.inference import DEFAULT_CHECKPOINT


def test_wind_speed_quick_writes_the_keys(tmp_path: Path) -> None:
    if not DEFAULT_CHECKPOINT.is_file():
        pytest.skip("checkpoints/wind_surrogate.pt not trained yet")
    from benchmarks.wind_speed import main

    out = tmp_path / "ws.json"
    assert main(["--quick", "--threads", "1", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    for k in ("ms_per_case_b1", "ms_per_case_b16", "openfoam_s_per_case", "speedup_vs_openfoam"):
        assert d[k] > 0, k
    assert d["precision"] in ("fp32", "bf16") and set(d["by_precision"]) >= {"fp32", d["precision"]}
    assert d["speedup_vs_openfoam"] == pytest.approx(d["openfoam_s_per_case"] * 1e3 / d["ms_per_case_b1"])
    assert d["precision_vs_fp32_rel_l2"] < 0.02      # 0 when the machine runs fp32
