"""Chaos: training survives its wind service and its own deaths; the service survives hostile clients.

``python -m benchmarks.chaos [--quick] [--out results/chaos.json]``

1. **wind_kills**: the main job as users run it, ``scripts/up.sh`` (what ``make up`` runs: its supervisor keeps the
   wind server running, the trainer runs with ``--no-start-server``), in the quick setting from phase 2 with
   ``wind_model``; the server that up.sh started (``$WINDSAR_STATE_DIR/wind_server.pid``) is SIGKILLed
   ``wind_kills`` times, each time once the previous restart serves; figures: up.sh's exit code, iterations done
   of those asked, the restarts in its output, seconds from each kill to the restarted server's ready line, the
   final checkpoint loads.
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
6. **capacity**: what replicas of ``flood_model`` (128 cells, its default precision, as ``make up`` serves it)
   answer: ``capacity_solves`` solves in windows of 64 from one client to 1 and to 2 replicas (the second joins
   the first as a peer; the client finds it by liveliness); then one replica while ``capacity_flood`` solves
   arrive under ``capacity_identities`` self-chosen client ids (the batcher is fair per client id): a
   legitimate client's latency.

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
from dataclasses import asdict, dataclass, replace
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
    wind_iterations: int = 150          # quick-setting iterations of the up.sh run the server dies under
    wind_model: str = "surrogate"       # the server up.sh starts (make up's default)
    wind_kill_gap_s: tuple[float, float] = (5.0, 9.0)   # seeded wait before each kill, once the server serves
    wind_timeout_s: float = 900.0       # the whole up.sh run, start to exit
    trainer_kills: int = 10
    oversize_mb: int = 900
    impostor_solves: int = 20
    flood: int = 2000
    flood_model: str = "surrogate"      # a model that costs what training asks of it (uniform answers in ~0 ms)
    capacity_solves: int = 512
    capacity_identities: int = 48
    capacity_flood: int = 1500

    @staticmethod
    def quick_config(seed: int = 0) -> "ChaosConfig":
        return ChaosConfig(quick=True, seed=seed, wind_kills=3, wind_iterations=60, wind_model="analytic",
                           wind_timeout_s=420.0, trainer_kills=3, oversize_mb=64, impostor_solves=10, flood=300,
                           capacity_solves=128, capacity_flood=300)


PY = sys.executable
TRAIN = [PY, "-m", "trainer.train", "--quick", "--no-progress"]


UP = ["bash", str(ROOT / "scripts" / "up.sh")]


def _ready_lines(log: Path) -> int:
    return log.read_text(errors="replace").count('"event": "ready"') if log.is_file() else 0


def _wind_server_pid(pid_file: Path) -> int | None:
    """The pid in ``pid_file`` when it names a running ``wind_server serve`` process."""
    try:
        pid = int(pid_file.read_text().strip())
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except (OSError, ValueError):
        return None
    return pid if b"wind_server" in cmd and b"serve" in cmd else None


def wind_kills(cfg: ChaosConfig, tmp: Path) -> dict[str, Any]:
    from trainer.checkpoint import CheckpointError, checkpoint_meta

    run, state, logs = tmp / "wind_kills", tmp / "wind_kills_state", tmp / "wind_kills_logs"
    n = cfg.wind_iterations
    env = {**os.environ, "WINDSAR_PYTHON": PY, "WIND_MODEL": cfg.wind_model, "WINDSAR_STATE_DIR": str(state),
           "WINDSAR_LOG_DIR": str(logs), "ZENOH_ENDPOINT": f"tcp/127.0.0.1:{_free_port()}"}
    cmd = UP + ["--quick", "--start-phase", "2", "--imitation-iterations", "0", "--iterations", str(n),
                "--max-iterations", str(n), "--run-dir", str(run), "--no-progress"]
    rng = np.random.default_rng(cfg.seed)
    server_log, out_path = logs / "wind_server.log", tmp / "wind_kills.log"
    kills, back_s = 0, []
    t0 = time.monotonic()
    deadline = t0 + cfg.wind_timeout_s
    with open(out_path, "w") as out:
        p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            while p.poll() is None and not (run / "metrics.jsonl").is_file() and time.monotonic() < deadline:
                time.sleep(0.5)                      # the first iteration in wind is done
            while p.poll() is None and kills < cfg.wind_kills and time.monotonic() < deadline:
                time.sleep(float(rng.uniform(*cfg.wind_kill_gap_s)))
                ready, pid = _ready_lines(server_log), _wind_server_pid(state / "wind_server.pid")
                if pid is None or p.poll() is not None:
                    continue
                os.kill(pid, signal.SIGKILL)
                kills += 1
                t_kill = time.monotonic()
                while p.poll() is None and _ready_lines(server_log) <= ready and time.monotonic() < deadline:
                    time.sleep(0.2)
                if _ready_lines(server_log) > ready:
                    back_s.append(round(time.monotonic() - t_kill, 1))
            rc = p.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            rc = None
        finally:
            if p.poll() is None:                     # over its time: stop the whole launch (its server follows)
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=30)
    text = out_path.read_text(errors="replace")
    try:
        done, loads = int(checkpoint_meta(run / "latest.pt")["iteration"]), True
    except (CheckpointError, OSError, KeyError):
        done, loads = 0, False
    return {"launch": "scripts/up.sh", "wind_model": cfg.wind_model, "server_kills": kills, "up_exit": rc,
            "iterations_done": done, "iterations_asked": n, "restarts": text.count("wind: restarted the wind server"),
            "restarts_in_server_log": server_log.read_text(errors="replace").count("wind: restarted the wind server")
            if server_log.is_file() else 0,
            "kill_to_ready_s": back_s, "outage_messages": text.count("no replica answers"),
            "gave_up": "giving up" in text, "crashes": int(rc != 0), "checkpoint_loads": loads,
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


def _burst(c: WindClient, lay: Any, model: str, count: int, ids: int = 0) -> tuple[float, int]:
    """(seconds, errors) for ``count`` solves in windows of 64; ``ids`` > 0: each under one of that many client ids."""
    t0, errors = time.perf_counter(), 0
    for k in range(0, count, 64):
        reqs = [c.solve_request(lay, WindCondition(float(j % 360), 9.0), model) for j in range(k, min(k + 64, count))]
        for p in [c.submit(replace(r, client_id=f"id{j % ids}") if ids else r) for j, r in enumerate(reqs)]:
            try:
                p.result()
            except Exception:       # noqa: BLE001  busy / timeouts are counted, not raised: the load's own business
                errors += 1
    return time.perf_counter() - t0, errors


def _legit_under_load(server: ServerProcess, model: str, count: int, ids: int, most: int) -> dict[str, Any]:
    """A legitimate client's solve latency alone, then while another client sends ``count`` solves (under ``ids``
    client ids; 0: its own); at most ``most`` solves during the load."""
    (s1, legit), (s2, bad) = _client(server, timeout_s=30.0), _client(server, timeout_s=60.0)
    try:
        lay = random_layout(3)

        def lat(k: int) -> float:
            t = time.perf_counter()
            legit.solve(lay, WindCondition(float(k % 360), 7.0), model=model)
            return time.perf_counter() - t

        base = [lat(k) for k in range(20)]
        box: list[tuple[float, int]] = []
        th = threading.Thread(target=lambda: box.append(_burst(bad, lay, model, count, ids)), daemon=True)
        th.start()
        during: list[float] = []
        while th.is_alive() and len(during) < most:
            during.append(lat(len(during)))
        th.join(timeout=600)
        return {"flood_requests": count, "identities": max(1, ids), "flood_s": round(box[0][0], 1) if box else None,
                "flood_errors": box[0][1] if box else None, "legit_p50_before_s": float(np.percentile(base, 50)),
                "legit_p50_s": float(np.percentile(during, 50)) if during else None,
                "legit_p99_s": float(np.percentile(during, 99)) if during else None,
                "legit_max_s": max(during) if during else None, "legit_solves_during": len(during)}
    finally:
        for c, s in ((legit, s1), (bad, s2)):
            c.close()
            s.close()


def flood(cfg: ChaosConfig) -> dict[str, Any]:
    extra = ("--precision", "fp32") if cfg.flood_model == "surrogate" else ()
    server = ServerProcess(cfg.flood_model, shm=False, extra_args=extra)
    try:
        return _legit_under_load(server, cfg.flood_model, cfg.flood, 0, 400)
    finally:
        server.stop()


def capacity(cfg: ChaosConfig) -> dict[str, Any]:
    lay, res, model = random_layout(4), {"model": cfg.flood_model, "n": 128}, cfg.flood_model
    servers = [ServerProcess(model, shm=False)]
    try:
        for count in (1, 2):
            if count == 2:      # a second replica joins the first as a peer; clients find it by liveliness
                servers.append(ServerProcess(model, shm=False, extra_args=("--zenoh-connect", servers[0].endpoint)))
            s, c = _client(servers[0], timeout_s=60.0)
            try:
                c.wait_for_replicas(count, timeout_s=20.0)
                wall, err = _burst(c, lay, model, cfg.capacity_solves)
                res[f"solves_per_s_{count}_replicas"], res[f"errors_{count}_replicas"] = \
                    round(cfg.capacity_solves / wall, 1), err
            finally:
                c.close()
                s.close()
        servers.pop().stop()
        res["many_identities"] = _legit_under_load(servers[0], model, cfg.capacity_flood, cfg.capacity_identities, 8)
    finally:
        for sv in servers:
            sv.stop()
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.chaos", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer kills, a smaller payload and flood (~2 min)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "results" / "chaos.json"))
    ap.add_argument("--parts", default="wind_kills,trainer_kills,oversize,impostor,flood,capacity",
                    help="comma list of the parts to run")
    a = ap.parse_args(argv)
    cfg = ChaosConfig.quick_config(a.seed) if a.quick else ChaosConfig(seed=a.seed)
    parts = {"wind_kills": wind_kills, "trainer_kills": trainer_kills, "oversize": oversize, "impostor": impostor,
             "flood": flood, "capacity": capacity}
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
