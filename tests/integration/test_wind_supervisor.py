"""trainer.wind_supervisor: a SIGKILLed wind server is started again (same replica id, new pid in the pid file, a
line in the log); restarts that keep failing give up with the server's last log lines; a first start that fails
is reported at once, without retries; the command-line form stops its server on SIGTERM."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

from protocol.client import ClientConfig, WindClient
from trainer.wind_process import WindServerSpec
from trainer.wind_supervisor import ServerStartError, SupervisorConfig, WindSupervisor

REPO = Path(__file__).resolve().parents[2]
FAST = SupervisorConfig(start_timeout_s=60.0, backoff_s=0.2, backoff_max_s=0.5, max_failed_starts=2, poll_s=0.1)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _spec(tmp_path: Path, port: int) -> WindServerSpec:
    return WindServerSpec(model="uniform", listen=f"tcp/127.0.0.1:{port}", log_path=str(tmp_path / "wind.log"),
                          replica_id=f"sup-{port}")


@pytest.fixture
def client_for() -> Iterator[Any]:
    opened: list[tuple[Any, WindClient]] = []

    def make(spec: WindServerSpec) -> WindClient:
        s = spec.client_config().open()
        c = WindClient(s, ClientConfig(timeout_s=5.0))
        opened.append((s, c))
        return c

    try:
        yield make
    finally:
        for s, c in opened:
            c.close()
            s.close()


def _until(cond: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def test_a_killed_server_is_started_again_with_its_replica_id(tmp_path: Path, client_for: Any) -> None:
    spec = _spec(tmp_path, _free_port())
    client = client_for(spec)
    pid_file = tmp_path / "wind_server.pid"
    said: list[str] = []
    sup = WindSupervisor(spec, client, FAST, say=said.append, pid_file=str(pid_file))
    try:
        assert sup.start().replica_id == spec.replica_id
        for k in (1, 2):
            first = sup.pid
            assert first is not None and int(pid_file.read_text()) == first
            os.kill(first, signal.SIGKILL)
            _until(lambda k=k: sup.restarts == k, 60.0, f"restart {k}")
            assert sup.pid != first and int(pid_file.read_text()) == sup.pid and sup.failure is None
            assert any(h.replica_id == spec.replica_id for h in client.health(timeout_s=2.0))
        log = Path(spec.log_path or "").read_text()
        assert log.count("wind: restarted the wind server") == 2 and "exited with code -9" in log
        assert sum("restarted the wind server" in x for x in said) == 2
    finally:
        sup.stop()
    assert not pid_file.exists()


def test_restarts_that_keep_failing_give_up_with_the_logs_last_lines(tmp_path: Path, client_for: Any) -> None:
    port = _free_port()
    spec = _spec(tmp_path, port)
    gave_up: list[str] = []
    slow_restart = SupervisorConfig(start_timeout_s=60.0, backoff_s=1.0, backoff_max_s=1.0, max_failed_starts=2,
                                    poll_s=0.1)              # time to take the port before the first restart
    sup = WindSupervisor(spec, client_for(spec), slow_restart, say=lambda _: None, on_give_up=gave_up.append)
    blocker = socket.socket()
    try:
        sup.start()
        pid = sup.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        _until(lambda: not sup.alive(), 10.0, "the server's death")
        blocker.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        blocker.bind(("127.0.0.1", port))        # its endpoint is now taken: every restart fails at once
        blocker.listen()
        _until(lambda: bool(gave_up), 60.0, "the supervisor to give up")
    finally:
        sup.stop()
        blocker.close()
    assert sup.failure == gave_up[0] and "failed to start 2 times in a row" in gave_up[0]
    assert "Address already in use" in gave_up[0] and sup.restarts == 0


def test_a_first_start_that_fails_is_reported_without_retries(tmp_path: Path, client_for: Any) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        spec = _spec(tmp_path, taken.getsockname()[1])
        sup = WindSupervisor(spec, client_for(spec), FAST, say=lambda _: None)
        t0 = time.monotonic()
        with pytest.raises(ServerStartError, match="Address already in use"):
            sup.start()
        sup.stop()
    assert time.monotonic() - t0 < 20.0 and sup.restarts == 0


def test_the_command_stops_its_server_on_sigterm(tmp_path: Path) -> None:
    port = _free_port()
    pid_file, log = tmp_path / "run" / "wind_server.pid", tmp_path / "wind.log"
    p = subprocess.Popen([sys.executable, "-m", "trainer.wind_supervisor", "--model", "uniform", "--listen",
                          f"tcp/127.0.0.1:{port}", "--replica-id", "cli", "--log", str(log), "--pid-file",
                          str(pid_file)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _until(lambda: '"event": "ready"' in (log.read_text() if log.exists() else ""), 60.0, "the ready line")
        server = int(pid_file.read_text())
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=30) == 0
    finally:
        if p.poll() is None:
            p.kill()
    assert not pid_file.exists() and '"event": "stopped"' in log.read_text()
    with pytest.raises(ProcessLookupError):
        os.kill(server, 0)
