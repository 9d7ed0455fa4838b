"""Where is the surrogate's error? Relative L2 by split (its own training layouts, validation, test), by region,
and against the inlet angle modulo 90 deg.

``python -m experiments.wind_diagnose [--quick] [--checkpoint checkpoints/wind_surrogate.pt] [--out ...]``

Every CFD case once, as stored (no symmetries), predicted for a unit inlet (the truth is U / U_in). Regions (air
cells; the truth decides): ``edge`` within 3 cells of the district boundary, ``wall`` within 2 cells of a building,
``jet`` |U| >= 1.2 U_in, ``wake`` |U| < 0.5 U_in, ``open`` the rest. Per region: its share of the air cells, its
share of the squared error, and the relative L2 inside it. Writes JSON and prints a table; a learning signal for
the next model, not a target.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.results import write_result

ROOT = Path(__file__).resolve().parents[1]
REGIONS = ("edge", "wall", "jet", "wake", "open")


@dataclass(frozen=True)
class DiagnoseConfig:
    checkpoint: str = "checkpoints/wind_surrogate.pt"
    quick: bool = False
    strong_factor: float = 1.2
    wake_factor: float = 0.5
    edge_cells: int = 3
    wall_cells: int = 2
    angle_bin_deg: float = 15.0
    precision: str = "fp32"


def regions(solid: np.ndarray, speed: np.ndarray, cfg: DiagnoseConfig) -> dict[str, np.ndarray]:
    """Boolean masks (n, n) of the regions over air cells, disjoint, in the priority of ``REGIONS``."""
    import cv2

    air = solid == 0
    n = solid.shape[0]
    ii = np.arange(n)
    border = np.minimum.outer(np.minimum(ii, n - 1 - ii), np.minimum(ii, n - 1 - ii)) < cfg.edge_cells
    near = cv2.dilate(solid.astype(np.uint8), np.ones((2 * cfg.wall_cells + 1,) * 2, np.uint8)) > 0
    masks: dict[str, np.ndarray] = {}
    taken = ~air
    for name, m in (("edge", border), ("wall", near), ("jet", speed >= cfg.strong_factor),
                    ("wake", speed < cfg.wake_factor), ("open", np.ones_like(air))):
        masks[name] = m & ~taken
        taken = taken | masks[name]
    return masks


def diagnose(cfg: DiagnoseConfig) -> dict[str, Any]:
    from tqdm import tqdm

    from protocol.layout import WindCondition
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases
    from wind_server.surrogate.inference import Surrogate

    path = cfg.checkpoint if Path(cfg.checkpoint).is_absolute() else ROOT / cfg.checkpoint
    model = Surrogate.load(path, threads=1, precision=cfg.precision)
    cases = load_all_cases()
    if cfg.quick:
        cases = cases[::25]
    rows = []
    for c in tqdm(cases, desc="cases", unit="case", file=sys.stderr):
        f = model.predict([c.layout], [WindCondition(c.wind.angle_deg, 1.0)])[0]
        air = c.solid == 0
        speed = np.hypot(c.ux, c.uy)
        e2 = (f.ux - c.ux) ** 2 + (f.uy - c.uy) ** 2
        t2 = c.ux ** 2 + c.uy ** 2
        masks = regions(c.solid, speed, cfg)
        rows.append({"case": c.name, "split": assign_split(c.layout_key), "angle_deg": float(c.wind.angle_deg),
                     "rel_l2": float(np.sqrt(e2[air].sum() / max(t2[air].sum(), 1e-12))),
                     "area": {k: float(m.sum()) for k, m in masks.items()},
                     "err2": {k: float(e2[m].sum()) for k, m in masks.items()},
                     "true2": {k: float(t2[m].sum()) for k, m in masks.items()}})
    out: dict[str, Any] = {"config": asdict(cfg), "cases": len(rows), "by_split": {}, "by_angle_mod_90": {}}
    for split in ("train", "val", "test"):
        r = [x for x in rows if x["split"] == split]
        if not r:
            continue
        area = {k: sum(x["area"][k] for x in r) for k in REGIONS}
        err2 = {k: sum(x["err2"][k] for x in r) for k in REGIONS}
        true2 = {k: sum(x["true2"][k] for x in r) for k in REGIONS}
        tot_a, tot_e = sum(area.values()), sum(err2.values())
        out["by_split"][split] = {
            "cases": len(r), "rel_l2_mean": float(np.mean([x["rel_l2"] for x in r])),
            "regions": {k: {"area_share": area[k] / tot_a, "error_share": err2[k] / max(tot_e, 1e-12),
                            "rel_l2": float(np.sqrt(err2[k] / max(true2[k], 1e-12)))} for k in REGIONS}}
    edges = np.arange(0.0, 90.0 + 1e-9, cfg.angle_bin_deg)
    for lo, hi in zip(edges[:-1], edges[1:]):
        b = {}
        for split in ("train", "val", "test"):
            vals = [x["rel_l2"] for x in rows if x["split"] == split and lo <= x["angle_deg"] % 90.0 < hi]
            b[split] = {"cases": len(vals), "rel_l2_mean": float(np.mean(vals)) if vals else None}
        out["by_angle_mod_90"][f"{lo:.0f}-{hi:.0f}"] = b
    out["per_case"] = [{k: x[k] for k in ("case", "split", "angle_deg", "rel_l2")} for x in rows]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.wind_diagnose", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="every 25th case")
    ap.add_argument("--checkpoint", default=DiagnoseConfig.checkpoint)
    ap.add_argument("--out", default=str(ROOT / "results" / "wind_diagnose.json"))
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    res = diagnose(DiagnoseConfig(checkpoint=a.checkpoint, quick=a.quick))
    res["wall_s"] = round(time.monotonic() - t0, 1)
    print(f"{'split':<6}{'cases':>6}{'relL2':>8}  " + "  ".join(f"{k:>18}" for k in REGIONS))
    print(f"{'':<20}  " + "  ".join(f"{'area/err/relL2':>18}" for _ in REGIONS))
    for split, s in res["by_split"].items():
        cells = "  ".join(f"{r['area_share']:.2f}/{r['error_share']:.2f}/{r['rel_l2']:.2f}".rjust(18)
                          for r in s["regions"].values())
        print(f"{split:<6}{s['cases']:>6}{s['rel_l2_mean']:>8.3f}  {cells}")
    print("angle mod 90: " + ", ".join(
        f"{k}: " + "/".join("-" if v[sp]["rel_l2_mean"] is None else f"{v[sp]['rel_l2_mean']:.3f}"
                            for sp in ("train", "val", "test")) for k, v in res["by_angle_mod_90"].items())
          + "  (train/val/test)")
    write_result(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
