"""A wind server started by a trainer dies with it, even when the trainer is killed with SIGKILL (no orphan that a
later run would silently reuse): PR_SET_PDEATHSIG in trainer.wind_process."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

CHILD = """
import sys, time
from trainer.wind_process import WindServerProcess, WindServerSpec
p = WindServerProcess(WindServerSpec(model="uniform", listen=sys.argv[1], log_path=sys.argv[2]))
p.start()
print(p.proc.pid, flush=True)
time.sleep(120)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by init) counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux-only")
def test_server_dies_when_its_trainer_is_killed(tmp_path: Path) -> None:
    trainer = subprocess.Popen([sys.executable, "-c", CHILD, f"tcp/127.0.0.1:{_free_port()}",
                                str(tmp_path / "wind.log")], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(trainer.stdout.readline())
        log = tmp_path / "wind.log"
        deadline = time.monotonic() + 60
        while '"event": "ready"' not in (log.read_text() if log.exists() else ""):   # a server that serves
            assert _alive(server_pid) and time.monotonic() < deadline, log.read_text() if log.exists() else ""
            time.sleep(0.2)
        trainer.send_signal(signal.SIGKILL)
        trainer.wait(timeout=10)
        deadline = time.monotonic() + 15
        while _alive(server_pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _alive(server_pid), "the wind server outlived the trainer that started it"
    finally:
        if trainer.poll() is None:
            trainer.kill()
