"""CLI of the OpenFOAM ground-truth generator.

    python -m wind_server.cfd generate --out data/cfd/openfoam-urans-128 --seeds 2000:2400 --workers 1
        [--n 128] [--speed 5] [--steps-scale 1.0] [--work-dir DIR] [--tag gen] [--keep-cases]
    python -m wind_server.cfd layout data/manhattan/manhattan.json --out data/manhattan/cfd [--cases nw_5ms,se_10ms]
    python -m wind_server.cfd reproduce CASE.npz [CASE.npz ...] [--results results/cfd_reproduction.json]
    python -m wind_server.cfd check        # is OpenFOAM installed?

Exit status: 0 on success, 1 when any case failed, 2 on bad arguments or a missing OpenFOAM install.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import time
import zipfile
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from protocol.bounds import flag_parser, number
from protocol.cli import InputError, OneLineParser, exit_code, report

from .config import CfdConfig
from .generate import (
    DEFAULT_WORK_ROOT,
    LAYOUT_KINDS,
    SHARED_SEEDS,
    case_name,
    generate_layout_case,
    reproduce,
)
from .runner import CfdError, OpenFoamMissingError, check_openfoam
from .sweep import EXECUTORS, SWEEP_LOG, CaseJob, SweepConfig, run_sweep


def _parse_seeds(text: str) -> list[int]:
    try:
        if ":" in text:
            a, b = (int(v) for v in text.split(":", 1))
            seeds = list(range(a, b))
        else:
            seeds = [int(v) for v in text.split(",") if v]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B (half-open) or a comma list of seeds >= 0, got {text!r}"
                                         ) from None
    if not seeds:
        raise argparse.ArgumentTypeError(f"{text!r} selects no seed; expected A:B with B > A, or a comma list")
    if min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"expected seeds >= 0, got {text!r}")
    return seeds


def _partition(text: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_.,-]*", text):
        raise argparse.ArgumentTypeError(f"expected a Slurm partition name (letters, digits, '_', '-', '.', ','), "
                                         f"got {text!r}")
    return text


def _tag(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a non-empty tag (stored in meta_json), got ''")
    return text


# the generator settings every subcommand takes: flag -> CfdConfig field (type, bounds, default, help from there)
CFD_FLAGS = {"--n": "n", "--speed": "speed_ms", "--steps-scale": "steps_scale", "--fidelity": "fidelity",
             "--steady-max-iters": "steady_max_iters"}


def _check_dir(path: str, flag: str) -> None:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{flag} {p}: a file, not a directory; choose a directory (it is made if missing)")


def check_inputs(args: argparse.Namespace) -> None:
    """The files and folders a subcommand names, before OpenFOAM is looked for; raises InputError naming the flag."""
    if args.cmd == "check":
        return
    _check_dir(args.work_dir, "--work-dir")
    if args.cmd in ("generate", "layout"):
        _check_dir(args.out, "--out")
    if args.cmd == "generate" and args.submitit_dir:
        _check_dir(args.submitit_dir, "--submitit-dir")
    if args.cmd == "reproduce":
        for c in args.cases:
            p = Path(c)
            if not p.is_file():
                raise InputError(f"cases: {p}: no such case file" + (" (a directory)" if p.is_dir() else "")
                                 + "; give case npz files, e.g. data/cfd/openfoam-urans-128/case_0001000.npz")
            if not zipfile.is_zipfile(p):
                raise InputError(f"cases: {p}: not an .npz archive; give case npz files written by the generator")
        if Path(args.results).is_dir():
            raise InputError(f"--results {args.results}: a directory; give the JSON file to write")
        if args.save_dir:
            _check_dir(args.save_dir, "--save-dir")
    if args.cmd == "layout":
        from protocol.layout import LayoutError, load_layout_file

        if Path(args.layout).is_dir():
            raise InputError(f"layout: {args.layout}: a directory, not a layout JSON file")
        try:
            load_layout_file(args.layout)
        except LayoutError as e:
            raise InputError(f"layout: {e}") from None
        if args.cases is not None and not [c for c in args.cases.split(",") if c.strip()]:
            raise InputError(f"--cases {args.cases!r}: expected a comma list of case names")


def _cfg(args: argparse.Namespace) -> CfdConfig:
    return CfdConfig(n=args.n, speed_ms=args.speed, steps_scale=args.steps_scale, fidelity=args.fidelity,
                     steady_max_iters=args.steady_max_iters)


def cmd_generate(args: argparse.Namespace) -> int:
    shared = [s for s in args.seeds if s in SHARED_SEEDS]
    if shared:
        print(f"error: --seeds overlaps the shared data set's seeds 1000-1044 ({shared[0]}...); use other seeds",
              file=sys.stderr)
        return 2
    cfg = _cfg(args)
    out, work = Path(args.out), Path(args.work_dir)
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "generator_config.json"
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        defaults = CfdConfig().to_json_dict()  # a key written before it existed holds its default
        diff = sorted(k for k, v in cfg.to_json_dict().items() if old.get(k, defaults[k]) != v)
        if diff:
            print(f"error: {out} holds cases made with other settings ({', '.join(f'{k}={old.get(k)}' for k in diff)}"
                  f"); never mix recipes in one data set: choose another --out", file=sys.stderr)
            return 2
    else:  # atomic: a second generator started beside this one must never read a half-written file
        tmp = cfg_path.with_name(f".{cfg_path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(cfg.to_json_dict(), indent=1))
        os.replace(tmp, cfg_path)
    todo = [s for s in args.seeds if not (out / f"{case_name(s)}.npz").exists()]
    done_before = len(args.seeds) - len(todo)
    failures: list[str] = []
    bar = tqdm(total=len(args.seeds), initial=done_before, desc="openfoam cases", unit="case", dynamic_ncols=True)

    def report(r: dict) -> None:
        bar.update(1)
        bar.set_postfix(last=f"{r['seed']}:{r['wall_s']:.0f}s", failed=len(failures))
        tqdm.write(f"{time.strftime('%H:%M:%S')} {r['status']} seed {r['seed']} in {r['wall_s']:.1f} s -> {r['path']}")

    def fail(seed: int, e: Exception) -> None:
        failures.append(f"seed {seed}: {e}")
        bar.update(1)
        tqdm.write(f"{time.strftime('%H:%M:%S')} FAILED seed {seed}: {e}")

    sweep = SweepConfig(executor=args.executor, workers=args.workers, slurm_partition=args.slurm_partition,
                        slurm_time_min=args.slurm_time_min, slurm_parallelism=args.slurm_parallelism,
                        log_dir=args.submitit_dir or "")
    job = CaseJob(out, cfg, work, args.tag, args.keep_cases, args.layouts)
    try:
        run_sweep(todo, job, sweep, report, fail)
    finally:
        bar.close()
    n_ok = len(args.seeds) - len(failures)
    print(json.dumps({"cases": len(args.seeds), "present": n_ok, "generated_now": n_ok - done_before,
                      "failed": len(failures), "out": str(out), "executor": args.executor,
                      "log": str(out / SWEEP_LOG)}))
    if failures:
        print(f"{len(failures)} case(s) failed; their folders are kept under {work}:", file=sys.stderr)
        for msg in failures:
            print("  " + msg.splitlines()[0], file=sys.stderr)
        return 1
    return 0


def cmd_layout(args: argparse.Namespace) -> int:
    """The named wind cases of one layout file (its ``validation_cases``, or its single ``wind`` as ``wind``)."""
    from protocol.layout import LayoutError, load_layout_file

    try:
        layout, wind = load_layout_file(args.layout)
    except LayoutError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    raw = json.loads(Path(args.layout).read_text())
    cases = {k: (float(v["angle_deg"]), float(v["speed_ms"])) for k, v in raw.get("validation_cases", {}).items()}
    if not cases and wind is not None:
        cases = {"wind": (wind.angle_deg, wind.speed_ms)}
    if args.cases:
        unknown = [c for c in args.cases.split(",") if c not in cases]
        if unknown:
            print(f"error: --cases {unknown} not in {args.layout} (it has {sorted(cases)})", file=sys.stderr)
            return 2
        cases = {k: cases[k] for k in args.cases.split(",")}
    if not cases:
        print(f"error: {args.layout} has neither 'validation_cases' nor 'wind'; add one", file=sys.stderr)
        return 2
    failures = 0
    for name, (angle, speed) in tqdm(cases.items(), desc="openfoam cases", unit="case", dynamic_ncols=True):
        cfg = replace(_cfg(args), speed_ms=speed)
        try:
            r = generate_layout_case(layout, angle, name, args.out, cfg, Path(args.work_dir), args.tag,
                                     str(args.layout), args.keep_cases)
        except (CfdError, RuntimeError, ValueError) as e:
            failures += 1
            tqdm.write(f"{time.strftime('%H:%M:%S')} FAILED {name}: {e}")
            continue
        tqdm.write(f"{time.strftime('%H:%M:%S')} {r['status']} {name} (angle {angle} deg, {speed} m/s) in "
                   f"{r['wall_s']:.1f} s -> {r['path']}")
    print(json.dumps({"cases": len(cases), "failed": failures, "out": str(args.out)}))
    return 1 if failures else 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    cfg = replace(_cfg(args))
    results_path = Path(args.results)
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    results.setdefault("cases", {})
    bar = tqdm(args.cases, desc="reproduce", unit="case", dynamic_ncols=True)
    worst = 0.0
    for path in bar:
        bar.set_postfix(case=Path(path).stem)
        r = reproduce(path, cfg, Path(args.work_dir), save_npz=args.save_dir and
                      Path(args.save_dir) / Path(path).name, keep_case=args.keep_cases)
        results["cases"][r["case"]] = r
        worst = max(worst, r["rel_l2_velocity"])
        tqdm.write(f"{r['case']}: rel L2 velocity {r['rel_l2_velocity']:.4f}, p {r['rel_l2_p_mean_removed']:.4f}, "
                   f"k {r['rel_l2_k']:.4f}, wall {r['wall_s']:.1f} s")
    all_cases = results["cases"].values()
    results.update({"tolerance_rel_l2_velocity": args.tolerance,
                    "max_rel_l2_velocity": max(c["rel_l2_velocity"] for c in all_cases),
                    "all_within_tolerance": all(c["rel_l2_velocity"] <= args.tolerance for c in all_cases),
                    "command": "python -m wind_server.cfd reproduce " + " ".join(str(c) for c in args.cases)})
    results_path.parent.mkdir(parents=True, exist_ok=True)
    results_path.write_text(json.dumps(results, indent=1))
    print(json.dumps({"cases": len(args.cases), "max_rel_l2_velocity": worst, "results": str(results_path)}))
    return 0 if worst <= args.tolerance else 1


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m wind_server.cfd", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    defaults = CfdConfig()
    meta = {f.name: f.metadata for f in fields(CfdConfig)}

    def common(sp: argparse.ArgumentParser) -> None:
        for flag, name in CFD_FLAGS.items():
            choices = meta[name]["bounds"].choices
            kw: dict[str, Any] = {"choices": choices} if choices else {"type": flag_parser(CfdConfig, name)}
            sp.add_argument(flag, default=getattr(defaults, name),
                            help=f"{meta[name]['help']} (default {getattr(defaults, name)})", **kw)
        sp.add_argument("--work-dir", default=str(DEFAULT_WORK_ROOT), help="where case folders are built")
        sp.add_argument("--keep-cases", action="store_true", help="keep case folders after extraction")

    g = sub.add_parser("generate", help="generate cases for a range of layout seeds")
    g.add_argument("--out", required=True, help="output folder of case_SSSSSSS.npz")
    g.add_argument("--seeds", required=True, type=_parse_seeds, help="A:B (half-open) or a,b,c")
    g.add_argument("--workers", type=number("int", ge=1), default=1,
                   help="--executor local: parallel cases on this machine (one core each)")
    g.add_argument("--executor", choices=EXECUTORS, default="local",
                   help="local: this machine (--workers); slurm: a Slurm array through submitit, one case a task; "
                        "submitit-local: the same submitit path on this machine (a dry run; wind_server/cfd/sweep.py)")
    g.add_argument("--slurm-partition", type=_partition, default="", help="--executor slurm: the partition "
                                                                          "(default: the cluster's)")
    g.add_argument("--slurm-time-min", type=number("int", ge=1), default=60,
                   help="--executor slurm: the time limit of one case's task, minutes")
    g.add_argument("--slurm-parallelism", type=number("int", ge=1), default=64,
                   help="--executor slurm: array tasks running at once")
    g.add_argument("--submitit-dir", default=None, help="submitit's job folders and logs (default <out>/submitit)")
    g.add_argument("--tag", default="gen", type=_tag, help="tag stored in meta_json (default 'gen')")
    g.add_argument("--layouts", choices=LAYOUT_KINDS, default="random",
                   help="random: 49-building districts (default); streets: Manhattan-like street grids")
    common(g)
    r = sub.add_parser("reproduce", help="rebuild stored cases and compare the velocity")
    r.add_argument("cases", nargs="+", help="case npz files (e.g. data/cfd/openfoam-urans-128/case_SSSSSSS.npz)")
    r.add_argument("--results", default="results/cfd_reproduction.json")
    r.add_argument("--tolerance", type=number("float", gt=0), default=0.03,
                   help="relative L2 tolerance of the velocity")
    r.add_argument("--save-dir", default=None, help="also save the reproduced npz files here")
    common(r)
    lp = sub.add_parser("layout", help="the named wind cases of a layout file (e.g. the Manhattan grid)")
    lp.add_argument("layout", help="layout JSON with 'validation_cases' {name: {angle_deg, speed_ms}} or 'wind'")
    lp.add_argument("--out", required=True, help="output folder of NAME.npz")
    lp.add_argument("--cases", default=None, help="comma list of case names (default: all)")
    lp.add_argument("--tag", default="layout", type=_tag, help="tag stored in meta_json (default 'layout')")
    common(lp)
    sub.add_parser("check", help="check that OpenFOAM is installed")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        check_inputs(args)
    except SystemExit as e:          # argparse: --help (0) or its one-line error (2)
        return exit_code(e)
    except InputError as e:
        return report(e)
    # SIGTERM -> SystemExit, so the running OpenFOAM tool is killed too (run_tool) instead of left orphaned
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        check_openfoam()
        if args.cmd == "check":
            print("OpenFOAM found")
            return 0
        if args.cmd == "generate":
            return cmd_generate(args)
        if args.cmd == "layout":
            return cmd_layout(args)
        return cmd_reproduce(args)
    except OpenFoamMissingError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
