"""Command line of ``python -m trainer.evaluate``: parsing into ``flight.config.EvalConfig`` and every input
check that needs no torch.

Everything here imports only the standard library, numpy, ``protocol`` and the configs, so a bad argument or file is
reported in well under 2 s, before the simulator, torch or a wind server start: one line that names the flag and
the file (``InputError``), exit status 2.
"""

from __future__ import annotations

import argparse
import math
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from flight.config import (
    PERCEPTION_CHOICES,
    PILOT_CHOICES,
    PRECISION_CHOICES,
    TRISTATE,
    WIND_CHOICES,
    EvalConfig,
)
from protocol.cli import OneLineParser
from protocol.dataclass_cli import add_dataclass_args, dataclass_from_args
from protocol.layout import DISTRICT_SIZE_M, WindCondition
from sim_server.outcomes import parse_outcomes

HELPS = {
    "checkpoint": "policy checkpoint written by trainer.train",
    "episodes": "episodes in all (split none:random:headwind 1:2:2)",
    "seed": "evaluation seed (layouts, start/target, wind draws)",
    "layout": "layout JSON (docs/DESIGN.md) flown in every episode",
    "wind_field": "npz with Ux, Uy (and dx_m) flown in every windy episode instead of asking the wind server",
    "wind": "wind source when no --wind-field is given",
    "out": "directory for eval.json and eval_traj_*.png",
    "num_envs": "vectorised envs (episodes are split over them)",
    "plots": "trajectory PNGs to write",
    "plot_outcomes": "plot only episodes with these outcomes, comma-separated (e.g. timeout,out_of_bounds): every "
                     "trajectory is kept in memory and the first --plots matching ones are drawn",
    "wind_endpoint": "zenoh endpoint of the wind server",
    "wind_precision": "arithmetic of the surrogate server this run starts (fp32: the same figures on every CPU)",
    "pilot": "expert: fly the privileged planning pilot (trainer/expert.py) as a reference instead; hybrid: the "
             "policy until it is stuck, then that planner (trainer/hybrid.py) in the field this run flies (the wind "
             "server's, or --wind-field's: the planner then knows the flown wind; benchmarks.pilots_cfd --hybrid "
             "plans in the surrogate and flies OpenFOAM's)",
    "map_filter": "K: the safety filter also respects the K nearest building footprints of the district's map "
                  "(ShieldConfig.map_keep), not only what the drone perceives; 0 = perception only",
    "shield": "the safety filter (trainer/shield.py): as the checkpoint's config says, or forced on/off",
    "escape": "the stuck recovery on top of the pilot (trainer/escape.py; needs the filter): as the checkpoint's "
              "config says (off unless trained with it), or forced on/off",
    "stochastic": "sample actions from the policy's Gaussian (seeded by --seed) instead of flying its mean",
    "max_episode_s": "time limit in s (default: the training one)",
    "feasibility": "replay every episode with the privileged planner (cached in runs/eval_cache) and report "
                   "success_rate_feasible: the policy's success on the episodes the planner wins",
    "perception": "the boxes the pilot (and the safety filter) sees: exact (oracle) or lifted from the front depth "
                  "camera's image (camera, the paper's sensing; ~10x slower); default: what the checkpoint was "
                  "trained with",
    "workers": "simulator worker processes (> 1 only with a local wind: --wind none|uniform or --wind-field)",
    "forecast_error": "DEG,PCT: for a pilot that reads the forecast, the weather report's inlet error (direction in "
                      "deg, speed in %%, signs drawn per episode); default: the checkpoint's training setting",
    "device": "where the policy runs (auto, cpu, cuda or cuda:N; the simulator stays on the CPU); cpu gives the "
              "same figures on every machine, and the 87-value network at these batch sizes is no faster on a GPU",
}
CHOICES: dict[str, Iterable[Any]] = {"wind": WIND_CHOICES, "wind_precision": PRECISION_CHOICES, "pilot": PILOT_CHOICES, "shield": TRISTATE,
           "escape": TRISTATE, "perception": PERCEPTION_CHOICES}


class InputError(ValueError):
    """A command-line argument or input file is wrong; the message names the flag (and the file)."""


def build_parser() -> argparse.ArgumentParser:
    """The flags of ``EvalConfig``'s fields (``protocol.dataclass_cli``), with their defaults."""
    ap = OneLineParser(
        prog="python -m trainer.evaluate", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Evaluate a WindSAR pilot on unseen districts in the full phase-4 wind; prints one JSON line "
                    "last (docs/DESIGN.md, command 2).")
    from protocol.device import parse_device

    add_dataclass_args(ap, EvalConfig, helps=HELPS, choices=CHOICES, types={"device": parse_device})
    return ap


def parse_config(argv: list[str] | None) -> EvalConfig:
    """``argv`` -> ``EvalConfig`` (argparse exits 2 on a malformed flag)."""
    return dataclass_from_args(EvalConfig, build_parser().parse_args(argv))


def check_checkpoint(path: str) -> None:
    """A policy checkpoint: an existing, non-empty torch zip archive whose pickle names ``train_config`` and
    ``actor_state_dict`` (read as bytes, nothing is unpickled here)."""
    p = Path(path)
    hint = "train one (python -m trainer.main) or pass --checkpoint checkpoints/policy.pt"
    if not p.is_file():
        raise InputError(f"--checkpoint {p}: no such file; {hint}")
    if p.stat().st_size == 0:
        raise InputError(f"--checkpoint {p}: the file is empty (an interrupted copy?); {hint}")
    if not zipfile.is_zipfile(p):
        raise InputError(f"--checkpoint {p}: not a torch checkpoint (torch.save writes a zip archive); {hint}")
    with zipfile.ZipFile(p) as z:
        pkl = [n for n in z.namelist() if n.endswith("/data.pkl") or n == "data.pkl"]
        blob = z.read(pkl[0]) if pkl else b""
        if b"train_config" not in blob or b"actor_state_dict" not in blob:
            raise InputError(f"--checkpoint {p}: a torch file, but not a policy written by trainer.train (no "
                             f"train_config; a wind surrogate checkpoint?); {hint}")


def check_wind_field(path: str) -> None:
    """An npz with square, equal-shaped, finite float ``Ux`` and ``Uy`` (and a positive ``dx_m`` when present)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--wind-field {p}: no such file; give an npz with Ux, Uy, dx_m (e.g. OpenFOAM output of "
                         "python -m wind_server.cfd)")
    if not zipfile.is_zipfile(p):
        raise InputError(f"--wind-field {p}: not an .npz archive; expected an npz with Ux, Uy (float, N x N, m/s) "
                         "and dx_m")
    try:
        with np.load(p, allow_pickle=False) as d:
            keys = set(d.files)
            missing = {"Ux", "Uy"} - keys
            if missing:
                raise InputError(f"--wind-field {p}: missing {sorted(missing)} (has {sorted(keys)}); expected Ux, Uy "
                                 "(float, N x N, m/s) and dx_m")
            ux, uy = d["Ux"], d["Uy"]
            dx = float(d["dx_m"]) if "dx_m" in keys else None
    except InputError:
        raise
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
        kind = "holds pickled objects (not loaded: unsafe)" if "pickle" in str(e) else "is not a readable .npz"
        raise InputError(f"--wind-field {p}: {kind}; expected an npz with Ux, Uy (float, N x N, m/s) and dx_m"
                         ) from None
    from protocol.schemas import FieldFileError, check_field_arrays

    n = ux.shape[0] if ux.ndim >= 1 and ux.shape[0] > 0 else 1
    try:
        check_field_arrays(ux, uy, dx if dx is not None else DISTRICT_SIZE_M / n, f"--wind-field {p}")
    except FieldFileError as e:
        raise InputError(str(e)) from None


def validate_inputs(args: EvalConfig) -> None:
    """Every check that needs no torch and no simulator; raises InputError naming the flag (and file)."""
    from protocol.layout import LayoutError, load_layout_file

    if args.episodes < 1:
        raise InputError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.num_envs < 1:
        raise InputError(f"--num-envs: must be >= 1, got {args.num_envs}")
    if args.plots < 0:
        raise InputError(f"--plots: must be >= 0, got {args.plots}")
    if args.max_episode_s is not None and not (math.isfinite(args.max_episode_s) and args.max_episode_s > 0):
        raise InputError(f"--max-episode-s: must be a positive number of seconds, got {args.max_episode_s}")
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    from protocol.device import DeviceError, is_cuda, resolve_device

    if is_cuda(args.device):
        try:
            resolve_device(args.device)
        except DeviceError as e:
            raise InputError(str(e)) from None
    if args.workers > 1 and args.wind_field is None and args.wind in ("surrogate", "analytic"):
        raise InputError(f"--workers {args.workers}: the {args.wind} wind server reaches one process only; use "
                         "--workers 1, or a local wind (--wind none|uniform, or --wind-field FILE)")
    if args.stochastic and args.pilot != "policy":
        raise InputError(f"--stochastic samples the policy's actions; it does not apply to --pilot {args.pilot}")
    if args.pilot == "hybrid" and args.escape == "on":
        raise InputError("--pilot hybrid hands a stuck drone to the planner; the stuck recovery (--escape on) would "
                         "fly it instead: choose one")
    if args.map_filter < 0:
        raise InputError(f"--map-filter: must be >= 0 footprints, got {args.map_filter}")
    if args.map_filter and (args.shield == "off" or (args.pilot == "expert" and args.shield != "on")):
        raise InputError("--map-filter adds the map's footprints to the safety filter, which this run flies without: "
                         "drop --shield off (the planner: add --shield on)")
    try:
        parse_outcomes(args.plot_outcomes)
    except ValueError as e:
        raise InputError(str(e)) from None
    if args.pilot != "expert":
        check_checkpoint(args.checkpoint)
    if args.layout is not None:
        try:
            load_layout_file(args.layout)
        except LayoutError as e:
            raise InputError(f"--layout {e}") from None
    if args.wind_field is not None:
        check_wind_field(args.wind_field)
    check_forecast(args)


def reads_forecast(checkpoint: str) -> bool:
    """Whether a policy checkpoint reads the forecast observation (its saved TrainConfig.forecast), without torch."""
    from trainer.checkpoint_peek import PeekError, peek_checkpoint

    try:
        return bool(((peek_checkpoint(checkpoint).get("train_config") or {}).get("forecast") or {}).get("enabled"))
    except PeekError:
        return False


def field_inlet(wind_field: str, layout: str | None) -> WindCondition | None:
    """The inlet wind a field file was made for: its ``meta_json`` (``angle_deg``, ``speed_ms``), else the
    ``wind`` of the layout JSON flown with it, else None."""
    from protocol.layout import load_layout_file
    from protocol.schemas import WindField

    w = WindField.from_npz(wind_field).wind
    if w is None and layout is not None:
        w = load_layout_file(layout)[1]
    return w


def check_forecast(args: EvalConfig) -> None:
    """A forecast pilot gets its forecast from the wind server for the weather report of the inlet it flies: the
    inlet must be known (a --wind-field names it in its meta_json) and one simulator process asks for it."""
    from sim_server.forecast import parse_forecast_error

    if args.forecast_error is not None:
        try:
            parse_forecast_error(args.forecast_error)
        except ValueError as e:
            raise InputError(f"--forecast-error {e}") from None
    forecast = args.pilot != "expert" and reads_forecast(args.checkpoint)
    if args.forecast_error is not None and not forecast:
        raise InputError(f"--forecast-error: {args.checkpoint} reads no forecast (a paper-87 pilot); drop the flag")
    if not forecast:
        return
    if args.pilot == "hybrid":
        raise InputError("--pilot hybrid: a forecast-reading pilot flies alone; use --pilot policy")
    if args.workers > 1:
        raise InputError(f"--workers {args.workers}: a forecast pilot's forecast is asked from this process; use "
                         "--workers 1")
    if args.wind_field is not None:
        if field_inlet(args.wind_field, args.layout) is None:
            raise InputError(f"--wind-field {args.wind_field}: names no inlet wind (meta_json angle_deg, speed_ms; "
                             "nor has the --layout JSON a 'wind'), so there is no weather report to forecast from; "
                             f"the pilot {args.checkpoint} reads a forecast")
