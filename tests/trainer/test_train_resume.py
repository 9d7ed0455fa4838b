"""A tiny real training run (the sim's VecEnv, phase 1, no wind server), resumed: the iteration count continues,
the phase and curriculum window are restored, checkpoints + JSON are written atomically; evaluate CLI on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from trainer.train import main as train_main

TINY = ["--quick", "--num-envs", "4", "--steps-per-env", "8", "--no-progress"]
REPO = Path(__file__).resolve().parents[2]


def _lines(run: Path) -> list[dict]:
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("run") / "tiny"
    assert train_main(TINY + ["--run-dir", str(run), "--iterations", "2"]) == 0
    return run


def test_resume_continues_iteration_count(trained: Path) -> None:
    run = trained
    meta = json.loads((run / "latest.json").read_text())
    assert meta["iteration"] == 2
    assert [m["iteration"] for m in _lines(run)] == [0, 1]
    ck = torch.load(run / "latest.pt", weights_only=False)
    assert ck["iter"] == 2 and ck["infos"]["curriculum"]["phase"] == 1
    window_before = len(ck["infos"]["curriculum"]["window"])
    # a second fresh run into the same dir is refused
    assert train_main(TINY + ["--run-dir", str(run), "--iterations", "1"]) == 2
    assert train_main(TINY + ["--run-dir", str(run), "--iterations", "2", "--resume"]) == 0
    meta2 = json.loads((run / "latest.json").read_text())
    assert meta2["iteration"] == 4
    assert [m["iteration"] for m in _lines(run)] == [0, 1, 2, 3]
    assert meta2["curriculum"]["phase"] == 1
    assert len(meta2["curriculum"]["window"]) >= window_before
    assert meta2["train_config"] == meta["train_config"]
    assert not list(run.glob("*.tmp"))
    assert list(run.glob("events.out.tfevents.*"))


def test_evaluate_cli_emits_json_line(trained: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    cmd = [sys.executable, "-m", "trainer.evaluate", "--checkpoint", str(trained / "latest.pt"), "--episodes", "2",
           "--seed", "5", "--wind", "none", "--out", str(out), "--max-episode-s", "8", "--plots", "1"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    last = json.loads(res.stdout.strip().splitlines()[-1])
    assert set(last) == {"episodes", "success_rate", "collision_rate", "timeout_rate", "out_of_bounds_rate",
                         "mean_reward", "mean_time_s", "mean_path_m", "planner_success_rate", "feasible_episodes",
                         "success_rate_feasible", "policy_wins_planner_lost"}
    assert last["episodes"] == 2
    rates = last["success_rate"] + last["collision_rate"] + last["timeout_rate"] + last["out_of_bounds_rate"]
    assert rates == pytest.approx(1.0)
    assert (out / "eval.json").exists() and (out / "eval_traj_00.png").exists()


def test_evaluate_bad_input_exits_nonzero(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "trainer.evaluate", "--checkpoint", str(tmp_path / "nope.pt"),
                          "--episodes", "1", "--seed", "0", "--wind", "none", "--out", str(tmp_path)],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    assert "--checkpoint" in res.stderr and "no such file" in res.stderr.strip().splitlines()[-1]


def test_plots_learning_curve(trained: Path, tmp_path: Path) -> None:
    from trainer.plots import learning_curve

    png = learning_curve(trained, tmp_path / "lc.png")
    assert png.stat().st_size > 10_000


def test_ctrl_c_saves_and_exits(tmp_path: Path) -> None:
    """SIGINT during training: the iteration finishes, latest.pt is written, exit code 130."""
    import signal
    import time

    run = tmp_path / "ctrlc"
    proc = subprocess.Popen([sys.executable, "-m", "trainer.train", *TINY, "--run-dir", str(run),
                             "--iterations", "100000"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        t0 = time.monotonic()
        while not (run / "metrics.jsonl").exists() and time.monotonic() - t0 < 90:
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out[-2000:]
    meta = json.loads((run / "latest.json").read_text())
    assert meta["iteration"] >= 1
    assert "Ctrl-C" in out


def test_max_iterations_extends_a_finished_run(tmp_path: Path) -> None:
    run = tmp_path / "short"
    assert train_main(TINY + ["--run-dir", str(run), "--max-iterations", "1"]) == 0
    assert json.loads((run / "latest.json").read_text())["iteration"] == 1
    assert train_main(TINY + ["--run-dir", str(run), "--resume"]) == 0          # nothing left: still 1
    assert json.loads((run / "latest.json").read_text())["iteration"] == 1
    assert train_main(TINY + ["--run-dir", str(run), "--resume", "--max-iterations", "2"]) == 0
    meta = json.loads((run / "latest.json").read_text())
    assert meta["iteration"] == 2 and meta["train_config"]["max_iterations"] == 2
    assert meta["train_config"]["shield"]["enabled"]


def test_street_grid_trains(tmp_path: Path) -> None:
    """A street-grid layout (blocks up to the edge: spawns at street mouths) trains through trainer.train."""
    run = tmp_path / "grid"
    layout = REPO / "data" / "manhattan" / "manhattan.json"
    assert train_main(TINY + ["--run-dir", str(run), "--iterations", "1", "--layout", str(layout)]) == 0
    meta = json.loads((run / "latest.json").read_text())
    assert meta["train_config"]["sim_overrides"]["layout_file"] == str(layout)
    assert meta["iteration"] == 1


def test_quick_setting_first_iterations_print_a_header_not_the_networks(tmp_path: Path, capsys) -> None:
    """The quick setting as `make up-quick` runs it (its own env count and steps), for its first iterations."""
    run = tmp_path / "quick"
    assert train_main(["--quick", "--run-dir", str(run), "--iterations", "2", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("WindSAR training: 2 iterations x 1024 samples (32 envs x 32 steps)")
    assert "DAgger iterations from the planning pilot" in out and "resume: python -m trainer.main" in out
    assert "Sequential(" not in out and "Storing git diff" not in out        # networks go to train_log.txt
    assert "Sequential(" in (run / "train_log.txt").read_text()
