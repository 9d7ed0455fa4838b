"""Sequential vs parallel (two-slot prefetch) wind transfer, measured over real zenoh (paper Sec. 3.2, Fig. 2).

``python -m benchmarks.transfer [--quick] [--model emulated|analytic|surrogate] [--sim emulated|real]``

The wind side runs in its own process (``python -m wind_server serve``), the simulator side in this one; they talk
over zenoh on loopback TCP (shared memory off, the path that crosses machines). For each row the same N
vectorised envs fly E epochs three ways, side by side: compute only (no wind at all: the floor), sequential
(Fig. 2a) and parallel (Fig. 2b). An epoch is one ``next_episodes(all envs)`` call plus the RL work of the epoch.

EMULATION (labelled in the output): until real parts are used, the wind model is ``--emulate-ms`` per batch on the
server and the RL epoch is a sleep (or ``--emulation busy``: one core spinning) on this side. The paper's numbers,
time-scaled by ``time_scale`` (default 1/25: 1 paper second = 40 ms): the model takes ~5 s per epoch; the paper says
the delay disappears once the RL epoch lasts at least as long as the model and reports 7 s -> 1 s of delay per
epoch. The main row therefore uses an RL epoch of 6 s (1.2 x the model, the paper's regime: model hideable);
a second row uses 2.5 s (0.5 x the model) to show what cannot be hidden (the parallel mode then waits
model - RL epoch), and a third 10 s (2 x). The transfer is never emulated: it is the real zenoh + msgpack path
(milliseconds, where the paper's Unity <-> Python exchange took the ~2 s that made its 7 s sequential delay).

Real parts: ``--model analytic|surrogate`` serves the real model (its batch time for N envs is measured first and
replaces the 5 s; the RL epoch stays ratio x that); ``--sim real`` steps sim_server.DistrictVecEnv instead of the
RL emulation (N envs, zero actions, wind_mode "none" so the boundaries coincide; its fields still travel).

Keys of results/transfer.json: sequential_epoch_s, parallel_epoch_s, compute_only_epoch_s, reduction_pct (epoch
time saved, % of sequential), delay_reduction_pct (the paper's metric: % of the per-epoch delay removed),
hidden_fraction (share of the wind latency the parallel mode hides = (seq - par) / (seq - compute only)),
parallel_vs_compute_pct, rtt_ms_p50 / rtt_ms_p99 (128 x 128 x 3 float32 field over TCP), payload_bytes, rtt (all
payloads with and without SHM), rows, settings.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from protocol.client import ClientConfig, WindClient
from protocol.codec import encode
from protocol.config import ZenohSessionConfig
from protocol.layout import INLET_SPEED_RANGE_MS, Layout, WindCondition, random_layout
from protocol.schemas import WindFieldReply
from protocol.transfer import PrefetchTransfer, SequentialTransfer, TransferConfig, WindTransfer
from wind_server.backends import emulate

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class BenchConfig:
    """Settings (saved into results/transfer.json). Times in paper seconds are scaled by ``time_scale``."""

    model: str = "emulated"              # emulated | analytic | surrogate (wind side)
    sim: str = "emulated"                # emulated | real (RL side)
    emulation: str = "sleep"             # sleep | busy: how the emulated compute spends its time
    time_scale: float = 1 / 25           # bench seconds per paper second
    model_s_paper: float = 5.0           # paper: ~5 s of model per epoch
    rl_over_model: tuple[float, ...] = (1.2, 0.5, 2.0)  # RL epoch / model time per row; the first is the main row
    num_envs: int = 4
    epochs: int = 12                     # measured epochs per mode (after one warm-up/priming epoch)
    rtt_calls: int = 300
    rtt_grids: tuple[tuple[str, int], ...] = (("1KB", 9), ("128x128x3 float32", 128), ("1MB", 296))
    seed: int = 0
    placement: str = "shared"            # shared: OS schedules both processes | pinned: sim on CPU 0, server on 1
    server_threads: int = 1              # the wind server's torch threads
    server_precision: str = "auto"       # the surrogate server's arithmetic (auto: bf16 on AMX CPUs)
    epoch_model_ms: float | None = None  # size the RL epoch from this model time instead of the measured one


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``python -m wind_server serve ...`` on a free loopback TCP port; stopped with SIGTERM."""

    def __init__(self, model: str, shm: bool, emulate_ms: float | None = None, emulation: str = "sleep",
                 extra_args: tuple[str, ...] = (), cpus: set[int] | None = None) -> None:
        self.port = _free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        from trainer.wind_process import WindServerProcess, WindServerSpec

        emulate = ("--emulate-ms", f"{emulate_ms:.3f}", "--emulate-mode", emulation) if emulate_ms is not None else ()
        spec = WindServerSpec(model=model, listen=self.endpoint, replica_id=f"bench-{self.port}",
                              extra_args=("--shm" if shm else "--no-shm", *emulate, *extra_args))
        self.cmd = WindServerProcess(spec).command()     # the one home of the server's start command
        self.shm = shm
        pin = (lambda: os.sched_setaffinity(0, cpus)) if cpus else None
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     preexec_fn=pin)
        assert self.proc.stdout is not None and self.proc.stderr is not None   # both are PIPEs
        line = self.proc.stdout.readline()
        if not line.startswith('{"event": "ready"'):
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
            err = self.proc.stderr.read()
            raise SystemExit(f"wind server did not start ({' '.join(self.cmd)}): {line.strip()} {err.strip()}")

    def client_cfg(self) -> ZenohSessionConfig:
        return ZenohSessionConfig(mode="peer", connect=(self.endpoint,), shared_memory=self.shm)

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise RuntimeError(f"wind server pid {self.proc.pid} ignored SIGTERM for 10 s") from None


def _draw_fn(seed: int) -> Callable[[int], tuple[Layout, WindCondition]]:
    rng = np.random.default_rng(seed)
    layouts = [random_layout(seed + i) for i in range(4)]
    return lambda env: (layouts[int(rng.integers(len(layouts)))],
                        WindCondition(float(rng.uniform(0, 360)), float(rng.uniform(*INLET_SPEED_RANGE_MS))))


class RLSide:
    """The RL work of one epoch, EMULATED: sleep (or busy-spin) ``epoch_s``."""

    def __init__(self, cfg: BenchConfig, epoch_s: float) -> None:
        self.epoch_s, self.mode, self.note = epoch_s, cfg.emulation, f"EMULATED RL epoch ({cfg.emulation})"

    def run_epoch(self) -> None:
        emulate(1e3 * self.epoch_s, self.mode)


def _real_sim_row(cfg: BenchConfig, client: WindClient, wire_model: str, model_ms: float, ratio: float) -> dict:
    """REAL simulator: sim_server.DistrictVecEnv with N envs flying zero actions in task wind_mode "none" (the
    fields are still requested and transferred for every episode, the sim just does not apply them), so every env
    times out at the same step and the epoch boundaries coincide, as in the paper's epoch; the episode length is set so that stepping one episode takes
    ``ratio`` x the model time. compute only = local UniformWind (no server); sequential / parallel = ProtocolWind."""
    import torch

    from sim_server.config import SimConfig, TaskConfig
    from sim_server.vec_env import DistrictVecEnv
    from sim_server.wind import ProtocolWind, UniformWind

    def make(wind, steps: int) -> DistrictVecEnv:
        task = TaskConfig(wind_mode="none", max_episode_s=steps * SimConfig().dt_control_s)  # boundaries coincide
        return DistrictVecEnv(SimConfig(num_envs=cfg.num_envs, seed=cfg.seed, n_layouts=8, task=task), wind=wind)

    probe = make(UniformWind(), 1000)
    act = torch.zeros(cfg.num_envs, 3)
    for _ in range(5):
        probe.step(act)
    t0 = time.perf_counter()
    for _ in range(20):
        probe.step(act)
    step_s = (time.perf_counter() - t0) / 20
    probe.close()
    steps = max(2, int(np.ceil(ratio * model_ms / 1e3 / step_s)))
    res: dict[str, dict[str, Any]] = {}
    for kind in ("compute_only", "sequential", "parallel"):
        wind = UniformWind() if kind == "compute_only" else ProtocolWind(
            client, TransferConfig(model=wire_model, timeout_s=60.0), prefetch=(kind == "parallel"))
        env = make(wind, steps)
        try:
            for _ in range(steps):  # warm-up episode (and, in parallel mode, priming)
                env.step(act)
            w0, t0 = env.wind_wait_s, time.perf_counter()
            for _ in range(steps * cfg.epochs):
                env.step(act)
            res[kind] = {"mode": kind, "epoch_s": (time.perf_counter() - t0) / cfg.epochs,
                         "wait_s_mean": (env.wind_wait_s - w0) / cfg.epochs}
        finally:
            env.close()
    comp, seq, par = (res[k]["epoch_s"] for k in ("compute_only", "sequential", "parallel"))
    return {"rl_over_model": ratio, "model_ms": model_ms, "rl_epoch_s": steps * step_s,
            "compute_only_epoch_s": comp, "sequential_epoch_s": seq, "parallel_epoch_s": par,
            "hidden_fraction": (seq - par) / (seq - comp),
            "hidden_fraction_from_waits": 1 - res["parallel"]["wait_s_mean"] / res["sequential"]["wait_s_mean"],
            "rl_note": f"REAL sim_server.DistrictVecEnv: {cfg.num_envs} envs, {steps} steps per episode "
                       f"({1e3 * step_s:.2f} ms per step)", "modes": res}


def _run_mode(kind: str, client: WindClient, cfg: BenchConfig, rl: RLSide, model: str) -> dict:
    draw = _draw_fn(cfg.seed)
    ids = list(range(cfg.num_envs))
    tcfg = TransferConfig(model=model, timeout_s=60.0)
    t: WindTransfer | None = None
    if kind == "sequential":
        t = SequentialTransfer(client, cfg.num_envs, draw, tcfg)
    elif kind == "parallel":
        t = PrefetchTransfer(client, cfg.num_envs, draw, tcfg)
    epochs: list[float] = []
    waits: list[float] = []
    for e in range(cfg.epochs + 1):
        t0 = time.perf_counter()
        w0 = t.wait_s_total if t else 0.0
        if t is None:
            for i in ids:
                draw(i)
        else:
            t.next_episodes(ids)
        wait = (t.wait_s_total - w0) if t else 0.0
        rl.run_epoch()
        if e > 0:  # epoch 0 is the warm-up (and, in parallel mode, the priming solve)
            epochs.append(time.perf_counter() - t0)
            waits.append(wait)
    return {"mode": kind, "epoch_s": float(np.mean(epochs)), "epoch_s_p95": float(np.percentile(epochs, 95)),
            "wait_s_mean": float(np.mean(waits)), "stats": dict(t.stats) if t else {}}


def placement_cpus(placement: str) -> tuple[set[int] | None, set[int] | None]:
    """(this process's CPUs, the server's CPUs) of a placement; None = leave it to the OS."""
    if placement == "shared":
        return None, None
    if placement != "pinned":
        raise ValueError(f"placement must be 'shared' or 'pinned', got {placement!r}")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise ValueError("placement 'pinned' needs 2 CPUs (one for the sim, one for the wind server)")
    return {cpus[0]}, {cpus[1]}


def epoch_rows(cfg: BenchConfig) -> tuple[list[dict], str, float]:
    """The compute-only / sequential / parallel rows (one per ``rl_over_model`` ratio), the model note and the
    model's ms per batch. ``cfg.placement`` 'pinned' runs this process on one CPU and the server on another."""
    model_ms = 1e3 * cfg.model_s_paper * cfg.time_scale
    emulated = cfg.model == "emulated"
    mine, theirs = placement_cpus(cfg.placement)
    before = os.sched_getaffinity(0)
    extra: tuple[str, ...] = ("--threads", str(cfg.server_threads))
    if cfg.model == "surrogate":
        extra += ("--precision", cfg.server_precision)
    srv = ServerProcess("uniform" if emulated else cfg.model, shm=False,
                        emulate_ms=model_ms if emulated else None, emulation=cfg.emulation, extra_args=extra,
                        cpus=theirs)
    if mine:
        os.sched_setaffinity(0, mine)
    wire_model = "emulated" if emulated else cfg.model
    rows: list[dict] = []
    try:
        with srv.client_cfg().open() as session:
            client = WindClient(session, ClientConfig(timeout_s=60.0))
            try:
                client.wait_for_replicas(1, 10.0)
                if not emulated:  # calibrate: the real model's time for one batch of num_envs cases
                    draw = _draw_fn(cfg.seed + 99)
                    items = [draw(i) for i in range(cfg.num_envs)]
                    client.solve_many(items, model=wire_model)
                    ts = []
                    for _ in range(3):
                        t0 = time.perf_counter()
                        client.solve_many(items, model=wire_model)
                        ts.append(time.perf_counter() - t0)
                    model_ms = 1e3 * float(np.median(ts))
                sizing_ms = cfg.epoch_model_ms if cfg.epoch_model_ms is not None else model_ms
                for ratio in cfg.rl_over_model:
                    if cfg.sim == "real":
                        row = _real_sim_row(cfg, client, wire_model, sizing_ms, ratio)
                        row["model_ms_measured"] = model_ms
                        rows.append(row)
                        continue
                    rl = RLSide(cfg, ratio * model_ms / 1e3)
                    res = {k: _run_mode(k, client, cfg, rl, wire_model)
                           for k in ("compute_only", "sequential", "parallel")}
                    comp, seq, par = (res[k]["epoch_s"] for k in ("compute_only", "sequential", "parallel"))
                    rows.append({"rl_over_model": ratio, "model_ms": model_ms, "rl_epoch_s": rl.epoch_s,
                                 "compute_only_epoch_s": comp, "sequential_epoch_s": seq, "parallel_epoch_s": par,
                                 "hidden_fraction": (seq - par) / (seq - comp), "rl_note": rl.note,
                                 "hidden_fraction_from_waits": 1 - res["parallel"]["wait_s_mean"]
                                 / res["sequential"]["wait_s_mean"],
                                 "modes": res})
            finally:
                client.close()
    finally:
        rc = srv.stop()
        os.sched_setaffinity(0, before)
    if rc != 0:
        raise RuntimeError(f"wind server exited {rc} on SIGTERM (expected 0)")
    return rows, ("EMULATED model: %.1f ms per batch (%s)" % (model_ms, cfg.emulation) if emulated
                  else f"real model {cfg.model}: {model_ms:.1f} ms per batch of {cfg.num_envs} (measured)"), model_ms


def _rtt(cfg: BenchConfig) -> list[dict]:
    out = []
    lay, wind = random_layout(cfg.seed), WindCondition(30.0, 9.0)
    for shm in (False, True):
        srv = ServerProcess("uniform", shm=shm)
        try:
            with srv.client_cfg().open() as session:
                client = WindClient(session, ClientConfig(timeout_s=10.0))
                try:
                    client.wait_for_replicas(1, 10.0)
                    for label, n in cfg.rtt_grids:
                        req = client.solve_request(lay, wind, "uniform", include_p=True, n=n)
                        rep = client.submit(req).result()
                        assert isinstance(rep, WindFieldReply)
                        nbytes = len(encode(rep))
                        ts, cms = [], []
                        for _ in range(20):  # warm-up
                            client.submit(client.solve_request(lay, wind, "uniform", include_p=True, n=n)).result()
                        for _ in range(cfg.rtt_calls):
                            r = client.solve_request(lay, wind, "uniform", include_p=True, n=n)
                            t0 = time.perf_counter()
                            rep = client.submit(r).result()
                            assert isinstance(rep, WindFieldReply)   # a SolveRequest is answered with a field
                            rep.to_field(wind)
                            ts.append(1e3 * (time.perf_counter() - t0))
                            cms.append(rep.compute_ms)
                        out.append({"payload": label, "grid_n": n, "reply_bytes": nbytes,
                                    "request_bytes": len(encode(req)), "shm": shm,
                                    "rtt_ms_p50": float(np.percentile(ts, 50)),
                                    "rtt_ms_p99": float(np.percentile(ts, 99)),
                                    "server_compute_ms_p50": float(np.median(cms))})
                finally:
                    client.close()
        finally:
            srv.stop()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.transfer", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer epochs and calls (< 1 min)")
    ap.add_argument("--model", choices=("emulated", "analytic", "surrogate"), default="emulated")
    ap.add_argument("--sim", choices=("emulated", "real"), default="emulated")
    ap.add_argument("--emulation", choices=("sleep", "busy"), default="sleep")
    ap.add_argument("--time-scale", type=float, default=BenchConfig.time_scale)
    ap.add_argument("--num-envs", type=int, default=BenchConfig.num_envs)
    ap.add_argument("--placement", choices=("shared", "pinned"), default=BenchConfig.placement,
                    help="pinned: this process (the sim) on one CPU, the wind server on another")
    ap.add_argument("--server-precision", choices=("auto", "fp32", "bf16"), default=BenchConfig.server_precision)
    ap.add_argument("--out", default=str(ROOT / "results" / "transfer.json"))
    a = ap.parse_args(argv)
    cfg = BenchConfig(model=a.model, sim=a.sim, emulation=a.emulation, time_scale=a.time_scale,
                      placement=a.placement, server_precision=a.server_precision,
                      num_envs=a.num_envs, epochs=5 if a.quick else BenchConfig.epochs,
                      rtt_calls=100 if a.quick else BenchConfig.rtt_calls)
    t_start = time.perf_counter()
    rows, model_note, model_ms = epoch_rows(cfg)
    rtt = _rtt(cfg)
    main_row = rows[0]
    seq, par, comp = main_row["sequential_epoch_s"], main_row["parallel_epoch_s"], main_row["compute_only_epoch_s"]
    field_tcp = next(r for r in rtt if r["grid_n"] == 128 and not r["shm"])
    res = {
        "sequential_epoch_s": seq, "parallel_epoch_s": par, "compute_only_epoch_s": comp,
        "reduction_pct": 100 * (seq - par) / seq,
        "delay_reduction_pct": 100 * ((seq - comp) - (par - comp)) / (seq - comp),
        "hidden_fraction": main_row["hidden_fraction"],
        "parallel_vs_compute_pct": 100 * (par - comp) / comp,
        "rtt_ms_p50": field_tcp["rtt_ms_p50"], "rtt_ms_p99": field_tcp["rtt_ms_p99"],
        "payload_bytes": field_tcp["reply_bytes"],
        "model_note": model_note, "rl_note": main_row["rl_note"],
        "acceptance": {"hidden_fraction>=0.95": main_row["hidden_fraction"] >= 0.95,
                       "parallel_within_5pct_of_compute_only": abs(par - comp) / comp <= 0.05,
                       "rtt_ms_p50<=2": field_tcp["rtt_ms_p50"] <= 2.0},
        "rows": rows, "rtt": rtt,
        "settings": {**dataclasses.asdict(cfg), "quick": a.quick, "transport": "zenoh peer, loopback TCP, SHM off "
                     "for the epoch rows", "python": sys.version.split()[0], "cpu_count": os.cpu_count(),
                     "wall_s": None},
    }
    res["settings"]["wall_s"] = time.perf_counter() - t_start
    print(f"\n{model_note}; {main_row['rl_note']}; {cfg.num_envs} envs, {cfg.epochs} epochs per mode; "
          f"time scale {cfg.time_scale:g} s per paper s")
    print(f"{'RL/model':>8} {'RL epoch s':>10} {'compute s':>10} {'sequential s':>12} {'parallel s':>10} "
          f"{'hidden':>7} {'seq wait s':>10} {'par wait s':>10} {'hidden(waits)':>13}")
    for r in rows:
        print(f"{r['rl_over_model']:>8.2f} {r['rl_epoch_s']:>10.4f} {r['compute_only_epoch_s']:>10.4f} "
              f"{r['sequential_epoch_s']:>12.4f} {r['parallel_epoch_s']:>10.4f} {r['hidden_fraction']:>7.3f} "
              f"{r['modes']['sequential']['wait_s_mean']:>10.4f} {r['modes']['parallel']['wait_s_mean']:>10.4f} "
              f"{r['hidden_fraction_from_waits']:>13.3f}")
    print(f"\n{'payload':>18} {'reply B':>9} {'SHM':>4} {'p50 ms':>7} {'p99 ms':>7} {'srv ms':>7}")
    for r in rtt:
        print(f"{r['payload']:>18} {r['reply_bytes']:>9} {'on' if r['shm'] else 'off':>4} {r['rtt_ms_p50']:>7.3f} "
              f"{r['rtt_ms_p99']:>7.3f} {r['server_compute_ms_p50']:>7.3f}")
    print(f"\nreduction {res['reduction_pct']:.1f} % of the epoch, delay reduction {res['delay_reduction_pct']:.1f} %, "
          f"hidden_fraction {res['hidden_fraction']:.3f}, parallel vs compute-only {res['parallel_vs_compute_pct']:+.2f} %"
          f", field RTT over TCP p50 {res['rtt_ms_p50']:.3f} ms p99 {res['rtt_ms_p99']:.3f} ms")
    print("acceptance:", json.dumps(res["acceptance"]))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
