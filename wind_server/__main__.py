"""``python -m wind_server serve|health``: run one wind replica, or check that one answers.

serve: ``python -m wind_server serve [--model surrogate|analytic|uniform] [--checkpoint PATH] [--replica-id ID]
[--emulate-ms X [--emulate-mode sleep|busy]] [--max-batch N] [--max-slots N] [zenoh flags]``. Prints one JSON line
``{"event": "ready", ...}`` on stdout once the queryables and the liveliness token are declared; SIGTERM/SIGINT
undeclare everything, close the session and exit 0.

health: ``python -m wind_server health [--timeout 10] [--count 1] [zenoh flags]``: exits 0 and prints the replicas'
health as one JSON line once ``--count`` replicas answer, else exits 1 with a one-line reason after ``--timeout`` s.
Zenoh flags (``--zenoh-mode/--zenoh-listen/--zenoh-connect/--shm/--no-shm``) and WINDSAR_ZENOH_* env vars as in
``protocol.config``; serve defaults to listening on tcp/127.0.0.1:7447, health to connecting there.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
import zipfile
from pathlib import Path

from protocol.bounds import number
from protocol.cli import InputError, OneLineParser, exit_code, report
from protocol.config import add_cli_args, from_cli
from protocol.device import DeviceError, add_device_arg, is_cuda, resolve_device

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
_REPLICA_ID = re.compile(r"^[A-Za-z0-9_-]{0,64}$")


def _default_replica_id() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "-", f"{socket.gethostname()}-{os.getpid()}")[:64]


def _replica_id(text: str) -> str:
    if not _REPLICA_ID.match(text):
        raise argparse.ArgumentTypeError(f"expected a key chunk of up to 64 letters, digits, '_' or '-' (or '' for "
                                         f"host-pid), got {text!r}")
    return text


def _check_serve(args: argparse.Namespace) -> None:
    """What can be checked before torch or a zenoh session start: the surrogate checkpoint's file."""
    if args.model != "surrogate":
        return
    if is_cuda(args.device):         # a GPU that is not there: refused before the checkpoint or zenoh
        try:
            resolve_device(args.device)
        except DeviceError as e:
            raise InputError(str(e)) from None
    p = Path(args.checkpoint)
    hint = "train one (python -m wind_server.surrogate.train) or serve --model analytic"
    if not p.is_file():
        raise InputError(f"--checkpoint {p}: no surrogate checkpoint there" + (" (a directory)" if p.is_dir() else "")
                         + f"; {hint}")
    if not zipfile.is_zipfile(p):
        raise InputError(f"--checkpoint {p}: not a torch checkpoint (torch.save writes a zip archive); {hint}")


def _serve(args: argparse.Namespace) -> int:
    from wind_server.backends import BackendUnavailable, make_backend
    from wind_server.service import ServiceConfig, WindService

    if args.model == "surrogate":  # only the CNN needs torch (keeps uniform/analytic replicas light)
        import torch

        torch.set_num_threads(max(1, int(args.threads)))
    zcfg = from_cli(args, role="server")
    try:
        backend = make_backend(args.model, args.checkpoint, args.emulate_ms, args.emulate_mode, args.precision,
                               args.device)
    except (BackendUnavailable, ValueError) as e:
        print(f"wind_server serve: {e}", file=sys.stderr)
        return 2
    cfg = ServiceConfig(replica_id=args.replica_id or _default_replica_id(), max_batch=args.max_batch,
                        max_slots=args.max_slots)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = zcfg.open()
    except Exception as e:  # zenoh.ZError, e.g. "Address already in use"
        print(f"wind_server serve: cannot open zenoh session {zcfg}: {e}", file=sys.stderr)
        return 2
    try:
        service = WindService(session, backend, cfg)
        try:
            print(json.dumps({"event": "ready", "replica_id": cfg.replica_id, "model": backend.name,
                              "precision": getattr(backend, "precision", None),
                              "device": getattr(backend, "device", "cpu"), "emulate_ms": args.emulate_ms, "zenoh": dataclasses.asdict(zcfg),
                              "service": dataclasses.asdict(cfg)}), flush=True)
            while not stop.wait(0.2):
                if not service.solver.alive:
                    print("wind_server serve: the solve thread ended unexpectedly", file=sys.stderr)
                    return 1
        finally:
            service.close()
    finally:
        session.close()
    print(json.dumps({"event": "stopped", "replica_id": cfg.replica_id}), flush=True)
    return 0


def _health(args: argparse.Namespace) -> int:
    from protocol.client import ClientConfig, WindClient, WindUnavailableError

    zcfg = from_cli(args, role="client")
    deadline = time.monotonic() + args.timeout
    session = zcfg.open()
    try:
        client = WindClient(session, ClientConfig(discovery_timeout_s=args.timeout))
        try:
            try:
                client.wait_for_replicas(args.count, max(0.0, deadline - time.monotonic()))
            except WindUnavailableError as e:
                print(f"wind_server health: {e}", file=sys.stderr)
                return 1
            while True:
                replies = client.health(timeout_s=max(0.1, min(2.0, deadline - time.monotonic())))
                if len(replies) >= args.count:
                    print(json.dumps([dataclasses.asdict(r) for r in replies]), flush=True)
                    return 0
                if time.monotonic() >= deadline:
                    print(f"wind_server health: {len(replies)} of {args.count} replicas answered health within "
                          f"{args.timeout} s", file=sys.stderr)
                    return 1
                time.sleep(0.05)
        finally:
            client.close()
    finally:
        session.close()


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="python -m wind_server", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="run one wind replica on the zenoh protocol")
    s.add_argument("--model", choices=("surrogate", "analytic", "uniform"), default="surrogate")
    s.add_argument("--checkpoint", default="checkpoints/wind_surrogate.pt")
    s.add_argument("--replica-id", default="", type=_replica_id, help="key chunk naming this replica (default host-pid)")
    s.add_argument("--emulate-ms", type=number("float", ge=0), default=None,
                   help="EMULATION for benchmarks: spend X ms per batch (model name becomes 'emulated')")
    s.add_argument("--emulate-mode", choices=("sleep", "busy"), default="sleep")
    s.add_argument("--max-batch", type=number("int", ge=1), default=64)
    s.add_argument("--max-slots", type=number("int", ge=1), default=512)
    s.add_argument("--threads", type=number("int", ge=1), default=1, help="torch threads")
    s.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                   help="surrogate arithmetic: auto = bf16 on CPUs with AMX, else fp32")
    s.add_argument("--log-level", default="WARNING", type=str.upper, choices=LOG_LEVELS)
    add_device_arg(s, default="cpu", what="the surrogate (--model surrogate)")
    add_cli_args(s)
    h = sub.add_parser("health", help="exit 0 once a replica answers its health query")
    h.add_argument("--timeout", type=number("float", gt=0), default=10.0)
    h.add_argument("--count", type=number("int", ge=1), default=1)
    h.add_argument("--log-level", default="WARNING", type=str.upper, choices=LOG_LEVELS)
    add_cli_args(h)
    return ap


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.cmd == "serve":
            _check_serve(args)
    except SystemExit as e:          # argparse: --help (0) or its one-line error (2)
        return exit_code(e)
    except InputError as e:
        return report(e)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return _serve(args) if args.cmd == "serve" else _health(args)


if __name__ == "__main__":
    sys.exit(main())
