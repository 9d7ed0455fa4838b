"""experiments.forecast_levers: the commands it runs and its paired summary (hand-made results)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.forecast_levers import LEVERS, MAP_PLANNER, fly_cmd, summary, train_cmd

INDEX = [["case_a@3", 0], ["case_a@3", 1], ["case_b@3", 0], ["case_b@3", 1]]


def _write(path: Path, pilots: dict[str, list[str]], planners: dict[str, list[str]] | None = None) -> None:
    path.write_text(json.dumps({"episode_index": INDEX, "planner": {"episode_outcomes": ["success"] * 4},
                                "pilots": {k: {"episode_outcomes": v} for k, v in pilots.items()},
                                "map_planners": {k: {"episode_outcomes": v} for k, v in (planners or {}).items()}}))


def test_commands() -> None:
    cmd = train_cmd("teacher_forecast", 17.0, 1, Path("runs/x"))
    assert cmd[1:] == ["-m", "trainer.main", "--observation", "forecast", "--residual-command", "--teacher",
                       "forecast", "--run-dir", "runs/x/teacher_forecast", "--max-minutes", "17", "--seed", "1",
                       "--no-progress"]
    fly = fly_cmd("residual", Path("runs/x"), Path("results/y"), first=True)
    assert "surrogate:plan:filter" in fly and fly[-1] == "results/y/residual.json" and "val" in fly
    assert "--map-planner" not in fly_cmd("aux_wind", Path("r"), Path("o"), first=False)
    assert all(flags[0] == "--residual-command" for flags in LEVERS.values())


def test_summary_pairs_each_lever_with_the_first(tmp_path: Path) -> None:
    _write(tmp_path / "residual.json", {"residual": ["success", "timeout", "success", "timeout"]},
           {MAP_PLANNER: ["success"] * 4})
    _write(tmp_path / "aux_wind.json", {"aux_wind": ["success"] * 3 + ["collision"]})
    res = summary(["residual", "aux_wind"], tmp_path)
    assert res["levers"]["residual"]["vs_first"]["point"] == 0.0
    assert res["levers"]["aux_wind"]["vs_first"]["point"] == pytest.approx(0.25)
    assert res["levers"]["aux_wind"]["collision"] == 0.25
    assert res["first_vs_map_planner"]["point"] == pytest.approx(-0.5)
