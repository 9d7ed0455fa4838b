"""The quick run's learning check (the policy alone on fixed still-air episodes at each snapshot) and the choice
of the trajectories `trainer.evaluate` draws (failures beside successes)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from trainer.config import quick_config
from trainer.eval_summary import pick_plots
from trainer.runner import snapshot_name
from trainer.train import INITIAL, learning_check
from trainer.train import main as train_main


def _t(outcome: str) -> dict:
    return {"outcome": outcome}


def test_pick_plots_draws_failures_beside_successes() -> None:
    trajs = [_t("success")] * 6 + [_t("timeout"), _t("collision")]
    assert [t["outcome"] for t in pick_plots(trajs, 4)] == ["success", "success", "timeout", "collision"]
    assert [t["outcome"] for t in pick_plots(trajs[:3], 4)] == ["success"] * 3          # fewer than asked
    only_fail = [_t("timeout")] * 5 + [_t("success")]
    assert [t["outcome"] for t in pick_plots(only_fail, 4)] == ["timeout"] * 3 + ["success"]
    assert pick_plots(trajs, 0) == []


def test_snapshot_names() -> None:
    assert snapshot_name(40) == "it0040.pt" and quick_config().snapshot_iterations == (40, 80)


def test_learning_check_flies_every_snapshot_on_the_same_episodes(tmp_path: Path) -> None:
    run = tmp_path / "quick"
    assert train_main(["--quick", "--num-envs", "4", "--steps-per-env", "8", "--no-progress", "--run-dir", str(run),
                       "--iterations", "2"]) == 0
    assert (run / INITIAL).exists()
    shutil.copyfile(run / "latest.pt", run / snapshot_name(1))
    shutil.copyfile(run / "latest.json", run / "it0001.json")
    cfg = quick_config(str(run)).replace(snapshot_iterations=(1, 5))     # 5 was never reached: skipped
    text = learning_check(run, cfg, episodes=2)
    data = json.loads((run / "learning_check.json").read_text())
    assert [c["iteration"] for c in data["curve"]] == [0, 1, 2]
    assert [c["checkpoint"] for c in data["curve"]] == [INITIAL, "it0001.pt", "latest.pt"]
    # it0001 is a copy of latest: the same policy on the same episodes flies the same
    assert data["curve"][1]["success_rate"] == data["curve"][2]["success_rate"]
    assert data["curve"][1]["mean_reward"] == data["curve"][2]["mean_reward"]
    assert "iteration" in text and "success" in text and "reward" in text
