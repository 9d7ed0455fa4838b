"""Start, probe and stop the wind service as a separate process (``python -m wind_server serve``).

The trainer never imports ``wind_server``: it talks to it over zenoh (``protocol``) and owns, at most, the
subprocess it started. ``probe_health`` asks ``windsar/wind/health/*`` for ``HealthReply`` messages;
``WindServerProcess`` starts the server in its own process group (so a Ctrl-C in the terminal reaches the
trainer first, which then stops the server with SIGINT -> SIGTERM -> SIGKILL after grace periods).
Keeping it running (restarts) is ``trainer.wind_supervisor``'s job.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Callable

from protocol.config import ZenohSessionConfig
from protocol.schemas import HealthReply


def probe_health(client: Any, timeout_s: float = 1.0, model: str | None = None) -> list[HealthReply]:
    """The ``HealthReply`` of every replica that answers ``client`` (a ``WindClient``) within ``timeout_s``,
    optionally only those serving ``model``."""
    return [h for h in client.health(timeout_s=timeout_s) if model is None or h.model == model]


@dataclass(frozen=True)
class WindServerSpec:
    """How to start the service: ``--model`` and the endpoint it listens on (the trainer connects there);
    ``replica_id``: the server's ``--replica-id`` (None: its default, host-pid), which health checks then ask for."""

    model: str = "surrogate"
    listen: str = "tcp/127.0.0.1:7447"
    checkpoint: str | None = None
    log_path: str | None = None          # server stdout/stderr go here (None: inherit the terminal)
    extra_args: tuple[str, ...] = ()
    replica_id: str | None = None

    def client_config(self) -> ZenohSessionConfig:
        # the server this process starts, on its own endpoint; credentials / TLS / limits from WINDSAR_ZENOH_*
        return ZenohSessionConfig(mode="peer", connect=(self.listen,), shared_memory=False).with_env(endpoints=False)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the process that started it dies (even by SIGKILL), so a killed
    trainer leaves no orphaned wind server (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere a no-op)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)   # 1 = PR_SET_PDEATHSIG


class WindServerProcess:
    """A wind server subprocess; ``with WindServerProcess(spec) as proc:`` starts it and waits for health."""

    def __init__(self, spec: WindServerSpec, start_timeout_s: float = 120.0) -> None:
        self.spec = spec
        self.start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen | None = None
        self._log_file: BinaryIO | None = None

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "wind_server", "serve", "--model", self.spec.model,
               "--zenoh-mode", "peer", "--zenoh-listen", self.spec.listen, "--zenoh-connect", ""]
        if self.spec.checkpoint:
            cmd += ["--checkpoint", self.spec.checkpoint]
        if self.spec.replica_id:
            cmd += ["--replica-id", self.spec.replica_id]
        return cmd + list(self.spec.extra_args)

    def start(self) -> None:
        if self.spec.log_path:
            Path(self.spec.log_path).parent.mkdir(parents=True, exist_ok=True)
            self._log_file = open(self.spec.log_path, "ab")
        out = self._log_file if self._log_file is not None else None
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # our own serve flags name the endpoints: the server must not take WINDSAR_ZENOH_MODE/CONNECT/LISTEN
        for k in ("WINDSAR_ZENOH_MODE", "WINDSAR_ZENOH_CONNECT", "WINDSAR_ZENOH_LISTEN"):
            env.pop(k, None)
        self.proc = subprocess.Popen(self.command(), stdout=out, stderr=subprocess.STDOUT if out else None,
                                     start_new_session=True, env=env, cwd=str(Path(__file__).resolve().parents[1]),
                                     preexec_fn=_die_with_parent)

    def wait_healthy(self, client: Any, cancelled: Callable[[], bool] | None = None) -> HealthReply | None:
        """Poll health until this server answers (its replica id when the spec names one, else its model); raise
        if the process dies or the timeout passes; None when ``cancelled()`` turns true first."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.start_timeout_s:
            if cancelled is not None and cancelled():
                return None
            if self.proc is not None and self.proc.poll() is not None:
                hint = " (without a surrogate checkpoint, choose the analytic model)" if self.spec.model == "surrogate" else ""
                raise RuntimeError(
                    f"wind server exited with code {self.proc.returncode} before becoming healthy "
                    f"(command: {' '.join(self.command())}; log: {self.spec.log_path or 'terminal'}). "
                    f"Check the log{hint}.")
            replies = [h for h in probe_health(client, timeout_s=1.0, model=self.spec.model)
                       if not self.spec.replica_id or h.replica_id == self.spec.replica_id]
            if replies:
                return replies[0]
            time.sleep(0.5)
        self.stop()
        raise TimeoutError(f"wind server ({self.spec.model}) not healthy after {self.start_timeout_s:.0f} s on "
                           f"{self.spec.listen}; see {self.spec.log_path or 'the terminal output'}")

    def stop(self, grace_s: float = 10.0) -> int | None:
        """Stop the server and its process group (SIGINT, then SIGTERM, then SIGKILL). Returns its exit code."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    p.wait(timeout=wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        self.proc = None
        return p.returncode

    def __enter__(self) -> "WindServerProcess":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
