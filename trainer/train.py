"""Train the PPO-LSTM policy through the four-phase curriculum.

    python -m trainer.train                       # full curriculum (TrainConfig defaults), run dir runs/train
    python -m trainer.train --quick               # small documented setting (quick_config), runs/quick
    python -m trainer.train --resume              # continue runs/train/latest.pt: same iteration and phase
    python -m trainer.train --resume --max-minutes 12   # a resumable chunk (what the shared machine needs)
    python -m trainer.train --transfer sequential --wind-model analytic
    python -m trainer.train --resume --export     # also copy the checkpoint to checkpoints/policy.pt (+.json, log)

Phase 1 needs no wind: the env is built without a wind server. When the curriculum reaches phase 2 the env is
rebuilt with wind from the wind service (``WindLink``: the running server at ``--wind-endpoint`` when it
serves ``--wind-model``, otherwise a subprocess started here and stopped at the end), through the prefetch
transfer unless ``--transfer sequential``. Ctrl-C: the iteration finishes, a checkpoint is saved (atomic),
the wind server we started is stopped, exit code 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from trainer.checkpoint import CheckpointError, checkpoint_meta, truncate_metrics
from trainer.config import TrainConfig, WindConfig, quick_config, save_json_atomic
from trainer.curriculum import PhaseTask, phase_needs_wind, task_for_phase
from trainer.envs import DEFAULT_ENDPOINT, WindLink, make_env, make_sim_config, repo_root
from trainer.runner import LATEST, CurriculumRunner, StopRequested, snapshot_name

if TYPE_CHECKING:
    from sim_server.vec_env import DistrictVecEnv
    from trainer.shield import ShieldedEnv

POLICY_PATH = "checkpoints/policy.pt"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Train the WindSAR PPO-LSTM policy (4-phase curriculum).")
    ap.add_argument("--quick", action="store_true", help="small setting that shows learning in a few minutes")
    ap.add_argument("--resume", action="store_true", help="continue <run-dir>/latest.pt (or --resume-from)")
    ap.add_argument("--resume-from", default=None, help="checkpoint to continue from, e.g. checkpoints/policy.pt")
    ap.add_argument("--run-dir", default=None, help="run directory (default runs/train, runs/quick for --quick)")
    ap.add_argument("--transfer", choices=("prefetch", "sequential"), default=None)
    ap.add_argument("--wind-model", choices=("surrogate", "analytic", "uniform"), default=None,
                    help="the wind server's --model (analytic: no surrogate checkpoint needed)")
    ap.add_argument("--wind-endpoint", default=DEFAULT_ENDPOINT, help="zenoh endpoint of the wind server")
    ap.add_argument("--no-start-server", action="store_true", help="never start a wind server; need a running one")
    ap.add_argument("--iterations", type=int, default=None, help="iterations in this invocation (default: to the "
                                                                  "config's max_iterations)")
    ap.add_argument("--max-iterations", type=int, default=None,
                    help="raise (or lower) the config's max_iterations, e.g. to continue a finished run")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop cleanly (checkpoint) after this long")
    ap.add_argument("--num-envs", type=int, default=None)
    ap.add_argument("--steps-per-env", type=int, default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--save-every", type=int, default=None, help="iterations between checkpoints (default: config)")
    ap.add_argument("--layout", default=None,
                    help="layout JSON (DESIGN.md) flown in every episode instead of random districts, e.g. a street "
                         "grid (python -m protocol.street_grid)")
    ap.add_argument("--stop-at-phase", type=int, choices=(2, 3, 4), default=None,
                    help="stop cleanly (checkpoint) as soon as the curriculum reaches this phase, e.g. 2 for a "
                         "phase-1 checkpoint that several runs continue from (benchmarks.fig12)")
    ap.add_argument("--phase-iterations", default=None,
                    help="N1,N2,N3: a fixed schedule (phase k lasts Nk iterations) instead of the success "
                         "thresholds; also applies to a resumed run")
    ap.add_argument("--advance-success", default=None,
                    help="A,B,C: success thresholds for phases 1->2, 2->3, 3->4 over the curriculum window; also "
                         "applies to a resumed run (which otherwise keeps its checkpoint's thresholds)")
    ap.add_argument("--start-phase", type=int, choices=(1, 2, 3, 4), default=None)
    ap.add_argument("--imitation-iterations", type=int, default=None,
                    help="DAgger warm-start iterations before PPO (new runs; 0 = pure PPO as in the paper)")
    ap.add_argument("--shield", choices=("on", "off"), default=None,
                    help="the safety filter of trainer/shield.py (default: the config's / the checkpoint's)")
    ap.add_argument("--overlap-update", action=argparse.BooleanOptionalAction, default=None,
                    help="run each PPO update on a second thread during the next rollout (trainer/overlap.py; "
                         "one update of policy lag; default: the config's)")
    ap.add_argument("--perception", choices=("oracle", "camera"), default=None,
                    help="the boxes the policy sees: exact (oracle, the default) or from the front depth camera "
                         "(camera: the paper's sensing, ~10x slower per step)")
    ap.add_argument("--ppo-epochs", type=int, default=None,
                    help="PPO epochs over each rollout (default: the config's; benchmarks.train_speed: 2 of 4 "
                         "is 1.5x the samples/s)")
    ap.add_argument("--export", action="store_true", help=f"copy the final checkpoint to {POLICY_PATH}")
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar (logs only)")
    return ap.parse_args(argv)


def resolve_config(args: argparse.Namespace) -> tuple[TrainConfig, Path, Path | None]:
    """(config, run_dir, checkpoint to resume or None)."""
    run_dir = Path(args.run_dir or ("runs/quick" if args.quick else "runs/train"))
    resume_path: Path | None = None
    if args.resume or args.resume_from:
        resume_path = Path(args.resume_from) if args.resume_from else run_dir / LATEST
        if not resume_path.is_file():
            raise SystemExit(f"error: --resume: no checkpoint at {resume_path}; train without --resume first")
        try:
            meta = checkpoint_meta(resume_path)
        except CheckpointError as e:
            raise SystemExit(f"error: --resume: {e}") from None
        cfg = TrainConfig.from_json_dict(meta["train_config"])
    else:
        if (run_dir / LATEST).exists():
            raise SystemExit(f"error: {run_dir / LATEST} exists; pass --resume to continue it or choose a new "
                             "--run-dir")
        cfg = quick_config(str(run_dir)) if args.quick else TrainConfig(run_dir=str(run_dir))
    changes: dict[str, Any] = {"run_dir": str(run_dir)}
    if args.num_envs is not None:
        changes["num_envs"] = args.num_envs
    if args.steps_per_env is not None:
        changes["num_steps_per_env"] = args.steps_per_env
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.max_iterations is not None:
        changes["max_iterations"] = args.max_iterations
    if args.save_every is not None:
        if args.save_every < 1:
            raise SystemExit(f"error: --save-every: must be >= 1, got {args.save_every}")
        changes["save_every"] = args.save_every
    wind: WindConfig = cfg.wind
    if args.transfer:
        wind = dataclasses.replace(wind, transfer=args.transfer)
    if args.wind_model:
        wind = dataclasses.replace(wind, model=args.wind_model)
    if args.no_start_server:
        wind = dataclasses.replace(wind, start_server=False)
    changes["wind"] = wind
    if args.imitation_iterations is not None:
        changes["imitation"] = dataclasses.replace(cfg.imitation, iterations=args.imitation_iterations)
    if args.perception is not None:
        ov = dict(changes.get("sim_overrides", cfg.sim_overrides))
        ov["perception"] = {**dict(ov.get("perception") or {}), "mode": args.perception}
        changes["sim_overrides"] = ov
    if args.ppo_epochs is not None:
        if args.ppo_epochs < 1:
            raise SystemExit(f"error: --ppo-epochs: must be >= 1, got {args.ppo_epochs}")
        changes["ppo"] = dataclasses.replace(cfg.ppo, num_learning_epochs=args.ppo_epochs)
    if args.overlap_update is not None:
        changes["overlap_update"] = bool(args.overlap_update)
    if args.shield is not None:
        changes["shield"] = dataclasses.replace(cfg.shield, enabled=args.shield == "on")
    if args.layout is not None:
        from protocol.layout import LayoutError, load_layout_file

        try:
            load_layout_file(args.layout)
        except LayoutError as e:
            raise SystemExit(f"error: --layout: {e}") from None
        changes["sim_overrides"] = {**changes.get("sim_overrides", cfg.sim_overrides), "layout_file": str(args.layout)}
    if args.phase_iterations is not None:
        try:
            sched = tuple(int(v) for v in args.phase_iterations.split(","))
        except ValueError:
            raise SystemExit(f"error: --phase-iterations: expected N1,N2,N3, got {args.phase_iterations!r}") from None
        if len(sched) != 3 or min(sched) < 1:
            raise SystemExit(f"error: --phase-iterations: need 3 positive counts, got {args.phase_iterations!r}")
        changes["curriculum"] = dataclasses.replace(changes.get("curriculum", cfg.curriculum),
                                                    fixed_phase_iterations=sched)
    if args.advance_success is not None:
        try:
            thr = tuple(float(v) for v in args.advance_success.split(","))
        except ValueError:
            raise SystemExit(f"error: --advance-success: expected A,B,C, got {args.advance_success!r}") from None
        if len(thr) != 3 or not all(0.0 <= t <= 1.0 for t in thr):
            raise SystemExit(f"error: --advance-success: need 3 success rates in [0, 1], got {args.advance_success!r}")
        changes["curriculum"] = dataclasses.replace(changes.get("curriculum", cfg.curriculum), advance_success=thr)
    if args.start_phase is not None and resume_path is None:
        changes["curriculum"] = dataclasses.replace(changes.get("curriculum", cfg.curriculum),
                                                    start_phase=args.start_phase)
    return cfg.replace(**changes), run_dir, resume_path


def export_policy(run_dir: Path, dest: str = POLICY_PATH) -> Path:
    """Copy latest.pt (+ .json, the per-iteration metrics log) to ``dest`` atomically."""
    src = run_dir / LATEST
    dst = repo_root() / dest
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.copyfile(src, tmp)
    tmp.replace(dst)
    meta = checkpoint_meta(src)
    meta["exported_from"] = str(run_dir / LATEST)
    log = run_dir / "metrics.jsonl"
    if log.exists():
        rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        meta["provenance"] = {
            "training_compute_s": round(sum(r["collect_s"] + r["learn_s"] for r in rows), 1),
            "samples": len(rows) * meta["train_config"]["num_envs"] * meta["train_config"]["num_steps_per_env"],
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__,
                        "device": "cpu", "torch_threads": meta["train_config"]["torch_threads"]},
            "exported_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "training_log": dst.stem + "_train_log.jsonl"}
        shutil.copyfile(log, dst.with_name(dst.stem + "_train_log.jsonl"))
    save_json_atomic(dst.with_suffix(".json"), meta)
    return dst


INITIAL = "initial.pt"
QUICK_CHECK_EPISODES = 16


def learning_check(run_dir: Path, cfg: TrainConfig, episodes: int = QUICK_CHECK_EPISODES, seed: int = 123) -> str:
    """Fly the untrained policy (``initial.pt``), each snapshot (``cfg.snapshot_iterations``) and the final one
    on the SAME still-air episodes (unseen layouts, same start/target pairs), the policy alone (no planner, no
    exploration noise): the quick run's honest learning curve, written to ``learning_check.json``. The bar
    cannot show it in 120 iterations: during DAgger most episodes are flown by the planner, the first student
    episodes to finish are the short successes, and the timeouts end last."""
    from trainer.eval_cli import parse_args as eval_args
    from trainer.evaluate import evaluate

    final = int(checkpoint_meta(run_dir / LATEST)["iteration"])
    points = [(0, run_dir / INITIAL)] + [(n, run_dir / snapshot_name(n)) for n in cfg.snapshot_iterations
                                         if n < final and (run_dir / snapshot_name(n)).exists()]
    points.append((final, run_dir / LATEST))
    curve = []
    for it, path in points:
        a = eval_args(["--checkpoint", str(path), "--episodes", str(episodes), "--seed", str(seed),
                       "--wind", "none", "--num-envs", str(episodes), "--plots", "0", "--no-feasibility",
                       "--out", str(run_dir / f"check_{path.stem}")])
        r = evaluate(a)
        curve.append({"iteration": it, "checkpoint": path.name, "success_rate": r["success_rate"],
                      "collision_rate": r["collision_rate"], "mean_reward": r["mean_reward"]})
    save_json_atomic(run_dir / "learning_check.json", {"episodes": episodes, "seed": seed, "wind": "none",
                                                        "curve": curve})
    cols = "".join(f"{c['iteration']:>8d}" for c in curve)
    return "\n".join([
        f"learning check: the policy alone on the same {episodes} still-air episodes (unseen layouts); "
        f"{run_dir / 'learning_check.json'}",
        f"  iteration {cols}",
        "  success   " + "".join(f"{c['success_rate']:8.2f}" for c in curve),
        "  collision " + "".join(f"{c['collision_rate']:8.2f}" for c in curve),
        "  reward    " + "".join(f"{c['mean_reward']:8.1f}" for c in curve)])


def header(cfg: TrainConfig, run_dir: Path, resume_path: Path | None, args: argparse.Namespace) -> str:
    """What this run does, where it writes, how to resume, and what the progress bar's fields mean."""
    c = cfg.curriculum
    start = 0
    if resume_path is not None:
        start = int(checkpoint_meta(resume_path)["iteration"])
    n_dagger = max(0, cfg.imitation.iterations - start)
    total = cfg.max_iterations - start if args.iterations is None else min(args.iterations, cfg.max_iterations - start)
    samples = cfg.num_envs * cfg.num_steps_per_env
    rule = (f"fixed schedule: phases 1-3 last {', '.join(map(str, c.fixed_phase_iterations))} iterations"
            if c.fixed_phase_iterations else
            f"advance at success {c.advance_success[0]:.2f} / {c.advance_success[1]:.2f} / "
            f"{c.advance_success[2]:.2f} over the last {c.window_episodes} episodes")
    lines = [
        f"WindSAR training: {total} iterations x {samples} samples ({cfg.num_envs} envs x {cfg.num_steps_per_env} "
        f"steps) = {total * samples / 1e6:.2f} M samples, from iteration {start}"
        + (f" ({resume_path})" if resume_path else ""),
        f"  stages: {min(n_dagger, total)} DAgger iterations from the planning pilot, then PPO (rsl-rl) on the paper's "
        "reward" if n_dagger else "  stage: PPO (rsl-rl) on the paper's reward",
        f"  curriculum: phase 1 still air, 2 random wind, 3 headwinds with retries, 4 all together ({rule}); "
        f"wind model {cfg.wind.model} ({cfg.wind.transfer} transfer) from phase 2",
        f"  checkpoints: {run_dir / 'latest.pt'} every {cfg.save_every} iterations and on Ctrl-C; metrics "
        f"{run_dir / 'metrics.jsonl'}; networks and rsl-rl logs {run_dir / 'train_log.txt'}",
        "  TensorBoard: .venv/bin/tensorboard --logdir runs;  resume: python -m trainer.main --resume --run-dir "
        f"{run_dir}",
        "  bar: dagger(planner=share of episodes the planner flies)|ppo = the stage, phase = curriculum phase, "
        "reward = mean episode reward (last 100),\n       success = this iteration's policy-flown episodes, window = "
        "their success over the curriculum window, wind_wait = time spent waiting for wind this iteration,\n"
        "       samples/s = env steps per second (collect + update)",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    cfg, run_dir, resume_path = resolve_config(args)
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_json_atomic(run_dir / "train_config.json", cfg.to_json_dict())
    print(header(cfg, run_dir, resume_path, args), flush=True)
    if resume_path is not None:      # iterations after the checkpoint run again: their old metrics lines go
        dropped = truncate_metrics(run_dir / "metrics.jsonl", int(checkpoint_meta(resume_path)["iteration"]))
        if dropped:
            print(f"resume: dropped {dropped} metrics line(s) after the checkpoint's iteration (they run again)")
    t_start = time.monotonic()
    deadline = None if args.max_minutes is None else t_start + 60.0 * args.max_minutes
    remaining = args.iterations
    link: WindLink | None = None
    code = 0
    ckpt = resume_path
    with StopRequested() as stop:
        try:
            while True:
                # phase of the checkpoint (or the config's start phase) decides whether wind is needed
                phase = cfg.curriculum.start_phase
                if ckpt is not None:
                    meta = checkpoint_meta(ckpt)      # the .pt itself: never a stale .json
                    phase = int(meta["curriculum"]["phase"])
                    done_its = int(meta["iteration"])
                else:
                    done_its = 0
                left = cfg.max_iterations - done_its
                if remaining is not None:
                    left = min(left, remaining)
                if left <= 0:
                    print(f"nothing to do: iteration {done_its} of max_iterations {cfg.max_iterations}")
                    break
                wind_src = None
                if phase_needs_wind(phase):
                    if link is None:
                        link = WindLink(cfg.wind.model, args.wind_endpoint, cfg.wind.start_server,
                                        log_path=str(run_dir / "wind_server.log"),
                                        start_timeout_s=cfg.wind.server_start_timeout_s,
                                        request_timeout_s=cfg.wind.request_timeout_s,
                                        precision=cfg.wind.precision, outage_s=cfg.wind.outage_s).open()
                        print(f"wind: {cfg.wind.model} at {args.wind_endpoint} "
                              f"({'started here' if link.started_server else 'already running'}), "
                              f"transfer {cfg.wind.transfer}")
                    wind_src = link.source(prefetch=cfg.wind.transfer == "prefetch")
                sim_cfg = make_sim_config(cfg.num_envs, cfg.seed + done_its, task_for_phase(phase, 0, cfg.curriculum),
                                          wind_source="none", overrides=cfg.sim_overrides)
                env = make_env(sim_cfg, wind=wind_src, shield=cfg.shield)
                try:
                    def apply_task(t: PhaseTask, e: DistrictVecEnv | ShieldedEnv = env) -> None:
                        e.set_task(_sim_task(t, cfg))

                    def wind_wait_s(s: Any = wind_src) -> float:
                        return float(getattr(s, "wait_s_total", 0.0)) if s else 0.0

                    runner = CurriculumRunner(env, cfg, run_dir, apply_task=apply_task, wind_wait_s=wind_wait_s,
                                              extra_json={"sim_config": json.loads(sim_cfg.to_json())})
                    if ckpt is not None:
                        runner.load(str(ckpt))
                    elif args.quick and not (run_dir / INITIAL).exists():
                        runner.save(str(run_dir / INITIAL))    # the untrained policy, for the before/after check
                    start_phase = runner.curriculum.phase

                    def should_stop(runner: CurriculumRunner = runner, start_phase: int = start_phase) -> bool:
                        if deadline is not None and time.monotonic() > deadline:
                            return True
                        if args.stop_at_phase is not None and runner.curriculum.phase >= args.stop_at_phase:
                            return True
                        return phase_needs_wind(runner.curriculum.phase) != phase_needs_wind(start_phase)

                    n = runner.train(left, stop=stop, progress=not args.no_progress, should_stop=should_stop)
                finally:
                    getattr(env, "close", lambda: None)()
                if remaining is not None:
                    remaining -= n
                ckpt = run_dir / LATEST
                if stop.flag:
                    code = 130
                    break
                if args.stop_at_phase is not None and runner.curriculum.phase >= args.stop_at_phase:
                    print(f"--stop-at-phase {args.stop_at_phase}: stopped at iteration "
                          f"{runner.current_learning_iteration} (checkpoint {run_dir / LATEST})")
                    break
                if deadline is not None and time.monotonic() > deadline:
                    print(f"--max-minutes reached: stopped after iteration {runner.current_learning_iteration}; "
                          f"continue with: python -m trainer.train --resume --run-dir {run_dir}")
                    break
                if phase_needs_wind(runner.curriculum.phase) == phase_needs_wind(start_phase):
                    break  # finished the requested iterations
                print(f"phase {runner.curriculum.phase}: rebuilding the env with wind")
        except KeyboardInterrupt:
            code = 130
        finally:
            if link is not None:
                link.close()
    if (run_dir / LATEST).exists():
        meta = checkpoint_meta(run_dir / LATEST)
        print(_json_safe({"run_dir": str(run_dir), "iteration": meta["iteration"],
                          "phase": meta["curriculum"]["phase"], "wall_s": round(time.monotonic() - t_start, 1),
                          **{k: meta["metrics"].get(k) for k in ("success_rate", "window_success_rate",
                                                                  "collision_rate", "mean_reward")}}))
        if args.quick and args.iterations is None and (run_dir / INITIAL).exists() and code == 0:
            print(learning_check(run_dir, cfg))   # the full quick budget ran: how much did it learn?
        if args.export:
            print(f"exported {export_policy(run_dir)}")
    return code


def _json_safe(d: dict[str, Any]) -> str:
    return json.dumps({k: (None if isinstance(v, float) and v != v else v) for k, v in d.items()})


def _sim_task(task: Any, cfg: TrainConfig) -> Any:
    from trainer.envs import sim_task

    return sim_task(task, cfg.sim_overrides.get("task_max_episode_s"))


def main(argv: list[str] | None = None) -> int:
    return run(parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
