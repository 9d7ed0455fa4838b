"""Write a CFD pool for the simulator: the OpenFOAM cases of one split, as ``sim_server.cfd_pool`` reads them.

    python -m wind_server.data.pool --split train --out runs/cfd_pool/train.npz     # 216 cases, ~10 MB, ~5 s

The pilot then trains in the real fields of the training-split layouts (``python -m trainer.train --cfd-pool
runs/cfd_pool/train.npz``), each case at its 8 symmetries and its inlet speed drawn by the curriculum; the test
split stays unseen for ``benchmarks.validation``. Only the URANS truth goes in (never the steady labels).
Buildings keep the heights of the random district a case was made from (``random_layout(seed)``; the stored
rectangles are rounded 2D footprints).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from protocol.layout import Layout, random_layout
from wind_server.data.cases import Case
from wind_server.data.splits import assign_split
from wind_server.data.store import load_all_cases

POOL_FORMAT = "windsar-cfd-pool-v1"      # sim_server.cfd_pool.POOL_FORMAT (the reader checks it)
SPLITS = ("train", "val", "test", "all")


def sim_layout(case_layout: Layout, seed: int) -> Layout:
    """The case's layout with the heights of ``random_layout(seed)`` when that is the layout it was made from
    (the CFD cases store 2D rectangles rounded to 1e-3 ft); otherwise the stored rectangles as they are."""
    if seed >= 0:
        lay = random_layout(seed)
        if lay.n_buildings == case_layout.n_buildings and np.allclose(lay.buildings_m, case_layout.buildings_m,
                                                                      atol=1e-2):
            return lay
    return case_layout


def split_cases(split: str, cases: list[Case] | None = None) -> list[Case]:
    """The URANS cases of ``split`` ("all": every one), sorted by name."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    cases = load_all_cases() if cases is None else cases
    keep = [c for c in cases if c.fidelity == "urans" and (split == "all" or assign_split(c.layout_key) == split)]
    return sorted(keep, key=lambda c: c.name)


def pool_arrays(cases: list[Case]) -> dict[str, np.ndarray]:
    """The pool file's arrays (``sim_server.cfd_pool`` documents them) for ``cases``."""
    if not cases:
        raise ValueError("pool_arrays: no cases")
    layouts = [sim_layout(c.layout, c.seed) for c in cases]
    b = max(lay.n_buildings for lay in layouts)
    rects = np.full((len(cases), b, 4), np.nan)
    heights = np.full((len(cases), b), np.nan)
    for k, lay in enumerate(layouts):
        rects[k, :lay.n_buildings] = lay.buildings_m
        if lay.heights_m is not None:
            heights[k, :lay.n_buildings] = lay.heights_m
    return {"format": np.array(POOL_FORMAT), "names": np.array([c.name for c in cases]),
            "buildings_m": rects, "n_buildings": np.array([lay.n_buildings for lay in layouts], np.int64),
            "heights_m": heights, "district_m": np.array([lay.district_size_m for lay in layouts]),
            "angle_deg": np.array([c.wind.angle_deg for c in cases]),
            "ux": np.stack([c.ux for c in cases]).astype(np.float16),
            "uy": np.stack([c.uy for c in cases]).astype(np.float16)}


def write_pool(cases: list[Case], out: Path) -> Path:
    """Write the pool atomically (a half-written file never replaces a good one)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    arrays: dict[str, Any] = pool_arrays(cases)
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wind_server.data.pool", description=__doc__.split("\n")[0])
    ap.add_argument("--split", choices=SPLITS, default="train", help="which layouts (data/wind_split.json rule)")
    ap.add_argument("--out", type=Path, default=Path("runs/cfd_pool/train.npz"))
    args = ap.parse_args(argv)
    cases = split_cases(args.split)
    if not cases:
        print(f"error: no URANS case in split {args.split!r}; build the store: python -m wind_server.data.store "
              "build", file=sys.stderr)
        return 2
    path = write_pool(cases, args.out)
    print(json.dumps({"split": args.split, "cases": len(cases), "path": str(path), "bytes": path.stat().st_size}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
