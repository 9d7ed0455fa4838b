"""How much does the OpenFOAM truth itself change under perturbations a model cannot be asked to resolve?

    python -m experiments.cfd_sensitivity [--layouts 4] [--angle-deg 1.0[,0.25,...]] [--shift-cells 1] [--quick]

For test-split layouts of the generated data set (``data/cfd/openfoam-urans-128``), the generator is rerun
with the exact stored recipe and
* ``angle+Ddeg``: the inlet direction turned by each D of ``--angle-deg`` (default 1 deg; several D show whether
  the change grows with D, a steep but smooth map, or saturates, a switch between flow states),
* ``shift``: one building (seeded choice, one whose footprint lies inside the district) moved by
  ``--shift-cells`` grid cells (7.1 m each) along +x,
* ``window2x``: nothing changed but the averaging window doubled (4 -> 8 flow-through times): how well the
  stored time-mean is converged, i.e. the noise floor of the data itself,
and each new field is compared with the stored one: relative L2 of the velocity over the cells that are air in
both. Side by side, in the same run: the shipped surrogate's error against the stored truth and how much its own
prediction moves under the same perturbation. A truth that moves by far more than the surrogate under a
sub-cell-scale change marks flow features (wake bistability, gap jets switching side) that a model fitted to
a finite set of layouts cannot pin down; such a change sets a floor on any model's error.

A direction change that moves a side across the recipe's inlet / slip / outlet threshold (|d.n| = 0.02, i.e.
within 1.15 deg of an axis) changes the boundary conditions themselves; such rows are flagged
(``*_sides_changed``) and left out of the ``*_mean`` figures (``*_mean_all`` keeps them).

Resumable: entries already in ``--out`` for the same settings are reused (delete the file to recompute).
Each CFD run costs ~170 s of one core (``--quick``: 1 layout, the angle perturbation only, shortened runs via
``steps_scale`` 0.2, for a smoke test). Writes ``results/cfd_sensitivity.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class SensitivityConfig:
    layouts: int = 4
    angle_deg: tuple[float, ...] = (1.0,)
    shift_cells: int = 1
    window: bool = True
    seed: int = 0
    checkpoint: str = "checkpoints/wind_surrogate.pt"
    quick: bool = False
    threads: int = 1


def rel_l2_common(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray, air: np.ndarray) -> float:
    """||a - b|| / ||b|| of the vector field over the ``air`` mask."""
    e = np.hypot(ax - bx, ay - by)[air]
    return float(np.linalg.norm(e) / max(float(np.linalg.norm(np.hypot(bx, by)[air])), 1e-12))


def shifted_layout(layout, rng: np.random.Generator, dx_m: float, cells: int):
    """(layout with one building moved by ``cells`` * dx_m along +x, index moved). The building is drawn among
    those that stay inside the district after the move."""
    from protocol.layout import Layout
    b = np.asarray(layout.buildings_m, dtype=np.float64).copy()
    d = cells * dx_m
    ok = [i for i in range(len(b)) if b[i, 0] > dx_m and b[i, 2] + d < layout.district_size_m - dx_m]
    if not ok:
        raise ValueError("cfd_sensitivity: no building can be moved inside the district")
    i = int(rng.choice(ok))
    b[i, [0, 2]] += d   # [xmin, ymin, xmax, ymax]
    return Layout(buildings_m=b, heights_m=layout.heights_m, district_size_m=layout.district_size_m), i


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.cfd_sensitivity", description=__doc__.split("\n")[0])
    ap.add_argument("--layouts", type=int, default=SensitivityConfig.layouts)
    ap.add_argument("--angle-deg", default="1.0", help="comma-separated direction changes in degrees")
    ap.add_argument("--shift-cells", type=int, default=SensitivityConfig.shift_cells)
    ap.add_argument("--no-window", action="store_true", help="skip the doubled-averaging-window run")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "results" / "cfd_sensitivity.json"))
    ap.add_argument("--work-dir", default="/tmp/windsar-cfd-sensitivity")
    a = ap.parse_args(argv)
    try:
        angles = tuple(float(t) for t in a.angle_deg.split(",") if t.strip())
    except ValueError:
        ap.error(f"--angle-deg: expected comma-separated numbers, got {a.angle_deg!r}")
    if not angles or any(not 0 < abs(d) < 90 for d in angles):
        ap.error(f"--angle-deg: need changes with 0 < |D| < 90 degrees, got {a.angle_deg!r}")
    cfg = SensitivityConfig(layouts=1 if a.quick else a.layouts, angle_deg=angles,
                            shift_cells=a.shift_cells, window=not (a.no_window or a.quick), quick=a.quick)

    from protocol.layout import Layout, WindCondition
    from wind_server.cfd.boundary import classify_sides
    from wind_server.cfd.case import run_case
    from wind_server.cfd.config import CfdConfig
    from wind_server.cfd.generate import load_case
    from wind_server.data.cases import GENERATED_DIR, layout_key
    from wind_server.data.splits import assign_split
    from wind_server.surrogate.inference import Surrogate

    files = sorted(GENERATED_DIR.glob("case_*.npz"))
    test = []
    for f in files:
        arrays, lj, meta = load_case(f)
        layout, _ = Layout.from_json_dict(lj)
        if assign_split(layout_key(layout)) == "test":
            test.append((f, arrays, layout, meta))
    if not test:
        print(f"cfd_sensitivity: no test-split layouts among {len(files)} files in {GENERATED_DIR}", file=sys.stderr)
        return 1
    rng = np.random.default_rng(cfg.seed)
    pick = sorted(rng.choice(len(test), size=min(cfg.layouts, len(test)), replace=False).tolist())
    model = Surrogate.load(ROOT / cfg.checkpoint, threads=cfg.threads)
    base_cfg = CfdConfig()
    work = Path(a.work_dir)
    out_path = Path(a.out)
    done: dict[str, dict] = {}
    if out_path.exists():
        prev = json.loads(out_path.read_text())
        same = {k: v for k, v in prev.get("config", {}).items() if k not in ("layouts", "angle_deg", "window")}
        if same == {k: v for k, v in asdict(cfg).items() if k not in ("layouts", "angle_deg", "window")}:
            done = {r["case"]: r for r in prev.get("rows", [])}
    rows = []
    for j in pick:
        f, ref, layout, meta = test[j]
        angle, speed = float(meta["angle_deg"]), float(meta.get("speed_ms", base_cfg.speed_ms))
        scale = 0.2 if cfg.quick else float(meta.get("settings", {}).get("steps_scale", 1.0))
        run_cfg = replace(base_cfg, speed_ms=speed, steps_scale=scale, district_size_m=layout.district_size_m)
        tx, ty = ref["Ux"] / speed, ref["Uy"] / speed
        base_pred = model.predict([layout], [WindCondition(angle, 1.0)])[0]
        air0 = ref["solid"] == 0
        row = {**done.get(f.stem, {}), "case": f.stem, "angle_deg": angle,
               "surrogate_rel_l2": rel_l2_common(base_pred.ux, base_pred.uy, tx, ty, air0)}
        perts = [(f"angle+{d:g}deg", layout, angle + d, None, run_cfg) for d in cfg.angle_deg]
        if not cfg.quick:
            lay_s, moved = shifted_layout(layout, np.random.default_rng((cfg.seed, j)), run_cfg.dx_m, cfg.shift_cells)
            perts.append(("shift", lay_s, angle, moved, run_cfg))
        if cfg.window:
            perts.append(("window2x", layout, angle, None,
                          replace(run_cfg, average_flowthroughs=2 * run_cfg.average_flowthroughs)))
        for name, lay, ang, moved, pcfg in perts:
            if name.startswith("angle"):
                row[f"{name}_sides_changed"] = classify_sides(angle) != classify_sides(ang % 360.0)
            if f"{name}_truth_change" in row:
                continue        # measured by an earlier run with the same settings
            t0 = time.perf_counter()
            case_dir = work / f"{f.stem}_{name}"
            res = run_case(lay, ang % 360.0, pcfg, case_dir)
            shutil.rmtree(case_dir, ignore_errors=True)
            air = air0 & (res.solid == 0)
            px, py = res.ux / speed, res.uy / speed
            pred = model.predict([lay], [WindCondition(ang % 360.0, 1.0)])[0]
            row[f"{name}_truth_change"] = rel_l2_common(px, py, tx, ty, air)
            row[f"{name}_surrogate_change"] = rel_l2_common(pred.ux, pred.uy, base_pred.ux, base_pred.uy, air)
            row[f"{name}_surrogate_rel_l2"] = rel_l2_common(pred.ux, pred.uy, px, py, air)
            row[f"{name}_cfd_wall_s"] = time.perf_counter() - t0
            if moved is not None:
                row["shift_building"] = int(moved)
            print(f"{f.stem} {name}: truth moves {row[f'{name}_truth_change']:.3f}, surrogate moves "
                  f"{row[f'{name}_surrogate_change']:.3f} (surrogate error {row['surrogate_rel_l2']:.3f})",
                  file=sys.stderr, flush=True)
        rows.append(row)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps({"rows": rows + [r for c, r in done.items() if c not in {x["case"] for x in rows}],
                                        "config": asdict(cfg)}, indent=1))   # progress, summarised below

    def mean(key: str, all_rows: bool = False) -> float | None:
        flag = key.rsplit("_", 2)[0] + "_sides_changed"
        v = [r[key] for r in rows if key in r and (all_rows or not r.get(flag, False))]
        return float(np.mean(v)) if v else None

    names = [f"angle+{d:g}deg" for d in cfg.angle_deg] + ([] if cfg.quick else ["shift"]) \
        + (["window2x"] if cfg.window else [])
    out: dict[str, Any] = {f"{n}_{k}_mean": mean(f"{n}_{k}") for n in names
                           for k in ("truth_change", "surrogate_change")}
    out |= {f"{n}_{k}_mean_all": mean(f"{n}_{k}", True) for n in names if n.startswith("angle")
            for k in ("truth_change", "surrogate_change")}
    out |= {"surrogate_rel_l2_mean": mean("surrogate_rel_l2"), "layouts": len(rows), "rows": rows,
            "config": asdict(cfg)}
    head = "".join(f"{n + ': truth':>20}{'surr':>7}" for n in names)
    print(f"{'case':<14}{'surr err':>9}{head}")
    for r in rows + [{"case": "mean", **{k[:-5]: v for k, v in out.items() if k.endswith('_mean')}}]:
        cells = "".join(f"{r.get(n + '_truth_change', float('nan')):>19.3f}{'*' if r.get(n + '_sides_changed') else ' '}"
                        f"{r.get(n + '_surrogate_change', float('nan')):>7.3f}" for n in names)
        print(f"{r['case']:<14}{r['surrogate_rel_l2']:>9.3f}{cells}")
    print("* the direction change moved a side across the inlet / slip / outlet threshold (left out of the mean)")
    out_path.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
