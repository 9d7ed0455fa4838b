"""Street-grid layouts: a Manhattan-like district built from named parameters (the paper's validation, Sec. 5.3).

The layout is written in the frame of its street grid: avenues run along +y, cross streets along +x, blocks are
axis-aligned rectangles (so the one layout format, DESIGN.md, holds them), and every block runs up to the
district edge where the grid cuts it. The grid's +y axis points ``grid_north_offset_deg`` EAST of true north
(Manhattan's avenues run ~29 deg east of north). A meteorological "wind from phi" (true azimuth, clockwise from
north) then blows towards ``angle_deg = 270 - phi + grid_north_offset_deg`` in the layout frame (DESIGN.md's
rule ``270 - phi`` is the special case of an offset of 0): from the northwest (315) -> 344 deg, i.e. nearly
along the cross streets towards +x; from the southeast (135) -> 164 deg.

    python -m protocol.street_grid --out data/manhattan/manhattan.json     # the validation district

This module depends on numpy and ``protocol.layout`` only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocol.dataclass_cli import add_dataclass_args, dataclass_from_args
from protocol.layout import DISTRICT_SIZE_M, FT_TO_M, Layout, LayoutError, WindCondition


@dataclass(frozen=True)
class StreetGridConfig:
    """A regular grid of blocks (all lengths in feet, as Manhattan's are specified; heights in metres).

    Attributes:
        block_x_ft / block_y_ft: block size along the cross streets (x) / along the avenues (y).
        avenue_ft: width of an avenue (the gaps between block columns, running along y).
        street_ft: width of a cross street (the gaps between block rows, running along x).
        origin_x_ft / origin_y_ft: where the first block column / row starts (negative: cut by the edge).
        district_ft: side of the square district.
        height_range_m: block heights uniform in this range (the training layouts' 61-122 m), drawn with
            ``default_rng(height_seed)`` in block order.
        grid_north_offset_deg: how far the grid's +y axis points east of true north.
    """

    block_x_ft: float = 800.0
    block_y_ft: float = 200.0
    avenue_ft: float = 100.0
    street_ft: float = 60.0
    origin_x_ft: float = -350.0
    origin_y_ft: float = -100.0
    district_ft: float = DISTRICT_SIZE_M / FT_TO_M
    height_range_m: tuple[float, float] = (61.0, 122.0)
    height_seed: int = 5301
    grid_north_offset_deg: float = 29.0

    def __post_init__(self) -> None:
        for name in ("block_x_ft", "block_y_ft", "avenue_ft", "street_ft", "district_ft"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise LayoutError(f"StreetGridConfig.{name}: must be a positive number of feet, got {v!r}")
        lo, hi = self.height_range_m
        if not 0 < lo <= hi:
            raise LayoutError(f"StreetGridConfig.height_range_m: need 0 < low <= high, got {self.height_range_m}")

    def to_json_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["height_range_m"] = list(self.height_range_m)
        return d


STREET_STREAM = 0x53545245  # "STRE": second entropy word of a random street grid's rng


def random_street_grid(seed: int) -> StreetGridConfig:
    """A Manhattan-like variant for training data (never the validation grid's exact parameters): long block
    sides 300-900 ft, short 150-400 ft, avenues 60-150 ft, cross streets 40-100 ft, the long side along x or y
    (even odds), the grid's origin uniform over one period, heights seeded by ``seed``; drawn with
    ``default_rng((seed, STREET_STREAM))``."""
    rng = np.random.default_rng((seed, STREET_STREAM))
    long_ft, short_ft = rng.uniform(300.0, 900.0), rng.uniform(150.0, 400.0)
    avenue_ft, street_ft = rng.uniform(60.0, 150.0), rng.uniform(40.0, 100.0)
    bx, by = (long_ft, short_ft) if rng.uniform() < 0.5 else (short_ft, long_ft)
    ox, oy = -rng.uniform(0.0, bx + avenue_ft), -rng.uniform(0.0, by + street_ft)
    return StreetGridConfig(block_x_ft=round(bx, 3), block_y_ft=round(by, 3), avenue_ft=round(avenue_ft, 3),
                            street_ft=round(street_ft, 3), origin_x_ft=round(ox, 3), origin_y_ft=round(oy, 3),
                            height_seed=seed)


def wind_from_azimuth(phi_deg: float, speed_ms: float, grid_north_offset_deg: float) -> WindCondition:
    """The wind condition, in the grid's frame, of a wind blowing FROM true azimuth ``phi_deg`` (0 = north,
    clockwise), e.g. 315 for the northwest."""
    return WindCondition((270.0 - phi_deg + grid_north_offset_deg) % 360.0, speed_ms)


def _intervals(origin: float, block: float, gap: float, size: float) -> list[tuple[float, float]]:
    """Block extents [a, b] along one axis, clipped to [0, size], with a period of block + gap."""
    out, period = [], block + gap
    k0 = math.floor(-origin / period) - 1
    for k in range(k0, k0 + int(size / period) + 4):
        a, b = origin + k * period, origin + k * period + block
        a, b = max(a, 0.0), min(b, size)
        if b - a > 1e-6:
            out.append((a, b))
    return out


def street_grid_layout(cfg: StreetGridConfig = StreetGridConfig()) -> Layout:
    """The grid's blocks as a Layout in metres (block order: rows south to north, columns west to east)."""
    xs = _intervals(cfg.origin_x_ft, cfg.block_x_ft, cfg.avenue_ft, cfg.district_ft)
    ys = _intervals(cfg.origin_y_ft, cfg.block_y_ft, cfg.street_ft, cfg.district_ft)
    rects = np.array([[x0, y0, x1, y1] for (y0, y1) in ys for (x0, x1) in xs], dtype=np.float64) * FT_TO_M
    if rects.shape[0] == 0:
        raise LayoutError("street grid: the parameters leave no block inside the district")
    heights = np.asarray(np.random.default_rng(cfg.height_seed).uniform(*cfg.height_range_m, size=rects.shape[0]))
    return Layout(rects, heights, cfg.district_ft * FT_TO_M)


def street_grid_json(cfg: StreetGridConfig, wind: WindCondition | None = None) -> dict[str, Any]:
    """The layout JSON (DESIGN.md form, metres) with the grid's parameters under ``street_grid`` (readers ignore
    unknown keys)."""
    d = street_grid_layout(cfg).to_json_dict(wind)
    d["street_grid"] = cfg.to_json_dict()
    d["street_grid"]["command"] = "python -m protocol.street_grid"
    return d


# The paper's four validation cases (Sec. 5.3, Fig. 14): from the northwest and from the southeast, 5 and 10 m/s.
VALIDATION_CASES: dict[str, tuple[float, float]] = {
    "nw_5ms": (315.0, 5.0), "nw_10ms": (315.0, 10.0), "se_5ms": (135.0, 5.0), "se_10ms": (135.0, 10.0)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m protocol.street_grid", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="layout JSON to write (e.g. data/manhattan/manhattan.json)")
    flags = add_dataclass_args(p, StreetGridConfig)
    a = p.parse_args(argv)
    try:
        cfg = dataclass_from_args(StreetGridConfig, a, flags)
        d = street_grid_json(cfg)
    except LayoutError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    d["validation_cases"] = {k: wind_from_azimuth(phi, s, cfg.grid_north_offset_deg).to_json_dict()
                             | {"from_azimuth_deg": phi} for k, (phi, s) in VALIDATION_CASES.items()}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(d, indent=1))
    print(json.dumps({"out": str(out), "buildings": len(d["buildings"]), "district_m": d["district_size"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
