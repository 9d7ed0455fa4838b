"""The command line of ``python -m trainer.train`` / ``python -m trainer.main``: its flags, and the training config
they resolve to (a new run's defaults, or a resumed checkpoint's own settings with only the given flags changed).

Nothing here imports torch or builds the simulator: every flag is parsed against the bounds declared on the
config fields (``protocol.bounds``), and ``resolve_config`` checks the resolved config and every input file
(``trainer.train_checks``) before the training machinery loads. A bad flag or file is one line on stderr naming
the flag, the value and what is expected, exit status 2 (``protocol.cli``).
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol.bounds import flag_parser, setting
from protocol.cli import InputError, OneLineParser
from protocol.config import DEFAULT_ENDPOINT, ENDPOINT_EXPECTED, endpoint_problem
from protocol.device import DEVICE_EXPECTED, DeviceError, device_problem, is_cuda, resolve_device
from sim_server.forecast import parse_forecast_error
from trainer.checkpoint_peek import LATEST, PeekError, peek_checkpoint
from trainer.config import (
    TRANSFERS,
    WIND_MODELS,
    CurriculumConfig,
    ImitationConfig,
    PPOConfig,
    TrainConfig,
    WindConfig,
    quick_config,
)
from trainer.placement import SIM_WORKERS_EXPECTED, sim_workers_problem
from trainer.train_checks import blame, check_cfd_pool, check_layout, check_run_dir, check_sim_overrides

POLICY_PATH = "checkpoints/policy.pt"
FORECAST_POLICY_PATH = "checkpoints/policy_forecast.pt"   # --export of a forecast-observation run
PROG = "python -m trainer.train"


@dataclass(frozen=True)
class RunOptions:
    """The options of one invocation that the saved config does not hold."""

    iterations: int | None = setting(None, ge=1, help="iterations in this invocation (default: to the config's "
                                                      "max_iterations)")
    max_minutes: float | None = setting(None, gt=0, help="stop cleanly (checkpoint) after this long")
    budget_minutes: float | None = setting(
        None, gt=0, help="stop cleanly once the RUN's training time (collect + update, summed over the "
                         "metrics log of every resumed part) reaches this: a resumed run continues the same budget")
    wind_endpoint: str = setting(DEFAULT_ENDPOINT, check=endpoint_problem, expect=ENDPOINT_EXPECTED,
                                 help="zenoh endpoint of the wind server")
    cfd_pool_fraction: float | None = setting(
        None, gt=0, le=1, help="with --cfd-pool: the share of the envs flown in the pool's OpenFOAM fields (default "
                               "1: all); the others fly random layouts in the wind service's fields beside them")
    quick: bool = False                  # the quick setting: also save the untrained policy and run the check
    stop_at_phase: int | None = setting(None, ge=2, le=4, help="stop cleanly once the curriculum reaches it")
    progress: bool = True                # the tqdm bar
    export: bool = False                 # copy the final checkpoint to POLICY_PATH (FORECAST_POLICY_PATH)
    device: str = setting("auto", check=device_problem, expect=DEVICE_EXPECTED,
                          help="where the learner runs (rsl-rl's PPO, the DAgger update, the policy in the "
                               "rollout): auto = the first GPU torch sees, else the CPU; the simulator stays on "
                               "the CPU")
    sim_workers: str = setting("auto", check=sim_workers_problem, expect=SIM_WORKERS_EXPECTED,
                               help="simulator processes in the still-air phase: auto = from the cores left beside "
                                    "the learner (trainer/placement.py; 1 on 2 cores), or N")


@dataclass(frozen=True)
class TrainPlan:
    """One checked training invocation: the config it trains, where, the checkpoint it resumes (None: a new run)
    and the options of this invocation. ``plan_run`` builds it from the command line; ``trainer.train.run``
    takes it, so nothing past the CLI reads an argparse Namespace."""

    cfg: TrainConfig
    run_dir: Path
    resume_path: Path | None
    options: RunOptions


def _forecast_error(text: str) -> tuple[float, float]:
    try:
        return parse_forecast_error(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    ap = OneLineParser(prog=prog, description="Train the WindSAR PPO-LSTM policy (4-phase curriculum).")
    ap.add_argument("--quick", action="store_true", help="small setting that shows learning in a few minutes")
    ap.add_argument("--resume", action="store_true", help="continue <run-dir>/latest.pt (or --resume-from)")
    ap.add_argument("--resume-from", default=None, help="checkpoint to continue from, e.g. checkpoints/policy.pt")
    ap.add_argument("--run-dir", default=None, help="run directory (default runs/train, runs/quick for --quick)")
    ap.add_argument("--transfer", choices=TRANSFERS, default=None)
    ap.add_argument("--wind-model", choices=WIND_MODELS, default=None,
                    help="the wind server's --model (analytic: no surrogate checkpoint needed)")
    ap.add_argument("--wind-endpoint", default=DEFAULT_ENDPOINT, type=flag_parser(RunOptions, "wind_endpoint"),
                    help="zenoh endpoint of the wind server")
    ap.add_argument("--no-start-server", action="store_true", help="never start a wind server; need a running one")
    ap.add_argument("--iterations", type=flag_parser(RunOptions, "iterations"), default=None,
                    help="iterations in this invocation (default: to the config's max_iterations)")
    ap.add_argument("--max-iterations", type=flag_parser(TrainConfig, "max_iterations"), default=None,
                    help="raise (or lower) the config's max_iterations, e.g. to continue a finished run")
    ap.add_argument("--max-minutes", type=flag_parser(RunOptions, "max_minutes"), default=None,
                    help="stop cleanly (checkpoint) after this long")
    ap.add_argument("--budget-minutes", type=flag_parser(RunOptions, "budget_minutes"), default=None,
                    help="stop cleanly once the run's training time, summed over its resumed parts, reaches this")
    ap.add_argument("--num-envs", type=flag_parser(TrainConfig, "num_envs"), default=None)
    ap.add_argument("--steps-per-env", type=flag_parser(TrainConfig, "num_steps_per_env"), default=None)
    ap.add_argument("--seed", type=flag_parser(TrainConfig, "seed"), default=None)
    ap.add_argument("--save-every", type=flag_parser(TrainConfig, "save_every"), default=None,
                    help="iterations between checkpoints (default: config)")
    ap.add_argument("--layout", default=None,
                    help="layout JSON (DESIGN.md) flown in every episode instead of random districts, e.g. a street "
                         "grid (python -m protocol.street_grid)")
    ap.add_argument("--stop-at-phase", type=int, choices=(2, 3, 4), default=None,
                    help="stop cleanly (checkpoint) as soon as the curriculum reaches this phase, e.g. 2 for a "
                         "phase-1 checkpoint that several runs continue from (benchmarks.fig12)")
    ap.add_argument("--phase-iterations", default=None,
                    type=flag_parser(CurriculumConfig, "fixed_phase_iterations", lengths=(3,)),
                    help="N1,N2,N3: a fixed schedule (phase k lasts Nk iterations) instead of the success "
                         "thresholds; also applies to a resumed run")
    ap.add_argument("--advance-success", default=None, type=flag_parser(CurriculumConfig, "advance_success"),
                    help="A,B,C: success thresholds for phases 1->2, 2->3, 3->4 over the curriculum window; also "
                         "applies to a resumed run (which otherwise keeps its checkpoint's thresholds)")
    ap.add_argument("--start-phase", type=int, choices=(1, 2, 3, 4), default=None)
    ap.add_argument("--imitation-iterations", type=flag_parser(ImitationConfig, "iterations"), default=None,
                    help="DAgger warm-start iterations before PPO (new runs; 0 = pure PPO as in the paper)")
    ap.add_argument("--shield", choices=("on", "off"), default=None,
                    help="the safety filter of trainer/shield.py (default: the config's / the checkpoint's)")
    ap.add_argument("--overlap-update", action=argparse.BooleanOptionalAction, default=None,
                    help="run each PPO update on a second thread during the next rollout (trainer/overlap.py; "
                         "one update of policy lag; default: the config's)")
    ap.add_argument("--perception", choices=("oracle", "camera"), default=None,
                    help="the boxes the policy sees: exact (oracle, the default) or from the front depth camera "
                         "(camera: the paper's sensing, ~10x slower per step)")
    ap.add_argument("--observation", choices=("paper87", "forecast"), default=None,
                    help="what the pilot reads (new runs; a resumed run keeps its checkpoint's): the paper's 87 values "
                         "(default), or beside them the forecast block: the wind server's forecast for a weather "
                         "report of the inlet, the map's occupancy around the drone and the felt wind "
                         "(sim_server/forecast.py)")
    ap.add_argument("--residual-command", action=argparse.BooleanOptionalAction, default=None,
                    help="with --observation forecast: the pilot's action is the map planner's command (the "
                         "forecast's route block) plus its learned correction (ModelConfig.residual_command)")
    ap.add_argument("--privileged-critic", action=argparse.BooleanOptionalAction, default=None,
                    help="with --observation forecast: the critic also reads the wind FLOWN on the forecast's patch "
                         "(ForecastConfig.true_patch; the pilot never does)")
    ap.add_argument("--aux-wind", type=flag_parser(ImitationConfig, "aux_wind_weight"), default=None, metavar="W",
                    help="DAgger's auxiliary loss weight: the pilot's memory predicts the true wind at the drone "
                         "(ImitationConfig.aux_wind_weight; 0 off)")
    ap.add_argument("--teacher", choices=("truth", "forecast"), default=None,
                    help="DAgger's teacher: the planner in the field flown (truth, default) or in the forecast the "
                         "student reads, correcting for the true local wind (forecast; needs --observation forecast)")
    ap.add_argument("--forecast-error", default=None, type=_forecast_error, metavar="DEG,PCT",
                    help="with --observation forecast: the weather report's inlet error, direction (deg) and speed "
                         "(%%), the signs drawn per episode (default 10,15)")
    ap.add_argument("--cfd-pool", default=None,
                    help="fly the wind phases in the OpenFOAM fields of this pool of CFD cases instead of the wind "
                         "service (python -m wind_server.data.pool --split train --out runs/cfd_pool/train.npz; "
                         "its layouts, each at 8 directions); 'off' drops a resumed run's pool")
    ap.add_argument("--cfd-pool-wind", choices=("openfoam", "service"), default=None,
                    help="with --cfd-pool: fly the pool's OpenFOAM fields (default) or the wind service's fields "
                         "of the same layouts and directions (a control: the pool's layouts without its CFD)")
    ap.add_argument("--cfd-pool-fraction", type=flag_parser(RunOptions, "cfd_pool_fraction"), default=None,
                    help="with --cfd-pool: the share of the envs flown in the pool's OpenFOAM fields (default 1: "
                         "all); the others fly random layouts in the wind service's fields beside them")
    ap.add_argument("--ppo-epochs", type=flag_parser(PPOConfig, "num_learning_epochs"), default=None,
                    help="PPO epochs over each rollout (default: the config's; benchmarks.train_speed: 2 of 4 "
                         "is 1.5x the samples/s)")
    ap.add_argument("--export", action="store_true", help=f"copy the final checkpoint to {POLICY_PATH}")
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar (logs only)")
    ap.add_argument("--device", default="auto", type=flag_parser(RunOptions, "device"), metavar="auto|cpu|cuda[:N]",
                    help="where the learner runs: auto = the first GPU torch sees, else the CPU (default auto); "
                         "the simulator stays on the CPU; under torchrun each rank takes cuda:LOCAL_RANK")
    ap.add_argument("--sim-workers", default="auto", type=flag_parser(RunOptions, "sim_workers"),
                    metavar="auto|N", help="simulator worker processes in the still-air phase (default auto: from "
                                           "the cores left beside the learner, 1 on 2 cores; trainer/placement.py)")
    ap.add_argument("--check-args", action="store_true",
                    help="check every flag and input file (layout, checkpoint, CFD pool, run directory) and the "
                         "config they resolve to, then exit: 0, or 2 with one line naming the flag; nothing "
                         "starts (scripts/up.sh runs this before it starts the wind server)")
    return ap


def parse_args(argv: list[str] | None, prog: str = PROG) -> argparse.Namespace:
    return build_parser(prog).parse_args(argv)


def plan_run(args: argparse.Namespace) -> TrainPlan:
    """The parsed command line as a checked ``TrainPlan``; raises ``InputError`` naming the flag."""
    cfg, run_dir, resume_path = resolve_config(args)
    if is_cuda(args.device):             # refuse a GPU that is not there now; auto / cpu resolve in run()
        try:
            resolve_device(args.device)
        except DeviceError as e:
            raise InputError(str(e)) from None
    opts = RunOptions(iterations=args.iterations, max_minutes=args.max_minutes, budget_minutes=args.budget_minutes,
                      wind_endpoint=args.wind_endpoint,
                      cfd_pool_fraction=args.cfd_pool_fraction, quick=bool(args.quick),
                      stop_at_phase=args.stop_at_phase, progress=not args.no_progress, export=bool(args.export),
                      device=args.device, sim_workers=str(args.sim_workers).strip().lower())
    return TrainPlan(cfg, run_dir, resume_path, opts)


def default_run_dir(args: argparse.Namespace) -> Path:
    return Path(args.run_dir or ("runs/quick" if args.quick else "runs/train"))


def resolve_config(args: argparse.Namespace) -> tuple[TrainConfig, Path, Path | None]:
    """(config, run_dir, checkpoint to resume or None), every input checked; raises ``InputError`` naming the
    flag (or the checkpoint whose config is wrong)."""
    run_dir = default_run_dir(args)
    check_run_dir(run_dir, "--run-dir" if args.run_dir else ("--quick" if args.quick else "the default run dir"))
    resume_path: Path | None = None
    if args.resume or args.resume_from:
        flag = "--resume-from" if args.resume_from else "--resume"
        resume_path = Path(args.resume_from) if args.resume_from else run_dir / LATEST
        if not resume_path.is_file() and not resume_path.is_dir() and flag == "--resume":
            raise InputError(f"--resume: no checkpoint at {resume_path}; train without --resume first")
        try:
            meta = peek_checkpoint(resume_path)
        except PeekError as e:
            raise InputError(f"{flag} {e}") from None
        source = f"{flag} {resume_path}: its train_config"
        try:
            cfg = TrainConfig.from_json_dict(meta["train_config"])
        except (ValueError, TypeError) as e:
            raise InputError(f"{source}: {e}") from None
    else:
        if (run_dir / LATEST).exists():
            raise InputError(f"{run_dir / LATEST} exists; pass --resume to continue it or choose a new --run-dir")
        source = "--quick" if args.quick else "the default config"
        cfg = quick_config(str(run_dir)) if args.quick else TrainConfig(run_dir=str(run_dir))
    try:
        cfg = cfg.replace(**_changes(args, cfg, resume_path))
    except ValueError as e:
        if isinstance(e, InputError):
            raise
        raise blame(e, args, source) from None
    check_sim_overrides(cfg, args, source)
    return cfg, run_dir, resume_path


def _changes(args: argparse.Namespace, cfg: TrainConfig, resume_path: Path | None) -> dict[str, Any]:
    """The config fields the given flags change (values already checked by their flag parsers)."""
    changes: dict[str, Any] = {"run_dir": str(default_run_dir(args))}
    for flag_dest, name in (("num_envs", "num_envs"), ("steps_per_env", "num_steps_per_env"), ("seed", "seed"),
                            ("max_iterations", "max_iterations"), ("save_every", "save_every")):
        if getattr(args, flag_dest) is not None:
            changes[name] = getattr(args, flag_dest)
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
    if args.teacher is not None:
        changes["imitation"] = dataclasses.replace(changes.get("imitation", cfg.imitation), teacher=args.teacher)
    if args.aux_wind is not None:
        if resume_path is not None and (args.aux_wind > 0) != (cfg.imitation.aux_wind_weight > 0):
            raise InputError("--aux-wind adds or removes the pilot's auxiliary probe; a resumed run keeps its "
                             "checkpoint's network; give a weight of the same kind or start a new run")
        changes["imitation"] = dataclasses.replace(changes.get("imitation", cfg.imitation),
                                                   aux_wind_weight=float(args.aux_wind))
    fc = cfg.forecast
    if args.observation is not None and resume_path is None:
        fc = dataclasses.replace(fc, enabled=args.observation == "forecast")
    if args.forecast_error is not None:
        if not fc.enabled:
            raise InputError("--forecast-error: the run reads no forecast; add --observation forecast")
        fc = dataclasses.replace(fc, error_deg=args.forecast_error[0], error_pct=args.forecast_error[1])
    if args.privileged_critic is not None:
        if resume_path is not None and bool(args.privileged_critic) != fc.true_patch:
            raise InputError("--privileged-critic changes the critic; a resumed run keeps its checkpoint's "
                             f"(true_patch={fc.true_patch}); drop the flag or start a new run")
        if not fc.enabled:
            raise InputError("--privileged-critic: the run reads no forecast; add --observation forecast")
        fc = dataclasses.replace(fc, true_patch=bool(args.privileged_critic))
    changes["forecast"] = fc
    if args.residual_command is not None:
        if resume_path is not None and bool(args.residual_command) != cfg.model.residual_command:
            raise InputError("--residual-command changes the network; a resumed run keeps its checkpoint's "
                             f"(residual_command={cfg.model.residual_command}); drop the flag or start a new run")
        changes["model"] = dataclasses.replace(cfg.model, residual_command=bool(args.residual_command))
    ov = dict(cfg.sim_overrides)
    if args.perception is not None:
        ov["perception"] = {**dict(ov.get("perception") or {}), "mode": args.perception}
    if args.cfd_pool is not None:
        ov.pop("cfd_pool_file", None)
        if args.cfd_pool != "off":
            if args.layout is not None:
                raise InputError("--cfd-pool draws the layouts from the pool; drop --layout")
            ov["cfd_pool_file"] = check_cfd_pool(args.cfd_pool, "--cfd-pool")
        else:
            ov.pop("cfd_pool_env_fraction", None)
    if args.cfd_pool_fraction is not None:
        if not ov.get("cfd_pool_file"):
            raise InputError("--cfd-pool-fraction needs --cfd-pool FILE (or a resumed run with a pool)")
        ov["cfd_pool_env_fraction"] = float(args.cfd_pool_fraction)
    if args.layout is not None:
        check_layout(args.layout, "--layout")
        ov["layout_file"] = str(args.layout)
    changes["sim_overrides"] = ov
    if args.ppo_epochs is not None:
        changes["ppo"] = dataclasses.replace(cfg.ppo, num_learning_epochs=args.ppo_epochs)
    if args.overlap_update is not None:
        changes["overlap_update"] = bool(args.overlap_update)
    if args.shield is not None:
        changes["shield"] = dataclasses.replace(cfg.shield, enabled=args.shield == "on")
    cur = cfg.curriculum
    if args.phase_iterations is not None:
        cur = dataclasses.replace(cur, fixed_phase_iterations=tuple(args.phase_iterations))
    if args.advance_success is not None:
        cur = dataclasses.replace(cur, advance_success=tuple(args.advance_success))
    if args.start_phase is not None and resume_path is None:
        cur = dataclasses.replace(cur, start_phase=args.start_phase)
    changes["curriculum"] = cur
    return changes
