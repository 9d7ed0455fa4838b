"""Training in phase 2 with wind from a real wind-server subprocess (analytic model, private endpoint): the
trainer starts the server, logs the per-iteration wind wait, and stops the server when it ends."""

from __future__ import annotations

import json
from pathlib import Path

from protocol.client import WindClient
from protocol.config import ZenohSessionConfig
from trainer.train import main as train_main

ENDPOINT = "tcp/127.0.0.1:7483"


def test_phase2_with_wind_server_subprocess(tmp_path: Path) -> None:
    run = tmp_path / "wind"
    for transfer in ("prefetch", "sequential"):
        args = ["--quick", "--num-envs", "4", "--steps-per-env", "8", "--no-progress", "--run-dir", str(run),
                "--iterations", "2", "--wind-model", "analytic", "--wind-endpoint", ENDPOINT,
                "--transfer", transfer]
        if transfer == "sequential":
            args.append("--resume")
        else:
            args += ["--start-phase", "2"]
        assert train_main(args) == 0
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in lines] == [0, 1, 2, 3]
    assert all(m["phase"] == 2 and m["wind_wait_s"] >= 0.0 for m in lines)
    assert "wind_wait_s" in (run / "train_log.txt").read_text()
    assert '"event": "stopped"' in (run / "wind_server.log").read_text()
    # nothing answers any more at the endpoint: the subprocess was stopped
    session = ZenohSessionConfig(mode="peer", connect=(ENDPOINT,), shared_memory=False).open()
    try:
        client = WindClient(session)
        try:
            assert client.health(timeout_s=1.0) == []
        finally:
            client.close()
    finally:
        session.close()
