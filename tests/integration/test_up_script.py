"""scripts/up.sh (what `make up` runs): a busy port fails fast with its cause; a stop request saves and exits 0 and
stops the server; restarts of its wind server that keep failing stop the job with the server's last log lines
(slow; three SIGKILLs that the run survives: tests/benchmarks/test_chaos.py, the same launch). Each run keeps its pid files and
logs in its own directories (WINDSAR_STATE_DIR, WINDSAR_LOG_DIR), never a user's .run/ and logs/."""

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


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(port: int, tmp: Path) -> dict[str, str]:
    return {**os.environ, "WINDSAR_PYTHON": sys.executable, "WIND_MODEL": "analytic",
            "ZENOH_ENDPOINT": f"tcp/127.0.0.1:{port}", "WINDSAR_STATE_DIR": str(tmp / "state"),
            "WINDSAR_LOG_DIR": str(tmp / "logs")}


def test_busy_port_fails_within_10_s_naming_the_listener_error(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        t0 = time.monotonic()
        res = subprocess.run(["bash", "scripts/up.sh", "--quick", "--run-dir", "/nonexistent/never-used"],
                             cwd=REPO, env=_env(port, tmp_path), capture_output=True, text=True, timeout=60)
        wall = time.monotonic() - t0
    assert res.returncode == 1, res.stderr
    assert wall < 10.0, wall
    assert "Address already in use" in res.stderr and f"127.0.0.1:{port} is taken" in res.stderr


def test_stop_request_saves_a_checkpoint_and_exits_0(tmp_path: Path) -> None:
    run = tmp_path / "run"
    # its own process group with SIGINT at its default, as a shell's foreground job: Ctrl-C reaches every process
    p = subprocess.Popen(["bash", "scripts/up.sh", "--quick", "--run-dir", str(run), "--no-progress"], cwd=REPO,
                         env=_env(_free_port(), tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while not (run / "metrics.jsonl").is_file():          # training has started
            assert p.poll() is None and time.monotonic() < deadline, p.stdout.read() if p.poll() is not None else ""
            time.sleep(0.5)
        os.killpg(p.pid, signal.SIGINT)                       # Ctrl-C: the terminal signals the whole group
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out[-2000:]
    assert "stopped cleanly" in out and "wind server stopped" in out
    assert (run / "latest.pt").is_file()
    assert not list((tmp_path / "state").glob("*.pid"))        # nothing left for `make down`


@pytest.mark.slow
def test_restarts_that_keep_failing_stop_the_job_with_the_servers_last_lines(tmp_path: Path) -> None:
    port, run = _free_port(), tmp_path / "run"
    p = subprocess.Popen(["bash", "scripts/up.sh", "--quick", "--start-phase", "2", "--imitation-iterations", "0",
                          "--iterations", "500", "--run-dir", str(run), "--no-progress"], cwd=REPO,
                         env=_env(port, tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    blocker = socket.socket()
    try:
        deadline = time.monotonic() + 180
        while not (run / "metrics.jsonl").is_file():          # training in wind has started
            assert p.poll() is None and time.monotonic() < deadline, p.stdout.read() if p.poll() is not None else ""
            time.sleep(0.5)
        os.kill(int((tmp_path / "state" / "wind_server.pid").read_text()), signal.SIGKILL)
        blocker.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        for _ in range(50):                                    # take its port before the restart (after 1 s)
            try:
                blocker.bind(("127.0.0.1", port))
                break
            except OSError:
                time.sleep(0.02)
        blocker.listen()
        out, _ = p.communicate(timeout=120)
    finally:
        blocker.close()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 1, out[-3000:]
    assert "failed to start 3 times in a row; giving up" in out and "Address already in use" in out, out[-3000:]
    assert "could not be kept running" in out and "wind server stopped" in out
    assert not list((tmp_path / "state").glob("*.pid"))
