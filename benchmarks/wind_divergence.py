"""How divergence-free are the OpenFOAM truth and the surrogate's fields on the 128 grid?

``python -m benchmarks.wind_divergence [--checkpoint C ...] [--split test] [--quick] [--out results/wind_divergence.json]``

A continuity penalty (``wind_server.surrogate.train --div-weight``) pushes the predicted 2D field towards
div u = 0. Whether that is physics or a wrong prior depends on the truth: the OpenFOAM time-mean here is a
horizontal slice of a 3D flow, resampled onto the district grid. For every URANS case of the split this measures,
over the interior air cells (four air neighbours), the RMS of the central-difference divergence per cell (units
of U_in, ``losses.divergence_2d``) and its ratio to the RMS of du_x/dx (``div_ratio``: 0 for a divergence-free
field; about 1.4 for one whose two derivatives are uncorrelated), for the truth and for each checkpoint's
prediction of the same cases, side by side. Named figures: ``truth_div_rms``, ``truth_div_ratio`` and
``{name}_div_rms`` / ``{name}_div_ratio`` / ``{name}_rel_l2`` per checkpoint (name: the file's parent folder, or its stem for one in checkpoints/).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.results import write_result

ROOT = Path(__file__).resolve().parents[1]


def divergence_stats(ux: np.ndarray, uy: np.ndarray, solid: np.ndarray) -> tuple[float, float]:
    """(RMS div u per cell, RMS div / RMS du_x/dx) over the interior air cells of one (N, N) field [iy, ix]."""
    import torch

    from wind_server.surrogate.losses import divergence_2d

    u = torch.from_numpy(np.stack([ux, uy]).astype(np.float32)).unsqueeze(0)
    air = torch.from_numpy((solid == 0).astype(np.float32))[None, None]
    div, mask = divergence_2d(u, air)
    m = mask[0, 0] > 0
    dux = 0.5 * (u[0, 0, 1:-1, 2:] - u[0, 0, 1:-1, :-2])
    rms_div = float(div[0, 0][m].pow(2).mean().sqrt())
    return rms_div, rms_div / max(float(dux[m].pow(2).mean().sqrt()), 1e-12)


def run(checkpoints: list[str], split: str, max_cases: int = 0) -> dict[str, Any]:
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases

    cases = [c for c in load_all_cases() if c.fidelity == "urans" and assign_split(c.layout_key) == split]
    if not cases:
        raise SystemExit(f"error: no URANS cases in the {split!r} split")
    cases = cases[:max_cases] if max_cases else cases
    truth = np.array([divergence_stats(c.ux, c.uy, c.solid) for c in cases])
    res: dict[str, Any] = {"split": split, "cases": len(cases), "truth_div_rms": float(truth[:, 0].mean()),
                           "truth_div_ratio": float(truth[:, 1].mean()), "checkpoints": {}}
    for path in checkpoints:
        from wind_server.surrogate.inference import Surrogate

        model = Surrogate.load(path, threads=1, precision="fp32")
        stats, errs = [], []
        for c in cases:
            out, _ = model.predict_world_normalised([c.layout], [c.wind])
            ux, uy = out[0, 0], out[0, 1]
            stats.append(divergence_stats(ux, uy, c.solid))
            air = c.solid == 0
            errs.append(np.sqrt(((ux - c.ux) ** 2 + (uy - c.uy) ** 2)[air].sum() / (c.ux ** 2 + c.uy ** 2)[air].sum()))
        name = Path(path).parent.name if Path(path).parent.name != "checkpoints" else Path(path).stem
        s = np.array(stats)
        res["checkpoints"][name] = path
        res[f"{name}_div_rms"], res[f"{name}_div_ratio"] = float(s[:, 0].mean()), float(s[:, 1].mean())
        res[f"{name}_rel_l2"] = float(np.mean(errs))
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.wind_divergence", description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", action="append", default=None,
                    help="a surrogate checkpoint to measure beside the truth (repeat; default the shipped one)")
    ap.add_argument("--split", choices=("train", "val", "test"), default="test")
    ap.add_argument("--quick", action="store_true", help="the first 8 cases only (tests, make bench-quick)")
    ap.add_argument("--out", default=str(ROOT / "results" / "wind_divergence.json"))
    a = ap.parse_args(argv)
    ckpts = a.checkpoint or [str(ROOT / "checkpoints" / "wind_surrogate.pt")]
    missing = [c for c in ckpts if not Path(c).is_file()]
    if missing:
        ap.error(f"--checkpoint {missing[0]}: no such file")
    t0 = time.monotonic()
    res = run(ckpts, a.split, 8 if a.quick else 0)
    res["wall_s"] = round(time.monotonic() - t0, 1)
    print(f"{'field':<28}{'RMS div / cell':>16}{'div / du_x/dx':>15}{'rel L2':>9}")
    print(f"{'OpenFOAM truth':<28}{res['truth_div_rms']:>16.4f}{res['truth_div_ratio']:>15.3f}{'':>9}")
    for name in res["checkpoints"]:
        print(f"{name:<28}{res[f'{name}_div_rms']:>16.4f}{res[f'{name}_div_ratio']:>15.3f}"
              f"{res[f'{name}_rel_l2']:>9.4f}")
    print(f"{res['cases']} URANS cases of the {a.split} split")
    write_result(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
