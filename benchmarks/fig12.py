"""The paper's Fig. 12, measured: which training wind (analytic model or surrogate) trains the better pilot for
real (OpenFOAM) wind.

    python -m benchmarks.fig12 [--phase1 runs/fig12/phase1/latest.pt] [--iterations 600] [--schedule 150,150]
                               [--episodes 10] [--quick] [--out results/fig12.json]
    python -m benchmarks.fig12 --shipped     # no training: fly the committed pilots (checkpoints/fig12), ~8 min

1. Two training runs continue the SAME phase-1 checkpoint (make one: ``python -m trainer.train --run-dir
   runs/fig12/phase1 --stop-at-phase 2``) through phases 2-4 with PPO (the paper's algorithm, from the
   checkpoint's policy), the same seed and the same sample budget, on a fixed phase schedule (phase 2 and 3 last
   ``--schedule`` iterations each, phase 4 the rest) so that both are in the same phase at every iteration; one
   with ``--wind-model analytic``, one with ``--wind-model surrogate``. They run side by side, one core each, each
   with its own wind server. Resumable: a finished run is kept, an interrupted one is resumed.
2. Their learning curves (mean reward and success per iteration) in ``results/fig12.png``.
3. Each resulting pilot, and the phase-1 checkpoint itself, flown in the OpenFOAM truth by the validation
   benchmark's engine (test-split layouts at 3 / 10.5 / 18 m/s and the four Manhattan cases, identical seeds and
   start/target pairs): ``success_cfd`` per pilot and the paired difference surrogate-trained minus
   analytic-trained with a 95 % bootstrap interval over layouts.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.flight import FlightCase, cfd_field, fly_cases, json_safe, paired_gap, rates

ROOT = Path(__file__).resolve().parents[1]
WIND_MODELS = ("analytic", "surrogate")


@dataclass(frozen=True)
class Fig12Config:
    phase1: str = "runs/fig12/phase1/latest.pt"
    runs_dir: str = "runs/fig12"
    iterations: int = 600              # phases 2-4, per run
    schedule: tuple[int, ...] = (150, 150)   # iterations of phase 2 and phase 3; phase 4 gets the rest
    seed: int = 1
    episodes: int = 10                 # per (test case, speed) in the OpenFOAM flights
    manhattan_episodes: int = 25
    quick: bool = False
    shipped: bool = False              # fly the committed pilots (checkpoints/fig12) instead of training


def _meta(run_dir: Path) -> dict[str, Any] | None:
    p = run_dir / "latest.json"
    return json.loads(p.read_text()) if p.is_file() else None


def train_commands(cfg: Fig12Config) -> dict[str, list[str]]:
    """The trainer command of each run (resume where a run was interrupted; None when finished)."""
    ck = ROOT / cfg.phase1 if not Path(cfg.phase1).is_absolute() else Path(cfg.phase1)
    base = _meta(ck.parent) if ck.with_suffix(".json").is_file() else None
    if base is None:
        raise FileNotFoundError(f"fig12: no phase-1 checkpoint at {ck}; make one: python -m trainer.train --run-dir "
                                f"{ck.parent} --stop-at-phase 2")
    start_it = int(base["iteration"])
    if int(base["curriculum"]["phase"]) != 2:
        raise ValueError(f"fig12: {ck} is in phase {base['curriculum']['phase']}, expected the start of phase 2 "
                         "(train it with --stop-at-phase 2)")
    cmds = {}
    for k, model in enumerate(WIND_MODELS):
        run = ROOT / cfg.runs_dir / model
        meta = _meta(run)
        done = int(meta["iteration"]) - start_it if meta else 0
        left = cfg.iterations - done
        if left <= 0:
            continue
        src = ["--resume", "--run-dir", str(run)] if meta else ["--resume-from", str(ck), "--run-dir", str(run)]
        cmds[model] = [sys.executable, "-m", "trainer.train", *src, "--wind-model", model, "--iterations", str(left),
                       "--imitation-iterations", str(start_it), "--seed", str(cfg.seed),
                       "--phase-iterations", f"1,{cfg.schedule[0]},{cfg.schedule[1]}",
                       "--wind-endpoint", f"tcp/127.0.0.1:{7461 + k}", "--no-progress"]
    return cmds


def train_both(cfg: Fig12Config) -> float:
    """Run the missing training, side by side (one CPU each when there are two). Returns wall seconds."""
    cmds = train_commands(cfg)
    cpus = sorted(os.sched_getaffinity(0))
    t0 = time.monotonic()
    procs = []
    for k, (model, cmd) in enumerate(cmds.items()):
        (ROOT / cfg.runs_dir).mkdir(parents=True, exist_ok=True)
        log = (ROOT / cfg.runs_dir / f"{model}.log").open("a")
        pin = {cpus[k % len(cpus)]}
        procs.append((model, subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                              preexec_fn=functools.partial(os.sched_setaffinity, 0, pin)), log))
        print(f"fig12: training {model} on CPU {sorted(pin)}: {' '.join(cmd[2:])}")
    for model, p, log in procs:
        rc = p.wait()
        log.close()
        wall_f = ROOT / cfg.runs_dir / model / "fig12_wall.json"
        prev = json.loads(wall_f.read_text())["wall_s"] if wall_f.is_file() else 0.0
        wall_f.write_text(json.dumps({"wall_s": prev + time.monotonic() - t0}))
        if rc != 0:
            raise RuntimeError(f"fig12: training {model} exited {rc}; see {ROOT / cfg.runs_dir / (model + '.log')}")
    return time.monotonic() - t0


SHIPPED = ROOT / "checkpoints" / "fig12"
"""The three pilots of the measured Fig. 12 (actor weights + config + training logs), for ``--shipped``."""


def pilot_paths(cfg: Fig12Config) -> dict[str, Path]:
    if cfg.shipped:
        return {"phase1_start": SHIPPED / "phase1.pt", **{f"{m}_trained": SHIPPED / f"{m}.pt" for m in WIND_MODELS}}
    return {"phase1_start": ROOT / cfg.phase1,
            **{f"{m}_trained": ROOT / cfg.runs_dir / m / "latest.pt" for m in WIND_MODELS}}


def curves(cfg: Fig12Config) -> dict[str, list[dict[str, Any]]]:
    out = {}
    for model in WIND_MODELS:
        p = SHIPPED / f"{model}_train_log.jsonl" if cfg.shipped else ROOT / cfg.runs_dir / model / "metrics.jsonl"
        out[model] = [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.is_file() else []
    return out


def fly_in_cfd(cfg: Fig12Config) -> dict[str, Any]:
    """Every pilot (phase-1 start, analytic-trained, surrogate-trained) over the same OpenFOAM cases."""
    from benchmarks.validation import ValidationConfig, manhattan_cases, test_cases
    vcfg = ValidationConfig(quick=cfg.quick, speeds_ms=(10.5,) if cfg.quick else ValidationConfig.speeds_ms)
    items = [(FlightCase(f"{c.name}@{s:g}", c.name, lay, c.wind.angle_deg, s), c)
             for c, lay in test_cases(vcfg) for s in vcfg.speeds_ms]
    items += [(FlightCase(f"manhattan_{c.name}", "manhattan", lay, c.wind.angle_deg, c.wind.speed_ms), c)
              for c, lay in manhattan_cases(vcfg)]
    fields = [cfd_field(fc, c) for fc, c in items]
    cases = [fc for fc, _ in items]
    pilots = pilot_paths(cfg)
    res = {}
    for name, ck in pilots.items():
        r = fly_cases("policy", cases, fields, cfg.episodes, vcfg.seed, str(ck), desc=f"{name} in OpenFOAM")
        res[name] = r
    ref = res["phase1_start"]
    for name, r in res.items():
        if not np.array_equal(r.starts_m, ref.starts_m):
            raise RuntimeError(f"fig12: start points of {name} differ; the flights would not be paired")
    out: dict[str, Any] = {}
    for name, r in res.items():
        test = [x for x in r.records if x["group"] != "manhattan"]
        man = [x for x in r.records if x["group"] == "manhattan"]
        out[name] = {"success_cfd": rates(test)["success_rate"], "collision_cfd": rates(test)["collision_rate"],
                     "timeout_cfd": rates(test)["timeout_rate"],
                     "manhattan_success_cfd": rates(man)["success_rate"],
                     "manhattan_collision_cfd": rates(man)["collision_rate"],
                     "by_speed": {f"{s:g}": rates([x for x in test if x["case_speed_ms"] == s])["success_rate"]
                                  for s in vcfg.speeds_ms}}

    point, lo, hi = paired_gap(res["surrogate_trained"].records, res["analytic_trained"].records, "success",
                               2000, cfg.seed, skip_groups=("manhattan",))
    out["surrogate_minus_analytic_success_cfd"] = point
    out["surrogate_minus_analytic_success_cfd_ci95"] = [lo, hi]
    out["episodes_per_pilot"] = len(ref.records)
    return out


def _wall(cfg: Fig12Config, model: str) -> float | None:
    """Wall seconds of the run's training over every invocation (side by side with the other run)."""
    f = (SHIPPED / f"{model}_wall.json") if cfg.shipped else ROOT / cfg.runs_dir / model / "fig12_wall.json"
    return float(json.loads(f.read_text())["wall_s"]) if f.is_file() else None


def _mean_reward(rows: list[dict[str, Any]]) -> float | None:
    v = [r["mean_reward"] for r in rows if isinstance(r.get("mean_reward"), float) and r["mean_reward"] == r["mean_reward"]]
    return float(np.mean(v)) if v else None


def _samples(cfg: Fig12Config, model: str, iterations: int) -> int | None:
    p = (SHIPPED / f"{model}.json") if cfg.shipped else ROOT / cfg.runs_dir / model / "latest.json"
    meta = json.loads(p.read_text()) if p.is_file() else None
    if meta is None:
        return None
    tc = meta["train_config"]
    return iterations * int(tc["num_envs"]) * int(tc["num_steps_per_env"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.fig12", description=__doc__.split("\n")[0])
    ap.add_argument("--phase1", default=Fig12Config.phase1)
    ap.add_argument("--runs-dir", default=Fig12Config.runs_dir)
    ap.add_argument("--iterations", type=int, default=None, help="phase 2-4 iterations per run (default 600)")
    ap.add_argument("--schedule", default=None, help="N2,N3: iterations of phases 2 and 3 (default 150,150)")
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="3 + 1 + 1 iterations, one test layout, 2 episodes")
    ap.add_argument("--shipped", action="store_true",
                    help="no training: fly the committed pilots of checkpoints/fig12 (and plot their logs)")
    ap.add_argument("--out", default=str(ROOT / "results" / "fig12.json"))
    a = ap.parse_args(argv)
    sched = tuple(int(v) for v in a.schedule.split(",")) if a.schedule else ((1, 1) if a.quick else
                                                                           Fig12Config.schedule)
    cfg = Fig12Config(phase1=a.phase1, runs_dir=a.runs_dir,
                      iterations=a.iterations or (3 if a.quick else Fig12Config.iterations), schedule=sched,
                      episodes=a.episodes or (2 if a.quick else Fig12Config.episodes), quick=a.quick,
                      shipped=a.shipped)
    try:
        train_s = 0.0 if cfg.shipped else train_both(cfg)
        flights = fly_in_cfd(cfg)
    except (FileNotFoundError, RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from benchmarks.fig12_plot import fig12_figure

    cur = curves(cfg)
    out = {**{f"{k}_success_cfd": v["success_cfd"] for k, v in flights.items() if isinstance(v, dict)},
           "flights": flights, "training_wall_s_this_invocation": train_s,
           "training_wall_s": {m: _wall(cfg, m) for m in WIND_MODELS},
           "training": {m: {"iterations": len(rows), "samples": _samples(cfg, m, len(rows)),
                            "compute_s": float(sum(r["collect_s"] + r["learn_s"] for r in rows)),
                            "final_phase": rows[-1]["phase"] if rows else None,
                            "mean_reward_last50": _mean_reward(rows[-50:])} for m, rows in cur.items()},
           "config": asdict(cfg), "command": "python -m benchmarks.fig12"}
    p = Path(a.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(json_safe(out), indent=1))
    fig12_figure(p.with_suffix(".png"), cur, flights)
    print(f"{'pilot':<22}{'success in OpenFOAM':>21}{'Manhattan':>11}")
    for k, v in flights.items():
        if isinstance(v, dict):
            print(f"{k:<22}{v['success_cfd']:>21.3f}{v['manhattan_success_cfd']:>11.3f}")
    ci = flights["surrogate_minus_analytic_success_cfd_ci95"]
    print(f"surrogate-trained minus analytic-trained: {flights['surrogate_minus_analytic_success_cfd']:+.3f} "
          f"[{ci[0]:+.3f}, {ci[1]:+.3f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
