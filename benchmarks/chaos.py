"""Chaos: training survives its wind service and its own deaths; the service survives hostile clients.

``python -m benchmarks.chaos [--quick] [--out results/chaos.json]``

1. **wind_kills**: a phase-2 training run (quick network, analytic wind, the trainer starts its own server) during
   which the wind server is SIGKILLed ``wind_kills`` times; figures: the run finished (exit 0, every iteration),
   the trainer's restarts, the final checkpoint loads.
2. **trainer_kills**: a training run SIGKILLed ``trainer_kills`` times at seeded random moments (checkpoint writes
   included: ``save_every`` is 1), each time resumed; figures: checkpoints that failed to load (``latest.pt`` with
   ``weights_only=True``, and its ``.json`` copy), resumes that did not start at the checkpoint's iteration and
   phase.
3. **oversize**: one query of ``oversize_mb`` MB to a server with the default link limit (4 MiB); figure: the
   server's RSS change, and that it still answers.
4. **impostor**: a second "replica" on its own endpoint announcing itself and answering every solve with NaN
   fields; figures: its replies, how many the client accepted (must be 0), and that every solve got a valid field.
5. **flood**: ``flood`` valid solves (``flood_model``, the surrogate by default) in windows of 64 from one client
   while another client solves one layout at a time; figures: the legitimate client's p50 / p99 latency during
   the flood, beside its latency before.

Seeded; each part measures its own baseline where it has one. Prints a table; writes the JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.fuzz_server import rss_kb
from benchmarks.transfer import ROOT, ServerProcess, _free_port
from protocol import keys
from protocol.client import ClientConfig, WindClient
from protocol.codec import encode
from protocol.config import ZenohSessionConfig
from protocol.layout import DISTRICT_SIZE_M, WindCondition, random_layout
from protocol.schemas import WindFieldReply


@dataclass(frozen=True)
class ChaosConfig:
    quick: bool = False
    seed: int = 0
    wind_kills: int = 5
    wind_iterations: int = 400          # quick-setting iterations of the run the server dies under
    trainer_kills: int = 10
    oversize_mb: int = 900
    impostor_solves: int = 20
    flood: int = 2000
    flood_model: str = "surrogate"      # a model that costs what training asks of it (uniform answers in ~0 ms)

    @staticmethod
    def quick_config(seed: int = 0) -> "ChaosConfig":
        return ChaosConfig(quick=True, seed=seed, wind_kills=2, wind_iterations=120, trainer_kills=3,
                           oversize_mb=64, impostor_solves=10, flood=300)


PY = sys.executable
TRAIN = [PY, "-m", "trainer.train", "--quick", "--no-progress"]


def _server_pids(endpoint: str) -> list[int]:
    out = subprocess.run(["pgrep", "-f", f"wind_server serve .*--zenoh-listen {endpoint}"], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


def wind_kills(cfg: ChaosConfig, tmp: Path) -> dict[str, Any]:
    from trainer.checkpoint import checkpoint_meta

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    run = tmp / "wind_kills"
    n = cfg.wind_iterations
    cmd = TRAIN + ["--start-phase", "2", "--imitation-iterations", "0", "--iterations", str(n), "--max-iterations",
                   str(n), "--wind-model", "analytic", "--wind-endpoint", endpoint, "--run-dir", str(run)]
    log = open(tmp / "wind_kills.log", "w")
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    rng = np.random.default_rng(cfg.seed)
    kills = 0
    t0 = time.monotonic()
    while p.poll() is None and kills < cfg.wind_kills:
        time.sleep(float(rng.uniform(6.0, 12.0)))
        pids = _server_pids(endpoint)
        if pids and p.poll() is None:
            os.kill(pids[0], signal.SIGKILL)
            kills += 1
    rc = p.wait(timeout=1800)
    log.close()
    text = (tmp / "wind_kills.log").read_text()
    meta = checkpoint_meta(run / "latest.pt")
    return {"server_kills": kills, "trainer_exit": rc, "iterations_done": int(meta["iteration"]),
            "iterations_asked": n, "restarts": text.count("restarted it"), "outage_messages":
            text.count("no replica answers"), "crashes": int(rc != 0), "checkpoint_loads": True,
            "wall_s": round(time.monotonic() - t0, 1)}


def trainer_kills(cfg: ChaosConfig, tmp: Path) -> dict[str, Any]:
    from trainer.checkpoint import CheckpointError, checkpoint_meta, read_checkpoint

    run = tmp / "trainer_kills"
    rng = np.random.default_rng(cfg.seed + 1)
    corrupt, wrong_resume, kills, resumes = 0, 0, 0, []
    for k in range(cfg.trainer_kills + 1):
        meta = None
        if (run / "latest.pt").exists():
            try:
                read_checkpoint(run / "latest.pt")
                json.loads((run / "latest.json").read_text())
                meta = checkpoint_meta(run / "latest.pt")
            except (CheckpointError, ValueError, OSError):
                corrupt += 1
        resume = ["--resume"] if meta is not None else []
        last = k == cfg.trainer_kills
        cmd = TRAIN + resume + ["--run-dir", str(run), "--save-every", "1",
                                "--iterations", "3" if last else "400", "--max-iterations",
                                "100000", "--wind-model", "analytic", "--wind-endpoint",
                                f"tcp/127.0.0.1:{_free_port()}"]
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if last:
            p.wait(timeout=600)
        else:
            time.sleep(float(rng.uniform(6.0, 16.0)))     # ~4 s of start-up, then ~1 s per iteration
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=30)
            kills += 1
        if meta is not None:
            rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()]
            after = [r for r in rows if r["iteration"] >= int(meta["iteration"])]
            ok = not after or (after[0]["iteration"] == int(meta["iteration"])
                               and after[0]["phase"] == int(meta["curriculum"]["phase"]))
            wrong_resume += int(not ok)
            resumes.append({"from_iteration": int(meta["iteration"]), "phase": int(meta["curriculum"]["phase"]),
                            "ok": ok})
    final = checkpoint_meta(run / "latest.pt")
    return {"kills": kills, "resumes": len(resumes), "resumed_at_checkpoint": sum(r["ok"] for r in resumes),
            "wrong_resumes": wrong_resume, "corrupt_checkpoints": corrupt, "final_iteration": int(final["iteration"]),
            "detail": resumes}


def _client(server: ServerProcess, **kw: Any) -> tuple[Any, WindClient]:
    s = server.client_cfg().open()
    c = WindClient(s, ClientConfig(**kw))
    c.wait_for_replicas(1, timeout_s=10.0)
    return s, c


def oversize(cfg: ChaosConfig) -> dict[str, Any]:
    server = ServerProcess("uniform", shm=False)
    try:
        s, c = _client(server, timeout_s=5.0)
        try:
            lay = random_layout(1)
            c.solve(lay, WindCondition(0.0, 5.0), model="uniform")
            before = rss_kb(server.proc.pid)
            big = bytes(cfg.oversize_mb * 1024 * 1024)
            t0 = time.monotonic()
            replies = list(s.get(keys.solve_key(f"bench-{server.port}"), payload=big, timeout=10.0))
            del big
            time.sleep(1.0)
            after = rss_kb(server.proc.pid)
            still = c.solve(lay, WindCondition(90.0, 5.0), model="uniform").n == 128
            return {"payload_mb": cfg.oversize_mb, "rss_before_mb": round(before / 1024, 1),
                    "rss_after_mb": round(after / 1024, 1), "rss_delta_mb": round((after - before) / 1024, 1),
                    "answers": sum(r.ok is not None for r in replies), "send_s": round(time.monotonic() - t0, 2),
                    "still_answers": still}
        finally:
            c.close()
            s.close()
    finally:
        server.stop()


def impostor(cfg: ChaosConfig) -> dict[str, Any]:
    import zenoh

    server = ServerProcess("uniform", shm=False)
    fake_ep = f"tcp/127.0.0.1:{_free_port()}"
    fake = ZenohSessionConfig(listen=(fake_ep,), shared_memory=False).open()
    answered = [0]
    token = fake.liveliness().declare_token(keys.replica_key("impostor"))
    q = fake.declare_queryable(keys.solve_key("impostor"))

    def serve() -> None:
        from protocol.codec import decode

        for query in q:
            try:
                req = decode(query.payload.to_bytes()) if query.payload is not None else None
                n = getattr(req, "n", 128)
                nan = np.full((n, n), np.nan, np.float32)
                rep = WindFieldReply(request_id=getattr(req, "request_id", ""), env_slot=getattr(req, "env_slot", 0),
                                     epoch=getattr(req, "epoch", 0), n=n, dx_m=DISTRICT_SIZE_M / n, ux=nan, uy=nan, p=None,
                                     model="uniform", compute_ms=0.1, replica_id="impostor")
                query.reply(query.key_expr, encode(rep))
                answered[0] += 1
            except zenoh.ZError:
                return
            finally:
                query.drop()

    threading.Thread(target=serve, daemon=True).start()
    s = ZenohSessionConfig(connect=(server.endpoint, fake_ep), shared_memory=False).open()
    c = WindClient(s, ClientConfig(timeout_s=5.0))
    try:
        c.wait_for_replicas(2, timeout_s=10.0)
        lay = random_layout(2)
        valid = 0
        for k in range(cfg.impostor_solves):
            f = c.solve(lay, WindCondition(float(10 * k), 6.0), model="uniform")
            valid += int(np.isfinite(f.ux).all() and np.isfinite(f.uy).all() and f.n == 128)
        return {"solves": cfg.impostor_solves, "impostor_replies": answered[0], "accepted_from_impostor":
                cfg.impostor_solves - valid, "valid_fields": valid,
                "rejected_share": 1.0 if answered[0] and valid == cfg.impostor_solves else
                (None if not answered[0] else valid / cfg.impostor_solves)}
    finally:
        c.close()
        s.close()
        token.undeclare()
        fake.close()
        server.stop()


def flood(cfg: ChaosConfig) -> dict[str, Any]:
    extra = ("--precision", "fp32") if cfg.flood_model == "surrogate" else ()
    server = ServerProcess(cfg.flood_model, shm=False, extra_args=extra)
    try:
        s1, legit = _client(server, timeout_s=30.0)
        s2, bad = _client(server, timeout_s=60.0)
        try:
            lay = random_layout(3)

            def lat(k: int) -> float:
                t = time.perf_counter()
                legit.solve(lay, WindCondition(float(k % 360), 7.0), model=cfg.flood_model)
                return time.perf_counter() - t

            base = [lat(k) for k in range(20)]
            done = threading.Event()
            errors = [0]

            def storm() -> None:
                k = 0
                while k < cfg.flood:
                    pend = [bad.submit(bad.solve_request(lay, WindCondition(float(j % 360), 9.0), cfg.flood_model))
                            for j in range(k, min(k + 64, cfg.flood))]
                    for p in pend:
                        try:
                            p.result()
                        except Exception:       # noqa: BLE001  busy / timeouts are the flood's own business
                            errors[0] += 1
                    k += len(pend)
                done.set()

            t0 = time.monotonic()
            threading.Thread(target=storm, daemon=True).start()
            during: list[float] = []
            while not done.is_set() and len(during) < 400:
                during.append(lat(len(during)))
            done.wait(timeout=600)
            return {"flood_requests": cfg.flood, "flood_s": round(time.monotonic() - t0, 1),
                    "flood_errors": errors[0], "legit_p50_before_s": float(np.percentile(base, 50)),
                    "legit_p50_s": float(np.percentile(during, 50)) if during else None,
                    "legit_p99_s": float(np.percentile(during, 99)) if during else None,
                    "legit_solves_during": len(during)}
        finally:
            legit.close()
            bad.close()
            s1.close()
            s2.close()
    finally:
        server.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.chaos", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer kills, a smaller payload and flood (~2 min)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "results" / "chaos.json"))
    ap.add_argument("--parts", default="wind_kills,trainer_kills,oversize,impostor,flood",
                    help="comma list of the parts to run")
    a = ap.parse_args(argv)
    cfg = ChaosConfig.quick_config(a.seed) if a.quick else ChaosConfig(seed=a.seed)
    parts = {"wind_kills": wind_kills, "trainer_kills": trainer_kills, "oversize": oversize, "impostor": impostor,
             "flood": flood}
    wanted = [p.strip() for p in a.parts.split(",") if p.strip()]
    bad = [p for p in wanted if p not in parts]
    if bad:
        ap.error(f"--parts: unknown {bad}; choose from {sorted(parts)}")
    res: dict[str, Any] = {"config": asdict(cfg)}
    with tempfile.TemporaryDirectory(prefix="windsar-chaos-") as tmp:
        for name in wanted:
            t0 = time.monotonic()
            fn = parts[name]
            res[name] = fn(cfg, Path(tmp)) if name in ("wind_kills", "trainer_kills") else fn(cfg)  # type: ignore[operator]
            print(f"{name:<14} {time.monotonic() - t0:6.1f} s  " + json.dumps(
                {k: v for k, v in res[name].items() if k != "detail"}), flush=True)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
