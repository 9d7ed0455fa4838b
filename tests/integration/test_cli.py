"""`python -m wind_server serve` / `health` as processes: readiness, health exit codes, clean SIGTERM shutdown."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wind_server", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_serve_health_and_sigterm(sock_dir):
    ep = f"unixsock-stream/{sock_dir}/cli.sock"
    proc = subprocess.Popen([sys.executable, "-m", "wind_server", "serve", "--model", "uniform", "--replica-id",
                             "cli1", "--zenoh-listen", ep, "--zenoh-connect", "", "--no-shm"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = json.loads(proc.stdout.readline())
        assert ready["event"] == "ready" and ready["replica_id"] == "cli1" and ready["model"] == "uniform"
        h = _run("health", "--timeout", "10", "--zenoh-connect", ep, "--no-shm")
        assert h.returncode == 0, h.stderr
        (rep,) = json.loads(h.stdout)
        assert rep["replica_id"] == "cli1" and rep["model"] == "uniform"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        assert time.monotonic() - t0 < 5.0
        assert json.loads(proc.stdout.readline())["event"] == "stopped"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_health_fails_cleanly_without_server(sock_dir):
    t0 = time.monotonic()
    h = _run("health", "--timeout", "1", "--zenoh-connect", f"unixsock-stream/{sock_dir}/none.sock")
    assert h.returncode == 1 and "alive" in h.stderr and time.monotonic() - t0 < 15.0


def test_serve_refuses_missing_checkpoint():
    r = _run("serve", "--model", "surrogate", "--checkpoint", "/nonexistent/w.pt", "--zenoh-listen", "")
    assert r.returncode == 2 and "surrogate" in r.stderr and len(r.stderr.strip().splitlines()) == 1
