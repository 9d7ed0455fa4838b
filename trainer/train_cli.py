"""The command line of ``python -m trainer.train``: its flags, and the training config they resolve to (a new
run's defaults, or a resumed checkpoint's own settings with only the given flags changed)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from trainer.checkpoint import CheckpointError, checkpoint_meta
from trainer.config import TrainConfig, WindConfig, quick_config
from trainer.envs import DEFAULT_ENDPOINT
from trainer.runner import LATEST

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
    ap.add_argument("--cfd-pool", default=None,
                    help="fly the wind phases in the OpenFOAM fields of this pool of CFD cases instead of the wind "
                         "service (python -m wind_server.data.pool --split train --out runs/cfd_pool/train.npz; "
                         "its layouts, each at 8 directions); 'off' drops a resumed run's pool")
    ap.add_argument("--cfd-pool-wind", choices=("openfoam", "service"), default=None,
                    help="with --cfd-pool: fly the pool's OpenFOAM fields (default) or the wind service's fields "
                         "of the same layouts and directions (a control: the pool's layouts without its CFD)")
    ap.add_argument("--cfd-pool-fraction", type=float, default=None,
                    help="with --cfd-pool: the share of the envs flown in the pool's OpenFOAM fields (default 1: "
                         "all); the others fly random layouts in the wind service's fields beside them")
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
    if args.cfd_pool_wind is not None:
        wind = dataclasses.replace(wind, pool_fields=args.cfd_pool_wind)
    changes["wind"] = wind
    if args.imitation_iterations is not None:
        changes["imitation"] = dataclasses.replace(cfg.imitation, iterations=args.imitation_iterations)
    if args.perception is not None:
        ov = dict(changes.get("sim_overrides", cfg.sim_overrides))
        ov["perception"] = {**dict(ov.get("perception") or {}), "mode": args.perception}
        changes["sim_overrides"] = ov
    if args.cfd_pool is not None:
        ov = {k: v for k, v in changes.get("sim_overrides", cfg.sim_overrides).items() if k != "cfd_pool_file"}
        if args.cfd_pool != "off":
            if args.layout is not None:
                raise SystemExit("error: --cfd-pool draws the layouts from the pool; drop --layout")
            from sim_server.cfd_pool import CfdPool

            try:
                pool = CfdPool(args.cfd_pool)
            except (FileNotFoundError, ValueError) as e:
                raise SystemExit(f"error: --cfd-pool: {e}") from None
            ov["cfd_pool_file"] = str(pool.path)
        else:
            ov.pop("cfd_pool_env_fraction", None)
        changes["sim_overrides"] = ov
    if args.cfd_pool_fraction is not None:
        ov = dict(changes.get("sim_overrides", cfg.sim_overrides))
        if not ov.get("cfd_pool_file"):
            raise SystemExit("error: --cfd-pool-fraction needs --cfd-pool FILE (or a resumed run with a pool)")
        if not 0.0 < args.cfd_pool_fraction <= 1.0:
            raise SystemExit(f"error: --cfd-pool-fraction: must be in (0, 1], got {args.cfd_pool_fraction}")
        ov["cfd_pool_env_fraction"] = float(args.cfd_pool_fraction)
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
