"""Training throughput end to end (rollout + PPO update), samples per second, with 64 and 256 envs.

    python -m benchmarks.train_speed [--quick] [--rounds 2]   (run it under: flock /tmp/windsar-heavy.lock ...)

For each env count: the real sim (``DistrictVecEnv``, oracle perception, phase-1 task: no wind server in the
loop, so the figure is the trainer's own cost) and the real training loop (``CurriculumRunner.train``: rollout
of ``num_steps_per_env`` steps, returns, ``PPO.update``, logging), the paper network, 64 steps per env. Variants,
measured side by side in the same run, interleaved round by round (this host's speed drifts by +-20 % over
minutes, so a ratio is only fair within a round):

* ``reference``: the shipped recipe (4 epochs x 4 mini-batches, sequential): the 2.0 k / 2.8 k measured in
  v0.4 that the 3x target is measured against;
* ``overlap``: the same with the update on a second thread during the next rollout (trainer/overlap.py);
* ``epochs_2``: 2 epochs, sequential;  ``overlap_epochs_2``: both;
* ``builtin``: rsl-rl's builtin ``RNNModel`` (LSTM + MLP, same sizes) at the reference settings.

Timing: one warm-up iteration, then ``iterations`` timed ones; the rate is taken between the ends of the first
and the last timed iteration (a steady state: it leaves out the join of the last overlapped update, which a long
run pays once). ``samples_per_s_{n}`` is the variant that ``TrainConfig()``'s defaults select; ``speedup_{n}``
is that over ``reference`` (median over rounds of the per-round ratio). Writes ``results/train_speed.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from trainer.config import ImitationConfig, TrainConfig, save_json_atomic
from trainer.curriculum import task_for_phase
from trainer.envs import make_env, make_sim_config
from trainer.runner import CurriculumRunner


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    env_counts: tuple[int, ...] = (64, 256)
    iterations: int = 4
    num_steps_per_env: int = 64
    seed: int = 0
    torch_threads: int = 1
    rounds: int = 2


# name -> (PPO epochs, overlapped update, rsl-rl builtin model)
VARIANTS: dict[str, tuple[int, bool, bool]] = {
    "reference": (4, False, False),
    "overlap": (4, True, False),
    "epochs_2": (2, False, False),
    "overlap_epochs_2": (2, True, False),
    "builtin": (4, False, True),
}


def default_variant() -> str:
    """The variant that ``TrainConfig()``'s defaults select."""
    d = TrainConfig()
    for name, (epochs, overlap, builtin) in VARIANTS.items():
        if not builtin and epochs == d.ppo.num_learning_epochs and overlap == d.overlap_update:
            return name
    raise RuntimeError(f"no benchmark variant matches TrainConfig() (epochs {d.ppo.num_learning_epochs}, overlap "
                       f"{d.overlap_update}); add one to VARIANTS")


def _builtin_cfg(cfg: TrainConfig) -> dict[str, Any]:
    rsl = cfg.to_rsl()
    for key in ("actor", "critic"):
        m = rsl[key]
        m["class_name"] = "RNNModel"
        for k in ("box_start", "conv_channels", "box_features", "edge_features"):   # the paper net's own keys
            m.pop(k, None)
    return rsl


def measure(n_envs: int, bc: BenchConfig, variant: str = "reference") -> dict[str, float]:
    """samples/s (steady state), wall of the timed iterations and the rollout share of one variant."""
    epochs, overlap, builtin = VARIANTS[variant]
    base = TrainConfig()
    cfg = TrainConfig(num_envs=n_envs, num_steps_per_env=bc.num_steps_per_env, seed=bc.seed, save_every=10**9,
                      imitation=ImitationConfig(iterations=0),      # PPO iterations (DAgger's are timed in TRAINING.md)
                      ppo=dataclasses.replace(base.ppo, num_learning_epochs=epochs), overlap_update=overlap)
    task = task_for_phase(1, 0, cfg.curriculum)
    env = make_env(make_sim_config(n_envs, bc.seed, task, wind_source="none"), shield=cfg.shield)   # as train.py
    stamps: list[float] = []
    collect: list[float] = []
    learn: list[float] = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            runner = CurriculumRunner(env, cfg, tmp)
            if builtin:  # rebuild the algorithm with the builtin model, same PPO settings
                from rsl_rl.algorithms import PPO
                rsl = _builtin_cfg(cfg)
                rsl["multi_gpu"] = None
                runner.cfg = rsl
                runner.alg = PPO.construct_algorithm(env.get_observations(), env, rsl, "cpu")
            runner.train(1, progress=False)  # warm-up

            def stamp() -> bool:
                stamps.append(time.perf_counter())
                collect.append(runner.last_metrics["collect_s"])
                learn.append(runner.last_metrics["learn_s"])
                return False

            runner.train(bc.iterations, progress=False, should_stop=stamp)
    finally:
        env.close()
    timed = max(len(stamps) - 1, 1)
    wall = stamps[-1] - stamps[0] if len(stamps) > 1 else float("nan")
    c, lrn = sum(collect[1:]), sum(learn[1:])
    return {"samples_per_s": n_envs * bc.num_steps_per_env * timed / wall, "wall_s": wall,
            "rollout_frac": c / max(c + lrn, 1e-9)}


def figures(table: dict[str, dict[str, dict[str, Any]]], default: str) -> dict[str, Any]:
    """The named figures from the per-env-count table of variants: the default's rate and speed-up over the
    reference, the reference's and the builtin model's rates, and the fastest variant of the paper net."""
    res: dict[str, Any] = {"default_variant": default}
    for key, row in table.items():
        n = int(key)
        res[f"samples_per_s_{n}"] = row[default]["samples_per_s"]
        res[f"speedup_{n}"] = row[default]["vs_reference"]
        res[f"reference_samples_per_s_{n}"] = row["reference"]["samples_per_s"]
        res[f"rollout_frac_{n}"] = row[default]["rollout_frac"]
        if "builtin" in row:
            res[f"baseline_samples_per_s_{n}"] = row["builtin"]["samples_per_s"]
        ours = {v: m for v, m in row.items() if not VARIANTS[v][2]}
        best = max(ours, key=lambda v: ours[v]["vs_reference"])
        res[f"fastest_variant_{n}"] = best
        res[f"fastest_samples_per_s_{n}"] = ours[best]["samples_per_s"]
        res[f"fastest_speedup_{n}"] = ours[best]["vs_reference"]
    res["samples_per_s"] = res[f"samples_per_s_{min(int(k) for k in table)}"]
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 timed iterations of 16 steps per env, 1 round (~2 min)")
    ap.add_argument("--rounds", type=int, default=None, help="interleaved rounds of every variant (default 2)")
    ap.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--out", default="results/train_speed.json")
    args = ap.parse_args(argv)
    bc = BenchConfig(iterations=3, num_steps_per_env=16, rounds=1) if args.quick else BenchConfig()
    if args.rounds is not None:
        if args.rounds < 1:
            raise SystemExit(f"error: --rounds must be >= 1, got {args.rounds}")
        bc = dataclasses.replace(bc, rounds=args.rounds)
    default = default_variant()
    variants = list(dict.fromkeys(["reference", default, *args.variants]))
    torch.set_num_threads(bc.torch_threads)
    torch.manual_seed(bc.seed)
    runs: dict[int, dict[str, list[dict[str, float]]]] = {n: {v: [] for v in variants} for n in bc.env_counts}
    for r in range(bc.rounds):
        for n in bc.env_counts:
            for v in variants:
                runs[n][v].append(measure(n, bc, v))
                print(f"round {r + 1}/{bc.rounds} envs {n:>3} {v:<17} {runs[n][v][-1]['samples_per_s']:>7.0f} "
                      "samples/s", flush=True)
    table: dict[str, Any] = {}
    for n in bc.env_counts:
        ref = runs[n]["reference"]
        row = {}
        for v in variants:
            rates = [m["samples_per_s"] for m in runs[n][v]]
            ratio = statistics.median(m["samples_per_s"] / q["samples_per_s"] for m, q in zip(runs[n][v], ref))
            row[v] = {"samples_per_s": statistics.median(rates), "samples_per_s_rounds": rates,
                      "vs_reference": ratio,
                      "rollout_frac": statistics.median(m["rollout_frac"] for m in runs[n][v])}
        table[str(n)] = row
    res = figures(table, default)
    print(f"\n{'envs':>5} {'variant':<17} {'samples/s':>10} {'x reference':>12} {'rollout share':>14}")
    for n in bc.env_counts:
        for v, m in table[str(n)].items():
            mark = "  <- default" if v == default else ""
            print(f"{n:>5} {v:<17} {m['samples_per_s']:>10.0f} {m['vs_reference']:>11.2f}x "
                  f"{m['rollout_frac']:>14.2f}{mark}")
    out = {**res, "variants": table, "variant_settings": {k: {"epochs": e, "overlap_update": o, "builtin_model": b}
                                                         for k, (e, o, b) in VARIANTS.items()},
           "config": dataclasses.asdict(bc), "quick": args.quick,
           "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_json_atomic(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
