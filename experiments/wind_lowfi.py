"""How good is a cheap OpenFOAM label? The steady low-fidelity solve (``--fidelity steady``: simpleFoam alone,
first-order upwind, at most 500 iterations) against the URANS time-mean, on the same layouts and winds, beside
the surrogate.

``python -m experiments.wind_lowfi [--split test] [--workers 2] [--limit N] [--out results/wind_lowfi.json]``

For every case of the split (one per layout, as stored) the steady solve is run once and kept in
``runs/cfd/steady-<split>/`` (resumable: a kept case is not run again). Per case: relative L2 of velocity over air
cells for the steady label and for the surrogate (unit inlet), and the steady solve's wall time beside the URANS
case's. Prints a table and writes JSON.
"""
from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.results import write_result

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class LowFiConfig:
    split: str = "test"
    steady_max_iters: int = 500
    workers: int = 2
    limit: int = 0                    # 0 = every case of the split
    checkpoint: str = "checkpoints/wind_surrogate.pt"
    precision: str = "fp32"


def rel_l2_velocity(ux: np.ndarray, uy: np.ndarray, tx: np.ndarray, ty: np.ndarray, air: np.ndarray) -> float:
    """||u - t|| / ||t|| over the air cells (both components)."""
    e = ((ux - tx) ** 2 + (uy - ty) ** 2)[air].sum()
    return float(np.sqrt(e / max(float((tx ** 2 + ty ** 2)[air].sum()), 1e-12)))


def _solve(layout_json: dict, angle_deg: float, name: str, out_dir: str, max_iters: int) -> dict[str, Any]:
    from protocol.layout import Layout
    from wind_server.cfd.config import CfdConfig
    from wind_server.cfd.generate import DEFAULT_WORK_ROOT, generate_layout_case
    layout, _ = Layout.from_json_dict(layout_json)
    cfg = CfdConfig(fidelity="steady", steady_max_iters=max_iters)
    return generate_layout_case(layout, angle_deg, name, out_dir, cfg, DEFAULT_WORK_ROOT, tag="lowfi",
                                source="experiments.wind_lowfi")


def run(cfg: LowFiConfig) -> dict[str, Any]:
    from tqdm import tqdm

    from protocol.layout import WindCondition
    from wind_server.cfd.generate import load_case
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases
    from wind_server.surrogate.inference import Surrogate

    cases = [c for c in load_all_cases() if assign_split(c.layout_key) == cfg.split]
    if cfg.limit:
        cases = cases[:cfg.limit]
    if not cases:
        raise ValueError(f"no cases in split {cfg.split!r}; use train, val or test")
    out_dir = ROOT / "runs" / "cfd" / f"steady-{cfg.split}"
    with ProcessPoolExecutor(max_workers=max(1, cfg.workers)) as pool:
        futs = [pool.submit(_solve, c.layout.to_json_dict(), c.wind.angle_deg, c.name, str(out_dir),
                            cfg.steady_max_iters) for c in cases]
        for f in tqdm(as_completed(futs), total=len(futs), desc="steady solves", unit="case", file=sys.stderr):
            f.result()
    path = cfg.checkpoint if Path(cfg.checkpoint).is_absolute() else ROOT / cfg.checkpoint
    model = Surrogate.load(path, threads=1, precision=cfg.precision)
    rows: list[dict[str, Any]] = []
    for c in cases:
        arrays, _, meta = load_case(out_dir / f"{c.name}.npz")
        s = float(meta["speed_ms"])
        air = c.solid == 0
        if not np.array_equal(arrays["solid"], c.solid):
            raise RuntimeError(f"{c.name}: the steady solve meshed another solid mask than the stored case")
        f = model.predict([c.layout], [WindCondition(c.wind.angle_deg, 1.0)])[0]
        rows.append({"case": c.name, "angle_deg": c.wind.angle_deg,
                     "steady_rel_l2": rel_l2_velocity(arrays["Ux"] / s, arrays["Uy"] / s, c.ux, c.uy, air),
                     "surrogate_rel_l2": rel_l2_velocity(f.ux, f.uy, c.ux, c.uy, air),
                     "steady_iterations": int(meta["steady_iterations"]),
                     "steady_wall_s": float(meta["wall_time"]), "urans_wall_s": float(c.wall_time_s)})
    st = np.array([r["steady_rel_l2"] for r in rows])
    su = np.array([r["surrogate_rel_l2"] for r in rows])
    conv = np.array([r["steady_iterations"] < cfg.steady_max_iters for r in rows])
    wall = np.array([r["steady_wall_s"] for r in rows])
    uw = np.array([r["urans_wall_s"] for r in rows])
    return {"config": asdict(cfg), "cases": len(rows),
            "steady_rel_l2_mean": float(st.mean()), "steady_rel_l2_p95": float(np.percentile(st, 95)),
            "surrogate_rel_l2_mean": float(su.mean()), "surrogate_rel_l2_p95": float(np.percentile(su, 95)),
            "steady_converged_share": float(conv.mean()),
            "steady_rel_l2_mean_converged": float(st[conv].mean()) if conv.any() else None,
            "steady_rel_l2_mean_capped": float(st[~conv].mean()) if (~conv).any() else None,
            "steady_wall_s_median": float(np.median(wall)),
            "urans_wall_s_median": float(np.nanmedian(uw)) if np.isfinite(uw).any() else None,
            "per_case": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.wind_lowfi", description=__doc__.split("\n")[0])
    ap.add_argument("--split", default=LowFiConfig.split, choices=["train", "val", "test"])
    ap.add_argument("--workers", type=int, default=LowFiConfig.workers)
    ap.add_argument("--limit", type=int, default=0, help="only the first N cases of the split")
    ap.add_argument("--checkpoint", default=LowFiConfig.checkpoint)
    ap.add_argument("--out", default=str(ROOT / "results" / "wind_lowfi.json"))
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    res = run(LowFiConfig(split=a.split, workers=a.workers, limit=a.limit, checkpoint=a.checkpoint))
    res["wall_s"] = round(time.monotonic() - t0, 1)
    uw = res["urans_wall_s_median"]
    print(f"{'label':<28}{'rel L2 mean':>12}{'p95':>8}{'s/case':>10}")
    print(f"{'OpenFOAM steady (low-fi)':<28}{res['steady_rel_l2_mean']:>12.3f}{res['steady_rel_l2_p95']:>8.3f}"
          f"{res['steady_wall_s_median']:>10.1f}")
    print(f"{'surrogate':<28}{res['surrogate_rel_l2_mean']:>12.3f}{res['surrogate_rel_l2_p95']:>8.3f}")
    print(f"URANS truth: {uw if uw is None else round(uw, 1)} s/case; steady converged in "
          f"{res['steady_converged_share']:.0%} of {res['cases']} cases (converged {res['steady_rel_l2_mean_converged']}, "
          f"capped {res['steady_rel_l2_mean_capped']})")
    write_result(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
