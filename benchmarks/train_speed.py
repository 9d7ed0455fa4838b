"""Training throughput end to end (rollout + PPO update), samples per second, with 64 and 256 envs.

    python -m benchmarks.train_speed [--quick]        (run it under: flock /tmp/windsar-heavy.lock ...)

For each env count: the real sim (``DistrictVecEnv``, oracle perception, phase-1 task: no wind server in the
loop, so the figure is the trainer's own cost) and the real training loop (``CurriculumRunner.train``: rollout
of ``num_steps_per_env`` steps, returns, ``PPO.update``, logging), with the training config's defaults
(paper network, 64 steps per env, 4 epochs x 4 mini-batches). One warm-up iteration, then ``iterations``
timed ones. Baseline, side by side in the same run: rsl-rl's builtin ``RNNModel`` (LSTM + MLP, same sizes)
on the same env and PPO settings. Keys: ``samples_per_s`` (= ``samples_per_s_64``), ``samples_per_s_64``,
``samples_per_s_256``, ``baseline_samples_per_s_64``, ``baseline_samples_per_s_256``, ``rollout_frac_*``.
Writes ``results/train_speed.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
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
    iterations: int = 3
    num_steps_per_env: int = 64
    seed: int = 0
    torch_threads: int = 1


def _builtin_cfg(cfg: TrainConfig) -> dict[str, Any]:
    rsl = cfg.to_rsl()
    for key in ("actor", "critic"):
        m = rsl[key]
        m["class_name"] = "RNNModel"
        for k in ("box_start", "conv_channels", "box_features", "edge_features"):   # the paper net's own keys
            m.pop(k, None)
    return rsl


# update-side levers (docs/TRAINING.md "Where an iteration goes"), each changing one PPO setting of the default
LEVERS: dict[str, dict[str, Any]] = {
    "default": {},
    "mini_batches_1": {"num_mini_batches": 1},
    "mini_batches_2": {"num_mini_batches": 2},
    "epochs_2": {"num_learning_epochs": 2},
}


def measure(n_envs: int, bc: BenchConfig, builtin: bool, ppo: dict[str, Any] | None = None) -> dict[str, float]:
    base_cfg = TrainConfig()
    cfg = TrainConfig(num_envs=n_envs, num_steps_per_env=bc.num_steps_per_env, seed=bc.seed, save_every=10**9,
                      imitation=ImitationConfig(iterations=0),      # PPO iterations (DAgger's are timed in TRAINING.md)
                      ppo=dataclasses.replace(base_cfg.ppo, **(ppo or {})))
    task = task_for_phase(1, 0, cfg.curriculum)
    env = make_env(make_sim_config(n_envs, bc.seed, task, wind_source="none"), shield=cfg.shield)   # as train.py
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
            t0 = time.perf_counter()
            runner.train(bc.iterations, progress=False)
            wall = time.perf_counter() - t0
            m = runner.last_metrics
    finally:
        env.close()
    samples = n_envs * bc.num_steps_per_env * bc.iterations
    return {"samples_per_s": samples / wall, "wall_s": wall,
            "rollout_frac": m["collect_s"] / max(m["collect_s"] + m["learn_s"], 1e-9)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 timed iteration of 16 steps per env (< 1 min)")
    ap.add_argument("--out", default="results/train_speed.json")
    ap.add_argument("--levers", action="store_true",
                    help=f"instead: throughput of each update lever {sorted(LEVERS)} beside the default, same run "
                         "(results/train_speed_levers.json); says nothing yet of what they do to learning")
    args = ap.parse_args(argv)
    bc = BenchConfig(iterations=1, num_steps_per_env=16) if args.quick else BenchConfig()
    torch.set_num_threads(bc.torch_threads)
    torch.manual_seed(bc.seed)
    if args.levers:
        return _levers(bc, args.out if args.out != "results/train_speed.json" else "results/train_speed_levers.json")
    res: dict[str, Any] = {}
    rows = []
    for n in bc.env_counts:
        ours = measure(n, bc, builtin=False)
        base = measure(n, bc, builtin=True)
        res[f"samples_per_s_{n}"] = ours["samples_per_s"]
        res[f"baseline_samples_per_s_{n}"] = base["samples_per_s"]
        res[f"rollout_frac_{n}"] = ours["rollout_frac"]
        rows.append((n, ours["samples_per_s"], base["samples_per_s"], ours["rollout_frac"]))
    res["samples_per_s"] = res[f"samples_per_s_{bc.env_counts[0]}"]
    print(f"{'envs':>6} {'paper net samples/s':>20} {'builtin RNNModel':>17} {'rollout share':>14}")
    for n, a, b, f in rows:
        print(f"{n:>6} {a:>20.0f} {b:>17.0f} {f:>14.2f}")
    out = {**res, "config": dataclasses.asdict(bc), "quick": args.quick,
           "machine": {"cpu_count": __import__("os").cpu_count(), "python": platform.python_version(),
                       "torch": torch.__version__}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_json_atomic(args.out, out)
    print(json.dumps({k: round(v, 1) for k, v in res.items() if k.startswith("samples_per_s")}))
    return 0


def _levers(bc: BenchConfig, out: str) -> int:
    """samples/s of every lever beside the default, per env count (ratios to the default printed)."""
    res: dict[str, Any] = {"config": dataclasses.asdict(bc), "levers": LEVERS}
    print(f"{'envs':>6} " + " ".join(f"{k:>16}" for k in LEVERS))
    for n in bc.env_counts:
        row = {name: measure(n, bc, builtin=False, ppo=kw)["samples_per_s"] for name, kw in LEVERS.items()}
        res[f"samples_per_s_{n}"] = row
        res[f"speedup_{n}"] = {k: v / row["default"] for k, v in row.items()}
        print(f"{n:>6} " + " ".join(f"{v:>9.0f} ({v / row['default']:.2f}x)" for v in row.values()))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save_json_atomic(out, res)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
