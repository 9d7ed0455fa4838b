"""Keep one wind server running: start it, start it again whenever it dies (with backoff, one line each time),
and give up, with the server's last log lines, when it keeps crashing at start-up.

This is the one supervision code path of the project. ``scripts/up.sh`` (``make up``) runs it as its own process
beside the trainer::

    python -m trainer.wind_supervisor --model surrogate --listen tcp/127.0.0.1:7447 --replica-id up-123 \\
        --log logs/wind_server.log --pid-file .run/wind_server.pid

and ``trainer.envs.WindLink`` runs it in-process for a server the trainer started itself. A restarted server keeps
the replica id (health checks keep finding the same server); the pid file always holds the running server's pid
(what ``make down`` stops; what ``benchmarks.chaos`` kills). SIGTERM (or Ctrl-C when run by hand) stops the
server (SIGINT -> SIGTERM -> SIGKILL) and exits 0; exit 1 when the first start fails or the restarts give up.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from protocol.schemas import HealthReply
from trainer.wind_process import WindServerProcess, WindServerSpec


@dataclass(frozen=True)
class SupervisorConfig:
    """start_timeout_s: a (re)start not healthy within this is a failed start; backoff_s: the wait before the
    first restart, doubled after each failed start up to backoff_max_s and reset once a restart is healthy;
    max_failed_starts: failed starts in a row before giving up; poll_s: how often the server is looked at;
    tail_lines: log lines quoted when giving up."""

    start_timeout_s: float = 120.0
    backoff_s: float = 1.0
    backoff_max_s: float = 30.0
    max_failed_starts: int = 3
    poll_s: float = 0.5
    tail_lines: int = 5

    def __post_init__(self) -> None:
        if self.start_timeout_s <= 0 or self.backoff_s <= 0 or self.backoff_max_s < self.backoff_s or self.poll_s <= 0:
            raise ValueError(f"SupervisorConfig: need start_timeout_s, backoff_s, poll_s > 0 and backoff_max_s >= "
                             f"backoff_s, got {self}")
        if self.max_failed_starts < 1 or self.tail_lines < 0:
            raise ValueError(f"SupervisorConfig: need max_failed_starts >= 1 and tail_lines >= 0, got {self}")


class ServerStartError(RuntimeError):
    """The wind server did not become healthy; the message quotes the last lines of its log."""


def log_tail(path: str | None, n: int) -> str:
    """The last ``n`` lines of ``path``, indented, or a note saying why there are none."""
    if not path:
        return "  (the server wrote to the terminal: see above)"
    try:
        with open(path, errors="replace") as f:
            lines = deque(f, maxlen=n)
    except OSError as e:
        return f"  (cannot read {path}: {e})"
    return "".join(f"  {x.rstrip()}\n" for x in lines).rstrip("\n") or f"  ({path} is empty)"


class WindSupervisor:
    """``start()`` starts the server and waits until it is healthy (raises ``ServerStartError`` if not, without
    retrying: a first start that fails is a setting to fix); from then on a thread restarts it whenever it exits.
    ``failure`` holds the message once the restarts gave up (``on_give_up`` is called with it; without one,
    ``say``). ``say`` gets each restart line, which is also appended to the server's log."""

    def __init__(self, spec: WindServerSpec, client: Any, cfg: SupervisorConfig | None = None,
                 say: Callable[[str], None] = print, pid_file: str | None = None,
                 on_give_up: Callable[[str], None] | None = None) -> None:
        self.spec, self.client, self.cfg = spec, client, cfg or SupervisorConfig()
        self.say, self.pid_file, self.on_give_up = say, pid_file, on_give_up
        self.proc = WindServerProcess(spec, start_timeout_s=self.cfg.start_timeout_s)
        self.restarts = 0
        self.failure: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def pid(self) -> int | None:
        p = self.proc.proc
        return None if p is None else p.pid

    def alive(self) -> bool:
        p = self.proc.proc
        return p is not None and p.poll() is None

    def launch(self) -> None:
        """Start the server process without waiting for it (``start`` then waits): a caller that still has to open
        its client overlaps the two start-ups."""
        self.proc.stop()          # a dead server's log handle is closed before the next one opens it
        self.proc.start()
        self._write_pid()

    def start(self) -> HealthReply:
        health = self._start_once(launched=self.proc.proc is not None)   # launch() ran: wait for that one
        if health is None:
            raise ServerStartError("the wind server's start was cancelled (stop requested)")
        # restarts run on this thread; PR_SET_PDEATHSIG ties each restarted server to it, so it lives until stop()
        self._thread = threading.Thread(target=self._watch, name="wind-supervisor", daemon=True)
        self._thread.start()
        return health

    def _start_once(self, launched: bool = False) -> HealthReply | None:
        if not launched:
            self.launch()
        try:
            return self.proc.wait_healthy(self.client, cancelled=self._stop.is_set)
        except (RuntimeError, TimeoutError) as e:
            code = self.proc.proc.poll() if self.proc.proc is not None else None
            self.proc.stop()
            raise ServerStartError(f"{e}\nthe last lines of {self.spec.log_path or 'its output'} (exit code {code}):\n"
                                   f"{log_tail(self.spec.log_path, self.cfg.tail_lines)}") from None

    def _write_pid(self) -> None:
        if self.pid_file and self.pid is not None:
            tmp = Path(self.pid_file + ".tmp")
            tmp.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(f"{self.pid}\n")
            tmp.replace(self.pid_file)

    def _note(self, line: str) -> None:
        """A restart line: to ``say`` and to the server's log (beside the server's own lines)."""
        self.say(line)
        if self.spec.log_path:
            with open(self.spec.log_path, "a") as f:
                f.write(f"{line}\n")

    def _watch(self) -> None:
        while not self._stop.wait(self.cfg.poll_s):
            p = self.proc.proc
            if p is None or p.poll() is None:
                continue
            what = f"the wind server (pid {p.pid}) exited with code {p.returncode}"
            delay, failed = self.cfg.backoff_s, 0
            while True:
                self._note(f"wind: {what}; starting it again in {delay:.0f} s (restart {self.restarts + 1})")
                if self._stop.wait(delay):
                    return
                t0 = time.monotonic()
                try:
                    if self._start_once() is None:
                        return                      # stop requested during the start
                except ServerStartError as e:
                    failed += 1
                    if failed >= self.cfg.max_failed_starts:
                        self._give_up(failed, e)
                        return
                    what = f"the restarted wind server did not become healthy ({failed} of " \
                           f"{self.cfg.max_failed_starts} failed starts)"
                    delay = min(2.0 * delay, self.cfg.backoff_max_s)
                    continue
                self.restarts += 1
                self._note(f"wind: restarted the wind server (restart {self.restarts}, pid {self.pid}, replica "
                           f"{self.spec.replica_id or 'default id'}) in {time.monotonic() - t0:.1f} s")
                break

    def _give_up(self, failed: int, err: ServerStartError) -> None:
        self.failure = (f"wind: the wind server failed to start {failed} times in a row; giving up. Fix the cause, "
                        f"then run the same command again (training resumes from its checkpoint). {err}")
        if self.spec.log_path:
            with open(self.spec.log_path, "a") as f:
                f.write(f"wind: gave up after {failed} failed starts in a row\n")
        (self.on_give_up or self.say)(self.failure)

    def request_stop(self) -> None:
        """Ask the watcher (and a start in progress) to stop, without waiting; safe in a signal handler."""
        self._stop.set()

    def stop(self) -> int | None:
        """Stop watching, then stop the server; remove the pid file. Returns the server's exit code."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=self.cfg.start_timeout_s + 30.0)
        code = self.proc.stop()
        if self.pid_file:
            Path(self.pid_file).unlink(missing_ok=True)
        return code


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m trainer.wind_supervisor", description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="surrogate", choices=("surrogate", "analytic", "uniform"))
    ap.add_argument("--listen", required=True, help="the server's zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--replica-id", required=True, help="the server's --replica-id (kept across restarts)")
    ap.add_argument("--log", required=True, help="the server's log (appended to), restart lines included")
    ap.add_argument("--pid-file", default=None, help="holds the running server's pid; removed on exit")
    ap.add_argument("--start-timeout", type=float, default=120.0, help="seconds a (re)start may take to be healthy")
    ap.add_argument("--max-failed-starts", type=int, default=3, help="failed restarts in a row before giving up")
    ap.add_argument("--checkpoint", default=None, help="the surrogate checkpoint (default: the server's)")
    a = ap.parse_args(argv)
    from protocol.client import ClientConfig, WindClient

    spec = WindServerSpec(model=a.model, listen=a.listen, checkpoint=a.checkpoint, log_path=a.log,
                          replica_id=a.replica_id)
    stop = threading.Event()

    def give_up(message: str) -> None:
        print(message, file=sys.stderr, flush=True)
        stop.set()

    sup = WindSupervisor(spec, None, SupervisorConfig(start_timeout_s=a.start_timeout,
                                                      max_failed_starts=a.max_failed_starts),
                         say=lambda line: print(line, flush=True), pid_file=a.pid_file, on_give_up=give_up)

    def on_stop(*_: object) -> None:
        stop.set()
        sup.request_stop()

    signal.signal(signal.SIGTERM, on_stop)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:   # run by hand; ignored under up.sh's `&`
        signal.signal(signal.SIGINT, on_stop)
    sup.launch()
    # the session opens once the server serves: a session whose endpoint is held by something else (a busy port)
    # takes 10 s to close; a server that died is reported by start() below without one
    t0 = time.monotonic()
    while sup.alive() and '"event": "ready"' not in Path(a.log).read_text(errors="replace") \
            and time.monotonic() - t0 < a.start_timeout and not stop.is_set():
        time.sleep(0.1)
    session = spec.client_config().open() if sup.alive() else None
    sup.client = None if session is None else WindClient(session, ClientConfig(timeout_s=5.0))
    try:
        try:
            sup.start()
        except ServerStartError as e:
            if stop.is_set():
                return 0                # asked to stop while it started
            print(f"wind: the wind server exited during start-up: {e}", file=sys.stderr, flush=True)
            return 1
        while not stop.wait(1.0):
            pass
        return 1 if sup.failure else 0
    finally:
        sup.stop()
        if sup.client is not None:
            sup.client.close()
        if session is not None:
            session.close()


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
