"""The input checks of the training command line that need no torch: the run directory, the layout JSON, the CFD
pool, the simulator settings a config carries, and the translation of a config error into a line that names
the flag that set the value (or the checkpoint whose saved config holds it)."""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path

from protocol.bounds import BoundError
from protocol.cli import InputError
from trainer.config import TrainConfig

# config field (class, name) -> (flag, argparse dest): the flag that sets it
FIELD_FLAGS: dict[tuple[str, str], tuple[str, str]] = {
    ("TrainConfig", "num_envs"): ("--num-envs", "num_envs"),
    ("TrainConfig", "num_steps_per_env"): ("--steps-per-env", "steps_per_env"),
    ("TrainConfig", "seed"): ("--seed", "seed"),
    ("TrainConfig", "max_iterations"): ("--max-iterations", "max_iterations"),
    ("TrainConfig", "save_every"): ("--save-every", "save_every"),
    ("TrainConfig", "overlap_update"): ("--overlap-update", "overlap_update"),
    ("WindConfig", "model"): ("--wind-model", "wind_model"),
    ("WindConfig", "transfer"): ("--transfer", "transfer"),
    ("WindConfig", "pool_fields"): ("--cfd-pool-wind", "cfd_pool_wind"),
    ("ImitationConfig", "iterations"): ("--imitation-iterations", "imitation_iterations"),
    ("PPOConfig", "num_learning_epochs"): ("--ppo-epochs", "ppo_epochs"),
    ("PPOConfig", "num_mini_batches"): ("--num-envs", "num_envs"),
    ("ShieldConfig", "enabled"): ("--shield", "shield"),
    ("CurriculumConfig", "fixed_phase_iterations"): ("--phase-iterations", "phase_iterations"),
    ("CurriculumConfig", "advance_success"): ("--advance-success", "advance_success"),
    ("CurriculumConfig", "start_phase"): ("--start-phase", "start_phase"),
}
# SimConfig settings a training config carries (sim_overrides) -> (flag, dest)
SIM_FLAGS: dict[str, tuple[str, str]] = {
    "cfd_pool_env_fraction": ("--cfd-pool-fraction", "cfd_pool_fraction"),
    "cfd_pool": ("--cfd-pool", "cfd_pool"),
    "layout_file": ("--layout", "layout"),
    "perception": ("--perception", "perception"),
}


def _given(args: argparse.Namespace, dest: str) -> bool:
    return getattr(args, dest, None) not in (None, False)


def _shown(value: object) -> str:
    if isinstance(value, (tuple, list)):
        return ",".join(str(v) for v in value)
    return str(value)


def blame(e: ValueError, args: argparse.Namespace, source: str) -> InputError:
    """``e`` (from building the config) as one line naming the flag that set the value, else ``source`` (the
    checkpoint, --quick or the defaults) with the flag that would change it."""
    if isinstance(e, BoundError):
        flag, dest = FIELD_FLAGS.get((e.owner, e.name), ("", ""))
        if flag and _given(args, dest):
            return InputError(f"{flag} {_shown(getattr(args, dest))}: {e.owner}.{e.name} = {e.value!r}: expected "
                              f"{e.expected}")
        return InputError(f"{source}: {e}" + (f"; change it with {flag}" if flag else ""))
    text = str(e)
    for (_, name), (flag, dest) in FIELD_FLAGS.items():
        if _given(args, dest) and name in text:
            return InputError(f"{flag} {_shown(getattr(args, dest))}: {text}")
    return InputError(f"{source}: {text}")


def check_run_dir(run_dir: Path, flag: str) -> None:
    """The run directory is a directory, or can be made one (its nearest existing ancestor is a directory)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"{flag} {run_dir}: a file, not a directory; choose a directory for the run (it is made "
                         "if missing)")
    parent = run_dir
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{flag} {run_dir}: {parent} is a file, so the run directory cannot be made; choose "
                         "another --run-dir")


def check_layout(path: str, flag: str) -> None:
    """A layout JSON (docs/DESIGN.md) that ``protocol.layout.load_layout_file`` accepts."""
    from protocol.layout import LayoutError, load_layout_file

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{flag} {p}: a directory, not a layout JSON file (docs/DESIGN.md; e.g. "
                         "data/manhattan/manhattan.json)")
    try:
        load_layout_file(p)
    except LayoutError as e:
        raise InputError(f"{flag} {e}") from None
    except OSError as e:
        raise InputError(f"{flag} {p}: unreadable ({e.strerror or e})") from None


def check_cfd_pool(path: str, flag: str) -> str:
    """A CFD pool npz that ``sim_server.cfd_pool.CfdPool`` reads; returns its path as the config stores it."""
    from sim_server.cfd_pool import MAKE_POOL_HINT, CfdPool

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{flag} {p}: a directory, not a CFD pool npz; {MAKE_POOL_HINT}")
    if p.is_file() and not zipfile.is_zipfile(p):
        raise InputError(f"{flag} {p}: not an .npz archive; {MAKE_POOL_HINT}")
    try:
        return str(CfdPool(p).path)
    except (FileNotFoundError, ValueError) as e:
        text = str(e)
        for prefix in (f"CFD pool {p}: ", f"CFD pool {p} "):
            text = text.removeprefix(prefix)
        raise InputError(f"{flag} {p}: {text}") from None


def check_sim_overrides(cfg: TrainConfig, args: argparse.Namespace, source: str) -> None:
    """The simulator settings of the resolved config: the files a resumed run's config names still exist, and the
    simulator's own config accepts them (built without the simulator)."""
    from trainer.curriculum import task_for_phase
    from trainer.envs import make_sim_config

    ov = cfg.sim_overrides
    if ov.get("layout_file") and args.layout is None:
        check_layout(str(ov["layout_file"]), f"{source} layout_file:")
    if ov.get("cfd_pool_file") and args.cfd_pool is None:
        try:
            check_cfd_pool(str(ov["cfd_pool_file"]), f"{source} cfd_pool_file:")
        except InputError as e:
            raise InputError(f"{e}; or pass --cfd-pool off") from None
    try:
        make_sim_config(cfg.num_envs, cfg.seed, task_for_phase(cfg.curriculum.start_phase, 0, cfg.curriculum),
                        overrides=dict(ov))
    except (ValueError, TypeError) as e:
        text = str(e)
        for key, (flag, dest) in SIM_FLAGS.items():
            if _given(args, dest) and key in text:
                raise InputError(f"{flag} {_shown(getattr(args, dest))}: {text}") from None
        raise InputError(f"{source}: sim_overrides: {text}") from None
