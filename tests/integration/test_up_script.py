"""scripts/up.sh (what `make up` runs): a busy port fails fast with its cause; a stop request saves and exits 0."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(port: int) -> dict[str, str]:
    return {**os.environ, "WINDSAR_PYTHON": sys.executable, "WIND_MODEL": "analytic",
            "ZENOH_ENDPOINT": f"tcp/127.0.0.1:{port}"}


def test_busy_port_fails_within_10_s_naming_the_listener_error() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        t0 = time.monotonic()
        res = subprocess.run(["bash", "scripts/up.sh", "--quick", "--run-dir", "/nonexistent/never-used"],
                             cwd=REPO, env=_env(port), capture_output=True, text=True, timeout=60)
        wall = time.monotonic() - t0
    assert res.returncode == 1, res.stderr
    assert wall < 10.0, wall
    assert "Address already in use" in res.stderr and f"127.0.0.1:{port} is taken" in res.stderr


def test_stop_request_saves_a_checkpoint_and_exits_0(tmp_path: Path) -> None:
    run = tmp_path / "run"
    # its own process group with SIGINT at its default, as a shell's foreground job: Ctrl-C reaches every process
    p = subprocess.Popen(["bash", "scripts/up.sh", "--quick", "--run-dir", str(run), "--no-progress"], cwd=REPO,
                         env=_env(_free_port()), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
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
