"""What does a wind-frame network pay for resampling? (measured on the truth itself)

``python -m experiments.wind_frame_resample [--split test] [--out results/wind_frame_resample.json]``

A network that works in the frame where the wind blows along +x needs the OpenFOAM truth in that frame for
training and must resample its prediction back onto the district's 128 x 128 grid, where it is judged and
served. This round trip (district grid -> rotated grid -> district grid) is applied to the truth itself: its
relative L2 of velocity (air cells) is an error floor that no wind-frame model can go below, and the rotated
grid's size (it must hold the turned square: side L (|cos a| + |sin a|)) sets its cost against the 128-cell
network. Two interpolations: plain bilinear (solid cells count as zero velocity) and air-masked bilinear
(normalised by the interpolated air fraction, so walls do not drag the flow to zero).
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
SCALES = (0.5, 0.75, 1.0, float(np.sqrt(2.0)))
"""Rotated-grid cell size in units of the district cell dx (sqrt 2: the turned square fits 128 cells)."""


def rotation_matrix(angle_deg: float, n: int, scale: float) -> tuple[np.ndarray, int]:
    """(2 x 3 affine map from rotated-grid pixel (col, row) to district pixel, m cells per side): rotated cell
    (i, j) sits at C + R(angle) * scale * ((j, i) - (m - 1) / 2), C the district centre."""
    th = np.deg2rad(angle_deg)
    m = int(np.ceil(n * (abs(np.cos(th)) + abs(np.sin(th))) / scale / 16.0 - 1e-9) * 16)
    r = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) * scale
    c = np.full(2, (n - 1) / 2.0)
    t = c - r @ np.full(2, (m - 1) / 2.0)
    return np.hstack([r, t[:, None]]), m


def round_trip(ux: np.ndarray, uy: np.ndarray, solid: np.ndarray, angle_deg: float, scale: float,
               masked: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """The velocity moved to the wind frame and back (bilinear both ways), and the rotated grid's side."""
    import cv2
    n = solid.shape[0]
    a, m = rotation_matrix(angle_deg, n, scale)
    to_w, to_d = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, cv2.INTER_LINEAR
    air = (solid == 0).astype(np.float32)
    out = []
    if not masked:
        for f in (ux, uy):
            w = cv2.warpAffine(f.astype(np.float32), a, (m, m), flags=to_w, borderValue=0)
            out.append(cv2.warpAffine(w, a, (n, n), flags=to_d, borderValue=0))
        return out[0], out[1], m
    wa = cv2.warpAffine(air, a, (m, m), flags=to_w, borderValue=0)
    air_w = (wa > 0.5).astype(np.float32)
    back_air = cv2.warpAffine(air_w, a, (n, n), flags=to_d, borderValue=0)
    for f in (ux, uy):
        w = cv2.warpAffine(f.astype(np.float32) * air, a, (m, m), flags=to_w, borderValue=0)
        w = np.where(wa > 1e-6, w / np.maximum(wa, 1e-6), 0.0).astype(np.float32)
        b = cv2.warpAffine(w * air_w, a, (n, n), flags=to_d, borderValue=0)
        out.append(np.where(back_air > 1e-6, b / np.maximum(back_air, 1e-6), 0.0))
    return out[0], out[1], m


def run(split: str) -> dict[str, Any]:
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases
    cases = [c for c in load_all_cases() if assign_split(c.layout_key) == split]
    rows = []
    for masked in (False, True):
        for scale in SCALES:
            errs, sides = [], []
            for c in cases:
                bx, by, m = round_trip(c.ux, c.uy, c.solid, c.wind.angle_deg, scale, masked)
                air = c.solid == 0
                e = ((bx - c.ux) ** 2 + (by - c.uy) ** 2)[air].sum()
                errs.append(float(np.sqrt(e / max(float((c.ux ** 2 + c.uy ** 2)[air].sum()), 1e-12))))
                sides.append(m)
            rows.append({"interpolation": "air-masked bilinear" if masked else "bilinear",
                         "cell_m": round(scale * cases[0].layout.district_size_m / cases[0].solid.shape[0], 3),
                         "scale": scale, "round_trip_rel_l2_mean": float(np.mean(errs)),
                         "round_trip_rel_l2_max": float(np.max(errs)),
                         "grid_side_mean": float(np.mean(sides)), "grid_side_max": int(max(sides)),
                         "cells_vs_128_mean": float(np.mean(np.square(sides)) / 128 ** 2)})
    return {"split": split, "cases": len(cases), "rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.wind_frame_resample", description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="test", choices=["train", "val", "test"])
    ap.add_argument("--out", default=str(ROOT / "results" / "wind_frame_resample.json"))
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    res = run(a.split)
    res["wall_s"] = round(time.monotonic() - t0, 1)
    print(f"{'interpolation':<22}{'cell m':>8}{'round-trip relL2':>18}{'max':>8}{'cells vs 128^2':>16}")
    for r in res["rows"]:
        print(f"{r['interpolation']:<22}{r['cell_m']:>8.2f}{r['round_trip_rel_l2_mean']:>18.4f}"
              f"{r['round_trip_rel_l2_max']:>8.4f}{r['cells_vs_128_mean']:>16.2f}")
    write_result(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
