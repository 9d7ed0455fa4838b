"""The evaluation and the planner over 2 simulator worker processes (the privileged view crosses the pipes)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from trainer.eval_cli import InputError, parse_config, validate_inputs
from trainer.evaluate import evaluate

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("pilot", ["expert", "policy"])
def test_evaluate_with_two_workers(tmp_path: Path, pilot: str) -> None:
    out = tmp_path / pilot
    args = ["--pilot", pilot, "--checkpoint", str(REPO / "checkpoints/policy.pt"), "--wind", "uniform",
            "--episodes", "4", "--num-envs", "4", "--workers", "2", "--plots", "2", "--seed", "5",
            "--out", str(out)]
    summary = evaluate(parse_config(args))
    assert summary["episodes"] == 4
    rates = sum(summary[f"{o}_rate"] for o in ("success", "collision", "timeout", "out_of_bounds"))
    assert abs(rates - 1.0) < 1e-9
    data = json.loads((out / "eval.json").read_text())
    assert data["args"]["workers"] == 2 and len(data["episodes_detail"]) == 4
    assert len(list(out.glob("eval_traj_*.png"))) == 2
    if pilot == "expert":
        assert summary["success_rate"] >= 0.5, summary


def test_workers_need_a_local_wind() -> None:
    with pytest.raises(InputError, match="--workers 2"):
        validate_inputs(parse_config(["--workers", "2", "--wind", "surrogate", "--pilot", "expert"]))
