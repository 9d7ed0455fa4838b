"""benchmarks.pair_results: two pilots of two results paired episode by episode (hand-made results)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.pair_results import main, pair
from protocol.cli import InputError

INDEX = [["case_a@3", 0], ["case_a@3", 1], ["case_b@3", 0], ["case_b@3", 1]]


def _write(path: Path, name: str, outcomes: list[str], index: list = INDEX) -> str:
    res = {"episode_index": index, "planner": {"episode_outcomes": ["success", "success", "success", "timeout"]},
           "pilots": {name: {"episode_outcomes": outcomes}}}
    path.write_text(json.dumps(res))
    return str(path)


def test_paired_rates_and_gap(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.json", "new", ["success", "success", "success", "collision"])
    b = _write(tmp_path / "b.json", "old", ["success", "timeout", "timeout", "timeout"])
    res = pair(f"{a}:new", f"{b}:old", n_boot=200)
    assert res["a:new"]["success"] == 0.75 and res["a:new"]["collision"] == 0.25
    assert res["a:new"]["success_feasible"] == 1.0            # all three of the planner's wins
    assert res["b:old"]["success_feasible"] == pytest.approx(1 / 3)
    assert res["success_gap"]["point"] == pytest.approx(0.5)   # (1 - 0.5) and (0.5 - 0) over two cases of 2
    assert res["success_gap"]["lo95"] <= 0.5 <= res["success_gap"]["hi95"]


def test_refuses_unpaired_or_unknown(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _write(tmp_path / "a.json", "new", ["success"] * 4)
    b = _write(tmp_path / "b.json", "old", ["success"] * 2, index=INDEX[:2])
    with pytest.raises(InputError, match="same episodes"):
        pair(f"{a}:new", f"{b}:old")
    assert main([f"{a}:missing", f"{a}:new"]) == 2
    assert "has no pilot 'missing'" in capsys.readouterr().err
