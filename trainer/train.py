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

import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocol.cli import InputError, exit_code, report
from trainer.checkpoint_peek import LATEST
from trainer.config import TrainConfig, save_json_atomic
from trainer.curriculum import phase_needs_wind, task_for_phase
from trainer.envs import WindLink, make_env, make_sim_config, repo_root
from trainer.train_cli import (
    FORECAST_POLICY_PATH,
    POLICY_PATH,
    PROG,
    RunOptions,
    TrainPlan,
    default_run_dir,
    parse_args,
    plan_run,
)

# torch, rsl-rl and the simulator load in run(), after the command line and its files have been checked
if TYPE_CHECKING:
    from sim_server.config import TaskConfig
    from sim_server.vec_env import DistrictVecEnv
    from trainer.runner import CurriculumRunner
    from trainer.shield import ShieldedEnv


def training_time_s(metrics_path: Path) -> float:
    """The training time (s) a run's metrics log records: collect + update over its iterations (0 without a log)."""
    if not metrics_path.exists():
        return 0.0
    rows = [json.loads(x) for x in metrics_path.read_text().splitlines() if x.strip()]
    return float(sum(r["collect_s"] + r["learn_s"] for r in rows))


def export_policy(run_dir: Path, dest: str = POLICY_PATH) -> Path:
    """Copy latest.pt (+ .json, the per-iteration metrics log) to ``dest`` atomically."""
    import torch

    from trainer.checkpoint import checkpoint_meta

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
            "training_compute_s": round(training_time_s(log), 1),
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
    from trainer.checkpoint import checkpoint_meta
    from trainer.evaluate import EvalConfig, evaluate
    from trainer.runner import snapshot_name

    final = int(checkpoint_meta(run_dir / LATEST)["iteration"])
    points = [(0, run_dir / INITIAL)] + [(n, run_dir / snapshot_name(n)) for n in cfg.snapshot_iterations
                                         if n < final and (run_dir / snapshot_name(n)).exists()]
    points.append((final, run_dir / LATEST))
    curve = []
    for it, path in points:
        r = evaluate(EvalConfig(checkpoint=str(path), episodes=episodes, seed=seed, wind="none", num_envs=episodes,
                                plots=0, feasibility=False, out=str(run_dir / f"check_{path.stem}")))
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


def header(cfg: TrainConfig, run_dir: Path, resume_path: Path | None, opts: RunOptions) -> str:
    """What this run does, where it writes, how to resume, and what the progress bar's fields mean."""
    from trainer.checkpoint import checkpoint_meta

    c = cfg.curriculum
    start = 0
    if resume_path is not None:
        start = int(checkpoint_meta(resume_path)["iteration"])
    n_dagger = max(0, cfg.imitation.iterations - start)
    total = cfg.max_iterations - start if opts.iterations is None else min(opts.iterations, cfg.max_iterations - start)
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
        + (f"the CFD pool {cfg.sim_overrides['cfd_pool_file']} (its layouts, 8 directions each) from phase 2 "
           f"for {_pool_share(cfg)}" if cfg.sim_overrides.get("cfd_pool_file") else
         f"wind model {cfg.wind.model} ({cfg.wind.transfer} transfer) from phase 2"),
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


def run(plan: TrainPlan) -> int:
    """Train as the checked ``plan`` says (``trainer.train_cli.plan_run``); returns the exit status."""
    cfg, run_dir, resume_path, opts = plan.cfg, plan.run_dir, plan.resume_path, plan.options
    from protocol.device import DeviceError
    from trainer.distributed import RankInfo, rank_device, rank_endpoint, rank_run_dir, rank_seed

    try:
        rank = RankInfo.from_env()
        device = rank_device(opts.device, rank)
        endpoint = rank_endpoint(opts.wind_endpoint, rank)
    except (DeviceError, ValueError) as e:
        return report(e)
    import torch

    from sim_server.forecast import calm_forecaster
    from trainer.checkpoint import checkpoint_meta, truncate_metrics
    from trainer.placement import describe_sim_workers, sim_workers_for
    from trainer.runner import CurriculumRunner, StopRequested

    if rank.distributed:       # each rank its own layouts; rank 0 keeps the run's seed (and alone saves it)
        cfg = cfg.replace(seed=rank_seed(cfg.seed, rank))
    log_dir = rank_run_dir(run_dir, rank)
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    log_dir.mkdir(parents=True, exist_ok=True)
    if rank.main:
        save_json_atomic(run_dir / "train_config.json", cfg.to_json_dict())
    print(header(cfg, run_dir, resume_path, opts), flush=True)
    print(f"  learner: {device}" + (f" (rank {rank.rank} of {rank.world_size}, wind server {endpoint})"
                                     if rank.distributed else "") + "; "
          + describe_sim_workers(opts.sim_workers, cfg.num_envs, cfg.torch_threads), flush=True)
    if resume_path is not None and rank.main:   # iterations after the checkpoint run again: their old metrics go
        dropped = truncate_metrics(run_dir / "metrics.jsonl", int(checkpoint_meta(resume_path)["iteration"]))
        if dropped:
            print(f"resume: dropped {dropped} metrics line(s) after the checkpoint's iteration (they run again)")
    t_start = time.monotonic()
    deadline = None if opts.max_minutes is None else t_start + 60.0 * opts.max_minutes
    if opts.budget_minutes is not None:      # the run's budget: what its earlier parts spent counts
        spent_s = training_time_s(run_dir / "metrics.jsonl")
        print(f"budget: {spent_s / 60:.1f} of {opts.budget_minutes:g} training minutes spent", flush=True)
        end = t_start + 60.0 * opts.budget_minutes - spent_s
        deadline = end if deadline is None else min(deadline, end)
    remaining = opts.iterations
    if opts.budget_minutes is not None and deadline is not None and deadline <= t_start:
        remaining = 0                        # the budget is spent: nothing to train (an --export still exports)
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
                sim_wind = "none"
                pool_frac = float(cfg.sim_overrides.get("cfd_pool_env_fraction", 1.0))
                if (phase_needs_wind(phase) and cfg.sim_overrides.get("cfd_pool_file")
                        and cfg.wind.pool_fields == "openfoam"):
                    sim_wind = "cfd_pool"     # OpenFOAM fields from the pool file (all envs: no wind server)
                served = sim_wind != "cfd_pool" or pool_frac < 1.0     # some envs fly the wind server's fields
                if phase_needs_wind(phase) and (served or cfg.forecast.enabled):   # the forecast: always served
                    if link is None:
                        link = WindLink(cfg.wind.model, endpoint, cfg.wind.start_server,
                                        log_path=str(log_dir / "wind_server.log"),
                                        start_timeout_s=cfg.wind.server_start_timeout_s,
                                        request_timeout_s=cfg.wind.request_timeout_s,
                                        precision=cfg.wind.precision, outage_s=cfg.wind.outage_s).open()
                        print(f"wind: {cfg.wind.model} at {endpoint} "
                              f"({'started here' if link.started_server else 'already running'}), "
                              f"transfer {cfg.wind.transfer}")
                    if served:
                        wind_src = link.source(prefetch=cfg.wind.transfer == "prefetch")
                workers = sim_workers_for(opts.sim_workers, num_envs=cfg.num_envs, learner_threads=cfg.torch_threads,
                                          wind=phase_needs_wind(phase) or bool(cfg.sim_overrides.get("layout_file")))
                if cfg.forecast.enabled:
                    workers = 1                # the forecast is asked from the trainer's process
                sim_cfg = make_sim_config(cfg.num_envs, cfg.seed + done_its, task_for_phase(phase, 0, cfg.curriculum),
                                          wind_source=sim_wind, overrides=cfg.sim_overrides,
                                          forecast=cfg.forecast, **({"workers": workers} if workers > 1 else {}))
                forecaster = None
                if cfg.forecast.enabled:       # still air (phase 1): every report is calm, nothing is asked
                    forecaster = link.forecaster() if link is not None else calm_forecaster
                env = make_env(sim_cfg, wind=wind_src, shield=cfg.shield, forecaster=forecaster)
                try:
                    def apply_task(t: TaskConfig, e: DistrictVecEnv | ShieldedEnv = env) -> None:
                        e.set_task(_sim_task(t, cfg))

                    def wind_wait_s(s: Any = wind_src) -> float:
                        return float(getattr(s, "wait_s_total", 0.0)) if s else 0.0

                    runner = CurriculumRunner(env, cfg, log_dir, device=device, apply_task=apply_task,
                                              wind_wait_s=wind_wait_s,
                                              extra_json={"sim_config": json.loads(sim_cfg.to_json())})
                    if ckpt is not None:
                        runner.load(str(ckpt))
                    elif opts.quick and rank.main and not (run_dir / INITIAL).exists():
                        runner.save(str(run_dir / INITIAL))    # the untrained policy, for the before/after check
                    start_phase = runner.curriculum.phase

                    def should_stop(runner: CurriculumRunner = runner, start_phase: int = start_phase) -> bool:
                        if deadline is not None and time.monotonic() > deadline:
                            return True
                        if opts.stop_at_phase is not None and runner.curriculum.phase >= opts.stop_at_phase:
                            return True
                        return phase_needs_wind(runner.curriculum.phase) != phase_needs_wind(start_phase)

                    n = runner.train(left, stop=stop, progress=opts.progress, should_stop=should_stop)
                finally:
                    getattr(env, "close", lambda: None)()
                if remaining is not None:
                    remaining -= n
                ckpt = run_dir / LATEST
                if stop.flag:
                    code = 130
                    break
                if opts.stop_at_phase is not None and runner.curriculum.phase >= opts.stop_at_phase:
                    print(f"--stop-at-phase {opts.stop_at_phase}: stopped at iteration "
                          f"{runner.current_learning_iteration} (checkpoint {run_dir / LATEST})")
                    break
                if deadline is not None and time.monotonic() > deadline:
                    print(f"--max-minutes / --budget-minutes reached: stopped after iteration {runner.current_learning_iteration}; "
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
    if rank.main and (run_dir / LATEST).exists():
        meta = checkpoint_meta(run_dir / LATEST)
        print(_json_safe({"run_dir": str(run_dir), "iteration": meta["iteration"],
                          "phase": meta["curriculum"]["phase"], "wall_s": round(time.monotonic() - t_start, 1),
                          **{k: meta["metrics"].get(k) for k in ("success_rate", "window_success_rate",
                                                                  "collision_rate", "mean_reward")}}))
        if opts.quick and opts.iterations is None and (run_dir / INITIAL).exists() and code == 0:
            print(learning_check(run_dir, cfg))   # the full quick budget ran: how much did it learn?
        if opts.export:
            print(f"exported {export_policy(run_dir, FORECAST_POLICY_PATH if cfg.forecast.enabled else POLICY_PATH)}")
    return code


def _pool_share(cfg: TrainConfig) -> str:
    """Which envs fly the CFD pool, for the header."""
    f = float(cfg.sim_overrides.get("cfd_pool_env_fraction", 1.0))
    if cfg.wind.pool_fields == "service":
        return (f"{f:.0%} of the envs, flown in wind model {cfg.wind.model}'s fields of them, not the pool's "
                "OpenFOAM fields (a control)")
    if f >= 1.0:
        return "every env, in its OpenFOAM fields (no wind server)"
    return (f"{f:.0%} of the envs in its OpenFOAM fields, the rest in random layouts with wind model "
            f"{cfg.wind.model} ({cfg.wind.transfer})")


def _json_safe(d: dict[str, Any]) -> str:
    return json.dumps({k: (None if isinstance(v, float) and v != v else v) for k, v in d.items()})


def _sim_task(task: Any, cfg: TrainConfig) -> Any:
    from trainer.envs import sim_task

    return sim_task(task, cfg.sim_overrides.get("task_max_episode_s"))


def main(argv: list[str] | None = None, prog: str = PROG, auto_resume: bool = False) -> int:
    """Parse and check every flag and input file (no torch yet), then train; a bad one: one line, exit 2.
    ``auto_resume`` (``trainer.main``): a run directory that holds a checkpoint is resumed."""
    try:
        args = parse_args(argv, prog=prog)
        if auto_resume and not (args.resume or args.resume_from) and (default_run_dir(args) / LATEST).is_file():
            args.resume = True
            if not args.check_args:
                print(f"{default_run_dir(args) / LATEST} exists: resuming it")
        plan = plan_run(args)
    except SystemExit as e:          # argparse: --help (0) or its one-line error (2)
        return exit_code(e)
    except InputError as e:
        return report(e)
    if args.check_args:
        return 0
    return run(plan)


if __name__ == "__main__":
    sys.exit(main())
