"""What the throughput levers do to learning: pure PPO from scratch, each variant for the same CPU wall-clock.

    python -m experiments.train_levers_learning [--minutes 6] [--variants reference overlap_epochs_2]

``benchmarks.train_speed`` says how many samples a second each variant of the PPO loop takes; this says what
they buy. Each variant (same names as there: epochs, overlapped update) trains the paper network with pure PPO
(no DAgger) from the same seed and initial weights, phase 1 (still air, no wind server: the trainer's own cost),
64 envs x 64 steps, for ``--minutes`` of wall-clock, one after the other (never two at once). Recorded per
iteration: samples, wall-clock, mean episode reward (rsl-rl's 100-episode window) and the success rate of the
episodes that ended. Figures: the mean reward reached at the end, at equal wall-clock and at equal samples
(the reference's sample count), and the last 20 iterations' success. Writes
``results/train_levers_learning.json`` and ``.png`` (reward against minutes and against samples).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from benchmarks.train_speed import VARIANTS
from trainer.config import ImitationConfig, TrainConfig, save_json_atomic
from trainer.curriculum import task_for_phase
from trainer.envs import make_env, make_sim_config
from trainer.runner import CurriculumRunner


@dataclasses.dataclass(frozen=True)
class LearningBenchConfig:
    minutes: float = 6.0
    num_envs: int = 64
    num_steps_per_env: int = 64
    seed: int = 0
    variants: tuple[str, ...] = ("reference", "overlap_epochs_2")


def run_variant(name: str, bc: LearningBenchConfig) -> list[dict[str, float]]:
    """Per-iteration curve of one variant: samples, seconds, mean reward, success of the episodes that ended."""
    epochs, overlap, builtin = VARIANTS[name]
    if builtin:
        raise ValueError(f"variant {name!r} swaps the network; this benchmark compares loop settings of the paper net")
    base = TrainConfig()
    cfg = TrainConfig(num_envs=bc.num_envs, num_steps_per_env=bc.num_steps_per_env, seed=bc.seed, save_every=10**9,
                      imitation=ImitationConfig(iterations=0), overlap_update=overlap,
                      ppo=dataclasses.replace(base.ppo, num_learning_epochs=epochs))
    env = make_env(make_sim_config(bc.num_envs, bc.seed, task_for_phase(1, 0, cfg.curriculum), wind_source="none"),
                   shield=cfg.shield)
    curve: list[dict[str, float]] = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            torch.manual_seed(bc.seed)
            runner = CurriculumRunner(env, cfg, tmp)
            t0 = time.perf_counter()

            def record() -> bool:
                m = runner.last_metrics
                curve.append({"iteration": m["iteration"], "samples": (m["iteration"] + 1) * cfg.num_envs *
                              cfg.num_steps_per_env, "minutes": (time.perf_counter() - t0) / 60.0,
                              "mean_reward": m["mean_reward"], "success_rate": m["success_rate"],
                              "episodes": m["episodes"]})
                return curve[-1]["minutes"] >= bc.minutes

            runner.train(10**6, progress=False, should_stop=record)
    finally:
        env.close()
    return curve


def _at(curve: list[dict[str, float]], key: str, value: float) -> float:
    """mean_reward of the last iteration with ``curve[key] <= value`` (nan if none)."""
    pts = [c["mean_reward"] for c in curve if c[key] <= value]
    return pts[-1] if pts else float("nan")


def summarize(curves: dict[str, list[dict[str, float]]]) -> dict[str, Any]:
    ref = curves.get("reference") or next(iter(curves.values()))   # with several seeds: the first curve
    ref_samples, ref_minutes = ref[-1]["samples"], ref[-1]["minutes"]
    out: dict[str, Any] = {}
    for name, c in curves.items():
        tail = c[-20:]
        ended = sum(x["episodes"] for x in tail)
        success = (sum(x["success_rate"] * x["episodes"] for x in tail if not math.isnan(x["success_rate"]))
                   / ended if ended else float("nan"))
        out[name] = {"iterations": len(c), "samples": c[-1]["samples"], "minutes": c[-1]["minutes"],
                     "samples_per_s": c[-1]["samples"] / (60.0 * c[-1]["minutes"]),
                     "mean_reward_end": c[-1]["mean_reward"],
                     "mean_reward_at_reference_minutes": _at(c, "minutes", ref_minutes),
                     "mean_reward_at_reference_samples": _at(c, "samples", ref_samples),
                     "success_last_20_iterations": success}
    return out


def plot(curves: dict[str, list[dict[str, float]]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, c in curves.items():
        axes[0].plot([x["minutes"] for x in c], [x["mean_reward"] for x in c], label=name)
        axes[1].plot([x["samples"] / 1e6 for x in c], [x["mean_reward"] for x in c], label=name)
    axes[0].set_xlabel("wall-clock (min, 2-core CPU)")
    axes[1].set_xlabel("samples (M)")
    for ax in axes:
        ax.set_ylabel("mean episode reward (100-episode window)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("Pure PPO from scratch, phase 1: what the throughput levers buy")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def combine(paths: list[str], out: Path) -> None:
    """Several result files of this benchmark (e.g. other variants or seeds, run at different times) into one:
    ``runs`` keeps each file's summary, config and path (its curves stay there); the PNG draws every curve by wall-clock, a panel per
    seed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [dict(json.loads(Path(p).read_text()), source=str(p)) for p in paths]
    seeds = sorted({r["config"]["seed"] for r in runs})
    fig, axes = plt.subplots(1, len(seeds), figsize=(5.5 * len(seeds), 4), squeeze=False)
    for r in runs:
        ax = axes[0][seeds.index(r["config"]["seed"])]
        for name, c in r["curves"].items():
            ax.plot([x["minutes"] for x in c], [x["mean_reward"] for x in c], label=name)
    for ax, seed in zip(axes[0], seeds):
        ax.set_title(f"seed {seed}")
        ax.set_xlabel("wall-clock (min, 2-core CPU)")
        ax.set_ylabel("mean episode reward (100-episode window)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("Pure PPO from scratch, phase 1: reward per wall-clock of the loop variants")
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    plt.close(fig)
    save_json_atomic(out, {"runs": [{k: v for k, v in r.items() if k != "curves"} for r in runs]})  # curves: sources


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=LearningBenchConfig.minutes)
    ap.add_argument("--variants", nargs="+", choices=sorted(k for k, v in VARIANTS.items() if not v[2]),
                    default=list(LearningBenchConfig.variants))
    ap.add_argument("--seeds", type=int, nargs="+", default=[LearningBenchConfig.seed],
                    help="training seeds; each variant runs once per seed (curves keyed VARIANT/sSEED)")
    ap.add_argument("--out", default="results/train_levers_learning.json")
    ap.add_argument("--combine", nargs="+", default=None, metavar="JSON",
                    help="instead of training: merge result files of this benchmark into --out (+ .png)")
    args = ap.parse_args(argv)
    if args.combine:
        combine(args.combine, Path(args.out))
        print(f"wrote {args.out} and {Path(args.out).with_suffix('.png')}")
        return 0
    if not args.minutes > 0:
        raise SystemExit(f"error: --minutes must be > 0, got {args.minutes}")
    bc = LearningBenchConfig(minutes=args.minutes, variants=tuple(args.variants))
    torch.set_num_threads(1)
    curves: dict[str, list[dict[str, float]]] = {}
    for seed in args.seeds:
        for name in bc.variants:
            key = name if len(args.seeds) == 1 else f"{name}/s{seed}"
            print(f"{key}: {bc.minutes:g} min of PPO ...", flush=True)
            curves[key] = run_variant(name, dataclasses.replace(bc, seed=seed))
    summary = summarize(curves)
    print(f"\n{'variant':<18} {'iters':>6} {'samples/s':>10} {'reward end':>11} {'@ref min':>9} {'@ref samples':>13} "
          f"{'success':>8}")
    for name, s in summary.items():
        print(f"{name:<18} {s['iterations']:>6} {s['samples_per_s']:>10.0f} {s['mean_reward_end']:>11.1f} "
              f"{s['mean_reward_at_reference_minutes']:>9.1f} {s['mean_reward_at_reference_samples']:>13.1f} "
              f"{s['success_last_20_iterations']:>8.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    config = {**dataclasses.asdict(bc), "seed": args.seeds[0], "seeds": list(args.seeds)}
    save_json_atomic(out, json.loads(json.dumps({"summary": summary, "config": config,
                                                  "curves": curves}, default=float)))
    plot(curves, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
