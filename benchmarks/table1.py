"""The paper's Table 1, measured: analytic model, surrogate, per-building superposition and OpenFOAM side by side.

    python -m benchmarks.table1 [--quick] [--out results/table1.json]

Columns (every figure measured here, on this machine, in this run unless named otherwise):
* time per case: the median of single-case calls on the test layouts (analytic, surrogate at the service's
  precision, superposition = one surrogate pass per building); OpenFOAM: the median wall time of the data set's
  cases (``meta_json``: one core each on a 2-core machine like this one) and of the Manhattan cases.
* transfer delay per epoch: ``benchmarks.transfer``'s real-parts rows (``--model analytic|surrogate --sim real``):
  the epoch time over compute-only, sequential (Fig. 2a) and two-slot prefetch (Fig. 2b), with the two processes
  left to the OS ("shared") and pinned one per core ("pinned": the sim on CPU 0, the wind server on CPU 1).
  Superposition and OpenFOAM are not served online: their sequential delay is their compute time for the epoch's
  envs, and the prefetch cannot hide what is slower than the epoch.
* precision: relative L2 of the velocity and strong-wind (|U| >= 1.2 U_in) IoU against OpenFOAM, on the test
  split (identity orientation) and on each Manhattan case (a street grid: never trained on).
* applicability: any wind direction, any rectangle layout, street grids (the Manhattan IoU says how well).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, cast

import numpy as np

from benchmarks.flight import json_safe

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("analytic", "surrogate", "superposition", "openfoam")


@dataclass(frozen=True)
class Table1Config:
    checkpoint: str = "checkpoints/wind_surrogate.pt"
    precision: str = "auto"          # the service's default arithmetic
    timing_cases: int = 20           # test cases timed per model (superposition: a quarter of them)
    transfer_epochs: int = 30
    transfer_envs: int = 4
    transfer_repeats: int = 4
    placements: tuple[str, ...] = ("shared", "pinned")
    strong_factor: float = 1.2
    quick: bool = False


def _accuracy(pred: list[tuple[np.ndarray, np.ndarray]], truth: list[Any], strong: float) -> dict[str, float]:
    """Relative L2 (mean over cases) and pooled strong-wind IoU: ``benchmarks.wind_accuracy.metrics``."""
    from benchmarks.wind_accuracy import AccuracyConfig, metrics

    m = metrics(pred, [(c.ux, c.uy, c.solid == 0) for c in truth], AccuracyConfig(strong_factor=strong))
    return {"rel_l2_mean": m["rel_l2_mean"], "strong_iou": m["strong_iou"]}


def _median_ms(fn: Callable[[], Any], reps: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts))


def precision_and_time(cfg: Table1Config) -> tuple[dict[str, Any], dict[str, float]]:
    import torch

    from benchmarks.validation import MANHATTAN_DIR
    from protocol.layout import WindCondition
    from wind_server.baselines.analytic import analytic_field
    from wind_server.baselines.superposition import superposition_field
    from wind_server.data.cases import load_case
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases
    from wind_server.surrogate.inference import Surrogate

    torch.set_num_threads(1)
    model = Surrogate.load(ROOT / cfg.checkpoint, threads=1, precision=cfg.precision)
    cases = load_all_cases()
    test = sorted((c for c in cases if assign_split(c.layout_key) == "test"), key=lambda c: c.name)
    if cfg.quick:
        test = test[:3]
    man = [load_case(p, "manhattan") for p in sorted((MANHATTAN_DIR / "cfd").glob("*.npz"))]
    if cfg.quick:
        man = man[:1]
    fns: dict[str, Callable[[Any, Any], tuple[np.ndarray, np.ndarray]]] = {
        "analytic": lambda lay, w: (lambda f: (f.ux, f.uy))(analytic_field(lay, w)),
        "surrogate": lambda lay, w: (lambda f: (f.ux, f.uy))(model.predict([lay], [w])[0]),
        "superposition": lambda lay, w: (lambda f: (f.ux, f.uy))(superposition_field(model, lay, w)),
    }
    acc: dict[str, Any] = {}
    ms: dict[str, float] = {}
    for name, fn in fns.items():
        unit = lambda c: WindCondition(c.wind.angle_deg, 1.0)  # noqa: E731  (fields are U / U_in)
        acc[name] = {"test": _accuracy([fn(c.layout, unit(c)) for c in test], test, cfg.strong_factor),
                     "manhattan": {c.name: _accuracy([fn(c.layout, unit(c))], [c], cfg.strong_factor) for c in man}}
        k = max(1, cfg.timing_cases // (4 if name == "superposition" else 1))
        timed = test[: min(k, len(test))]
        ms[name] = float(np.median([
            _median_ms(cast(Callable[[], Any], lambda c=c, fn=fn, unit=unit: fn(c.layout, unit(c))), 3)
            for c in timed]))
    walls = [c.wall_time_s for c in cases if np.isfinite(c.wall_time_s)]
    man_walls = [c.wall_time_s for c in man if np.isfinite(c.wall_time_s)]
    ms["openfoam"] = 1e3 * float(np.median(walls)) if walls else float("nan")
    ms["openfoam_manhattan"] = 1e3 * float(np.median(man_walls)) if man_walls else float("nan")
    acc["openfoam"] = {"test": {"rel_l2_mean": 0.0, "strong_iou": 1.0},
                       "manhattan": {c.name: {"rel_l2_mean": 0.0, "strong_iou": 1.0} for c in man}}
    acc["_counts"] = {"test_cases": len(test), "manhattan_cases": len(man), "openfoam_cases_timed": len(walls),
                      "surrogate_precision": model.precision}
    return acc, ms


def transfer_delays(cfg: Table1Config) -> dict[str, Any]:
    """Per served model and placement: epoch times (s) and the delay over compute-only (s and %).

    The RL epoch of every row is sized from ONE model time (the first measurement's), so that the placements
    are compared on the same epoch; each (model, placement) is measured ``repeats`` times, alternating the
    placements, and the rows keep every repeat and their mean."""
    from tqdm import tqdm

    from benchmarks.transfer import BenchConfig, epoch_rows

    out: dict[str, Any] = {}
    bar = tqdm(total=2 * cfg.transfer_repeats * len(cfg.placements), desc="transfer rows", unit="row",
               file=sys.stderr, dynamic_ncols=True)
    for model in ("analytic", "surrogate"):
        sizing: float | None = None
        reps: dict[str, list[dict[str, float]]] = {p: [] for p in cfg.placements}
        notes: dict[str, str] = {}
        for _ in range(cfg.transfer_repeats):
            for placement in cfg.placements:
                bc = BenchConfig(model=model, sim="real", num_envs=cfg.transfer_envs, rl_over_model=(1.2,),
                                 epochs=cfg.transfer_epochs, placement=placement, epoch_model_ms=sizing)
                rows, note, model_ms = epoch_rows(bc)
                sizing = model_ms if sizing is None else sizing
                r = rows[0]
                comp = r["compute_only_epoch_s"]
                reps[placement].append({
                    "model_ms_per_batch": r["model_ms_measured"], "compute_only_epoch_s": comp,
                    "sequential_epoch_s": r["sequential_epoch_s"], "parallel_epoch_s": r["parallel_epoch_s"],
                    "sequential_delay_s": r["sequential_epoch_s"] - comp,
                    "prefetch_delay_s": r["parallel_epoch_s"] - comp,
                    "parallel_vs_compute_pct": 100 * (r["parallel_epoch_s"] - comp) / comp,
                    "hidden_fraction": r["hidden_fraction"]})
                notes[placement] = r["rl_note"]
                bar.update(1)
        for placement, rr in reps.items():
            mean = {k: float(np.median([x[k] for x in rr])) for k in rr[0]}   # median over the repeats
            out[f"{model}/{placement}"] = {**mean, "repeats": rr, "epoch_sized_from_model_ms": sizing,
                                           "rl_note": notes[placement]}
    bar.close()
    return out


APPLICABILITY = {
    "analytic": {"any_direction": True, "any_layout": True, "street_grids": True,
                 "note": "per-building wakes for any angle (the paper's earlier model: parallel/perpendicular only)"},
    "surrogate": {"any_direction": True, "any_layout": True, "street_grids": True,
                  "note": "whole district at once on a 128 grid; trained on random 914 m districts"},
    "superposition": {"any_direction": True, "any_layout": True, "street_grids": True,
                      "note": "the paper's per-building sum; diverges where buildings interact"},
    "openfoam": {"any_direction": True, "any_layout": True, "street_grids": True,
                 "note": "the truth; minutes per case, offline only"},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.table1", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "results" / "table1.json"))
    a = ap.parse_args(argv)
    cfg = Table1Config(quick=a.quick)
    if len(os.sched_getaffinity(0)) < 2:      # nothing to pin to: one CPU
        cfg = dataclasses.replace(cfg, placements=("shared",))
    if a.quick:
        cfg = dataclasses.replace(cfg, timing_cases=2, transfer_epochs=5, placements=cfg.placements[-1:],
                                  transfer_repeats=1)
    t0 = time.monotonic()
    acc, ms = precision_and_time(cfg)
    delays = transfer_delays(cfg)
    env_n = cfg.transfer_envs
    rows = {}
    for m in MODELS:
        served = {p: delays.get(f"{m}/{p}") for p in cfg.placements}
        offline_delay = env_n * ms[m] / 1e3        # computed in line with the epoch, nothing to overlap with
        rows[m] = {
            "ms_per_case": ms[m],
            "transfer": served if m in ("analytic", "surrogate") else {
                "sequential_delay_s": offline_delay, "prefetch_delay_s": None,
                "note": f"not served online: {env_n} cases per epoch take {offline_delay:.3g} s"},
            "rel_l2_test": acc[m]["test"]["rel_l2_mean"], "strong_iou_test": acc[m]["test"]["strong_iou"],
            "manhattan": acc[m]["manhattan"], **APPLICABILITY[m]}
    out = {"rows": rows, "openfoam_manhattan_ms_per_case": ms["openfoam_manhattan"], "counts": acc["_counts"],
           "config": asdict(cfg), "wall_s": time.monotonic() - t0, "command": "python -m benchmarks.table1"}
    _print(out, cfg)
    p = Path(a.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(json_safe(out), indent=1))
    return 0


def _print(out: dict[str, Any], cfg: Table1Config) -> None:
    print(f"{'model':<14}{'ms/case':>12}{'seq delay s':>13}{'prefetch s':>12}{'over compute':>14}{'relL2 test':>12}"
          f"{'IoU test':>10}{'Manhattan relL2 / IoU (each case)':>40}")
    for m, r in out["rows"].items():
        t = r["transfer"]
        best = t.get("pinned") or t.get("shared") if m in ("analytic", "surrogate") else t
        seq = best["sequential_delay_s"]
        pre = best["prefetch_delay_s"]
        over = f"{best['parallel_vs_compute_pct']:+.1f} %" if "parallel_vs_compute_pct" in best else "-"
        man = " ".join(f"{v['rel_l2_mean']:.2f}/{v['strong_iou']:.2f}" for v in r["manhattan"].values())
        print(f"{m:<14}{r['ms_per_case']:>12.1f}{seq:>13.4f}{(f'{pre:.4f}' if pre is not None else '-'):>12}"
              f"{over:>14}{r['rel_l2_test']:>12.3f}{r['strong_iou_test']:>10.3f}{man:>40}")
    for m in ("analytic", "surrogate"):
        for p, d in out["rows"][m]["transfer"].items():
            print(f"  {m} {p}: compute-only {d['compute_only_epoch_s']:.4f} s, sequential {d['sequential_epoch_s']:.4f}"
                  f", prefetch {d['parallel_epoch_s']:.4f} ({d['parallel_vs_compute_pct']:+.1f} % over compute, "
                  f"hidden {d['hidden_fraction']:.3f})")


if __name__ == "__main__":
    sys.exit(main())
