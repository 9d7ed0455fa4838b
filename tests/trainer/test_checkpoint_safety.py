"""Checkpoints are read with weights_only=True everywhere: a pickle that would run code is refused before any of
it runs (evaluate, resume); empty files fail with one named line; the resume state comes from the .pt itself (a
stale .json beside it does not matter); a resume drops the metrics lines it runs again; thresholds change on
resume only when asked."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from trainer.checkpoint import CheckpointError, checkpoint_meta, read_checkpoint, truncate_metrics
from trainer.train import main as train_main

TINY = ["--quick", "--num-envs", "4", "--steps-per-env", "8", "--no-progress"]


class _Payload:
    """Unpickling this calls os.system: what a hostile checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture()
def hostile(tmp_path: Path) -> tuple[Path, Path]:
    marker = tmp_path / "code_ran"
    path = tmp_path / "hostile.pt"
    torch.save({"actor_state_dict": {}, "iter": 1,
                "infos": {"train_config": {}, "curriculum": {}, "x": _Payload(marker)}}, path)
    return path, marker


def test_a_pickle_that_runs_code_is_refused_by_the_reader(hostile: tuple[Path, Path]) -> None:
    path, marker = hostile
    with pytest.raises(CheckpointError, match="refused"):
        read_checkpoint(path)
    assert not marker.exists()


def test_evaluate_and_resume_refuse_it_without_running_it(hostile: tuple[Path, Path], capsys) -> None:
    from trainer.evaluate import main as eval_main

    path, marker = hostile
    assert eval_main(["--checkpoint", str(path), "--episodes", "1", "--wind", "none"]) == 2
    assert "refused" in capsys.readouterr().err
    assert train_main(TINY + ["--resume-from", str(path), "--run-dir", str(path.parent / "run")]) == 2
    assert "refused" in capsys.readouterr().err
    assert not marker.exists()


def test_empty_and_foreign_files_fail_with_a_named_line(tmp_path: Path) -> None:
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        read_checkpoint(empty)
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not a torch checkpoint"):
        read_checkpoint(text)
    plain = tmp_path / "plain.pt"
    torch.save({"iter": 3}, plain)
    with pytest.raises(CheckpointError, match="not written by trainer.train"):
        checkpoint_meta(plain)


def test_truncate_metrics_drops_rerun_and_torn_lines(tmp_path: Path) -> None:
    p = tmp_path / "metrics.jsonl"
    p.write_text("".join(json.dumps({"iteration": i}) + "\n" for i in range(5)) + '{"iterat')
    assert truncate_metrics(p, 3) == 3                          # 3, 4 and the torn line
    assert [json.loads(x)["iteration"] for x in p.read_text().splitlines()] == [0, 1, 2]
    assert truncate_metrics(tmp_path / "absent.jsonl", 0) == 0


def test_resume_uses_the_pt_drops_rerun_metrics_and_takes_new_thresholds_when_asked(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert train_main(TINY + ["--run-dir", str(run), "--iterations", "2"]) == 0
    # a kill between the two writes: the .json lags behind the .pt; the .pt decides
    meta = json.loads((run / "latest.json").read_text())
    (run / "latest.json").write_text(json.dumps({**meta, "iteration": 0}))
    with open(run / "metrics.jsonl", "a") as f:                 # lines of iterations the checkpoint does not hold
        f.write(json.dumps({"iteration": 2}) + "\n" + json.dumps({"iteration": 3}) + "\n")
    assert train_main(TINY + ["--run-dir", str(run), "--resume", "--iterations", "1",
                              "--advance-success", "0.9,0.8,0.7"]) == 0
    assert [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").read_text().splitlines()] == [0, 1, 2]
    m = checkpoint_meta(run / "latest.pt")
    assert m["iteration"] == 3 and list(m["train_config"]["curriculum"]["advance_success"]) == [0.9, 0.8, 0.7]
    # without the flag the checkpoint's thresholds stay
    assert train_main(TINY + ["--run-dir", str(run), "--resume", "--iterations", "1"]) == 0
    assert list(checkpoint_meta(run / "latest.pt")["train_config"]["curriculum"]["advance_success"]) == [0.9, 0.8, 0.7]
