"""Fuzz a running wind server: N random or garbled payloads, each must get an ErrorReply (or a clean timeout).

``python -m benchmarks.fuzz_server [--quick] [--count 10000]``

Starts ``python -m wind_server serve --model uniform`` in its own process (loopback TCP, SHM off), sends ``count``
payloads in windows of ``window`` concurrent gets, and classifies every outcome: an ErrorReply (by code), a field
reply (a mutation that happened to stay a valid request), a clean client timeout, or an empty reply set. The
server's memory is read from ``/proc/<pid>/status`` (VmRSS) after a warm-up of valid requests, during the run and
at the end; afterwards the server must still answer a valid solve and its health query, and exit 0 on SIGTERM.
Writes results/fuzz_server.json (counts, RSS figures in kB, config).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from benchmarks.transfer import ROOT, ServerProcess
from protocol import keys
from protocol.client import ClientConfig, WindClient
from protocol.codec import CodecError, decode, encode
from protocol.layout import WindCondition, random_layout
from protocol.schemas import ErrorReply, HealthRequest, PrefetchRequest, SolveRequest, WindFieldReply


@dataclass(frozen=True)
class FuzzConfig:
    count: int = 10_000
    window: int = 32          # gets in flight at once
    timeout_s: float = 2.0    # per get
    seed: int = 0


def rss_kb(pid: int) -> int:
    """Resident set size of ``pid`` in kB (VmRSS of /proc/<pid>/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")


def payloads(rng: np.random.Generator, count: int):
    """Yield (kind, bytes): random bytes, mutated valid requests, wrong-typed maps, oversize, deep, huge headers."""
    lay, wind = random_layout(1), WindCondition(30.0, 9.0)
    valid = [encode(SolveRequest("f", "fuzz", 0, 0, lay, wind, "uniform")),
             encode(PrefetchRequest("f", "fuzz", 1, 1, 0, lay, wind, "uniform")), encode(HealthRequest("f"))]
    base = msgpack.unpackb(valid[0], raw=False)
    kinds = ["random", "mutated", "truncated", "wrong_types", "bad_layout", "huge_header", "deep", "oversize"]
    for i in range(count):
        kind = kinds[i % len(kinds)] if i % 400 else "oversize"
        if kind == "oversize" and i % 400:
            kind = "random"
        if kind == "random":
            b = rng.bytes(int(rng.integers(0, 4096)))
        elif kind == "mutated":
            blob = bytearray(valid[int(rng.integers(len(valid)))])
            for j in rng.integers(0, len(blob), size=int(rng.integers(1, 16))):
                blob[j] = int(rng.integers(0, 256))
            b = bytes(blob)
        elif kind == "truncated":
            v = valid[int(rng.integers(len(valid)))]
            b = v[: int(rng.integers(0, len(v)))]
        elif kind == "wrong_types":
            d = dict(base)
            key = list(d)[int(rng.integers(len(d)))]
            d[key] = [None, -1, 2**63, 1.5, "x" * 300, b"\x00", {"a": 1}, [1, 2]][int(rng.integers(8))]
            b = msgpack.packb(d)
        elif kind == "bad_layout":
            d = dict(base)
            d["layout"] = dict(d["layout"], buildings=rng.normal(0, 2000, size=(int(rng.integers(1, 300)), 4)).tolist())
            d["layout"].pop("heights", None)
            b = msgpack.packb(d)
        elif kind == "huge_header":  # declared lengths of 4 GiB: bin32, str32, array32, map32
            b = bytes([[0xC6, 0xDB, 0xDD, 0xDF][int(rng.integers(4))]]) + b"\xff\xff\xff\xff" + rng.bytes(16)
        elif kind == "deep":
            b = b"\x91" * int(rng.integers(10, 100_000)) + b"\xc0"
        else:
            b = rng.bytes(2 << 20)  # 2 MiB > the 1 MiB request limit
        yield kind, b


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.fuzz_server")
    ap.add_argument("--quick", action="store_true", help="1000 payloads")
    ap.add_argument("--count", type=int, default=None)
    ap.add_argument("--out", default=str(ROOT / "results" / "fuzz_server.json"))
    a = ap.parse_args(argv)
    cfg = FuzzConfig(count=a.count or (1000 if a.quick else FuzzConfig.count))
    rng = np.random.default_rng(cfg.seed)
    srv = ServerProcess("uniform", shm=False)
    pid = srv.proc.pid
    outcomes: Counter = Counter()
    by_kind: dict[str, Counter] = {}
    rss: dict[str, int] = {"start": rss_kb(pid)}
    t0 = time.perf_counter()
    try:
        with srv.client_cfg().open() as session:
            client = WindClient(session, ClientConfig(timeout_s=cfg.timeout_s))
            try:
                rid = client.wait_for_replicas(1, 10.0)[0]
                lay, wind = random_layout(2), WindCondition(10.0, 5.0)
                for _ in range(200):
                    client.solve(lay, wind, model="uniform")
                rss["after_warmup"] = rss_kb(pid)
                key = keys.solve_key(rid)
                gen = payloads(rng, cfg.count)
                sent = 0
                while sent < cfg.count:
                    flight = []
                    for kind, b in gen:
                        flight.append((kind, session.get(key, payload=b, timeout=cfg.timeout_s,
                                                         consolidation=zenoh.ConsolidationMode.NONE)))
                        if len(flight) == cfg.window:
                            break
                    for kind, replies in flight:
                        got = [r for r in replies]
                        ok = [r.ok for r in got if r.ok is not None]
                        if not got:
                            outcome = "no_reply"
                        elif not ok:
                            outcome = "client_timeout"
                        else:
                            try:
                                m = decode(ok[0].payload.to_bytes())
                                outcome = f"error:{m.code.value}" if isinstance(m, ErrorReply) else (
                                    "valid_field" if isinstance(m, WindFieldReply) else f"valid:{type(m).__name__}")
                            except CodecError:
                                outcome = "undecodable_reply"
                        outcomes[outcome] += 1
                        by_kind.setdefault(kind, Counter())[outcome] += 1
                    sent += len(flight)
                    if sent % 1000 < cfg.window:
                        rss[f"after_{sent}"] = rss_kb(pid)
                    if srv.proc.poll() is not None:
                        raise RuntimeError(f"wind server died (exit {srv.proc.returncode}) after {sent} payloads")
                rss["end"] = rss_kb(pid)
                f = client.solve(lay, wind, model="uniform")
                health = client.health(timeout_s=2.0)
                alive_after = f.ux.shape == (128, 128) and len(health) == 1
                slots_held = health[0].slots if health else -1
            finally:
                client.close()
    finally:
        rc = srv.stop()
    wall = time.perf_counter() - t0
    res = {"payloads": cfg.count, "outcomes": dict(outcomes), "by_kind": {k: dict(v) for k, v in by_kind.items()},
           "server_alive_after": alive_after,
           "prefetch_slots_held_at_end": slots_held, "server_exit_code_on_sigterm": rc, "rss_kb": rss,
           "rss_growth_kb_after_warmup": rss["end"] - rss["after_warmup"], "wall_s": wall,
           "config": dataclasses.asdict(cfg),
           "method": "VmRSS of the server process from /proc/<pid>/status; growth = end - after 200 valid solves. "
                     "Mutated prefetch requests that stay valid create memory slots (a 128 x 128 field each, at "
                     "most --max-slots=512 kept), which is bounded growth by design."}
    print(json.dumps({k: res[k] for k in ("payloads", "outcomes", "server_alive_after", "prefetch_slots_held_at_end",
                                          "server_exit_code_on_sigterm", "rss_kb", "rss_growth_kb_after_warmup",
                                          "wall_s")}, indent=1))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    bad = {k: v for k, v in outcomes.items() if k in ("no_reply", "undecodable_reply")}
    return 0 if alive_after and rc == 0 and not bad else 1


if __name__ == "__main__":
    sys.exit(main())
