"""District layouts and wind conditions: the one layout format used by files, messages, data sets and CLIs.

Frame and units (see docs/DESIGN.md): metres, origin at the district's south-west corner, x east, y north, z up.
A building is an axis-aligned rectangle ``[xmin, ymin, xmax, ymax]`` in that frame. Grids over the district are
indexed ``[iy, ix]`` with N x N cells of side ``dx = L / N`` and cell centres at ``((ix + 0.5) dx, (iy + 0.5) dx)``.

The JSON form is::

    {"units": "m", "district_size": 914.4,
     "buildings": [[xmin, ymin, xmax, ymax], ...],
     "heights": [h0, h1, ...],
     "wind": {"angle_deg": 30.0, "speed_ms": 9.0}}

``units`` is "m" or "ft" (the shared data sets use "ft"; coordinates and ``district_size`` are converted on read).
``heights`` is optional and always in metres (DESIGN.md). ``wind`` is optional. Every reader goes through
:meth:`Layout.from_json_dict`, which rejects bad input with a :class:`LayoutError` naming the field.

This module depends on numpy only (``protocol/`` imports nothing else of the project).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MAX_BUILDINGS = 256
"""Largest number of buildings a reader accepts (a real-city grid of 16 x 16 blocks fits)."""
DISTRICT_SIZE_M = 914.4
"""Default district side: 3000 ft."""
DEFAULT_GRID_N = 128
"""Cells per side of a district's wind grid (N x N, dx = L / N): the surrogate's, the OpenFOAM sampling's and the
simulator's default, defined here only."""
FT_TO_M = 0.3048
MAX_WIND_SPEED_MS = 100.0
"""Readers reject inlet speeds above this (the training distribution is INLET_SPEED_RANGE_MS)."""
INLET_SPEED_RANGE_MS: tuple[float, float] = (1.3, 20.0)
"""The inlet (free-stream) speeds the project trains and evaluates in, m/s (the paper's range): the one home of
this fact (the curriculum, the tasks, the wind server's training data and the benchmarks import it)."""
DISTRICT_RANGE_M = (50.0, 20_000.0)
"""Sensible district sides a reader accepts (a 50 m district holds one building; 20 km is a whole city)."""
_UNITS = {"m": 1.0, "ft": FT_TO_M}
_EDGE_TOL_M = 1e-6


class LayoutError(ValueError):
    """A layout or wind condition is malformed. The message names the offending field."""


@dataclass(frozen=True)
class WindCondition:
    """Inlet (free-stream) wind of one case.

    Attributes:
        angle_deg: direction the wind blows TOWARDS, degrees counter-clockwise from +x (east).
            A meteorological "wind from phi" (clockwise from north) is ``angle_deg = 270 - phi``.
        speed_ms: inlet speed in m/s.
    """

    angle_deg: float
    speed_ms: float

    def __post_init__(self) -> None:
        for name in ("angle_deg", "speed_ms"):
            v = getattr(self, name)
            if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
                object.__setattr__(self, name, float(v))
        if not (isinstance(self.angle_deg, float) and math.isfinite(self.angle_deg)):
            raise LayoutError(f"wind.angle_deg: must be a finite number, got {self.angle_deg!r}")
        if not (isinstance(self.speed_ms, float) and math.isfinite(self.speed_ms)):
            raise LayoutError(f"wind.speed_ms: must be a finite number, got {self.speed_ms!r}")
        if not 0.0 <= self.speed_ms <= MAX_WIND_SPEED_MS:
            raise LayoutError(f"wind.speed_ms: must be in [0, {MAX_WIND_SPEED_MS}] m/s, got {self.speed_ms}")

    def unit_vector(self) -> np.ndarray:
        """(2,) float64 unit vector the wind blows towards, district frame."""
        a = math.radians(self.angle_deg)
        return np.array([math.cos(a), math.sin(a)])

    def velocity_ms(self) -> np.ndarray:
        """(2,) float64 free-stream velocity [ux, uy] in m/s."""
        return self.speed_ms * self.unit_vector()

    def to_json_dict(self) -> dict[str, float]:
        return {"angle_deg": float(self.angle_deg), "speed_ms": float(self.speed_ms)}

    @staticmethod
    def from_json_dict(d: Any) -> "WindCondition":
        if not isinstance(d, dict):
            raise LayoutError(f"wind: must be an object with angle_deg and speed_ms, got {type(d).__name__}")
        for key in ("angle_deg", "speed_ms"):
            if key not in d:
                raise LayoutError(f"wind.{key}: missing")
            if isinstance(d[key], bool) or not isinstance(d[key], (int, float)):
                raise LayoutError(f"wind.{key}: must be a number, got {d[key]!r}")
        return WindCondition(float(d["angle_deg"]), float(d["speed_ms"]))


@dataclass(frozen=True, eq=False)
class Layout:
    """A district: axis-aligned rectangular buildings in the district frame.

    Attributes:
        buildings_m: (n, 4) float64 ``[xmin, ymin, xmax, ymax]`` in metres.
        heights_m: (n,) float64 building heights in metres, or None when unknown (2D data sets).
        district_size_m: side of the square district in metres.
    """

    buildings_m: np.ndarray
    heights_m: np.ndarray | None = None
    district_size_m: float = DISTRICT_SIZE_M

    def __post_init__(self) -> None:
        b = np.asarray(self.buildings_m, dtype=np.float64)
        if b.size == 0:
            b = b.reshape(0, 4)
        object.__setattr__(self, "buildings_m", b)
        if self.heights_m is not None:
            object.__setattr__(self, "heights_m", np.asarray(self.heights_m, dtype=np.float64))
        _validate(self)
        b.setflags(write=False)
        if self.heights_m is not None:
            self.heights_m.setflags(write=False)

    @property
    def n_buildings(self) -> int:
        return int(self.buildings_m.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Layout):
            return NotImplemented
        h_self, h_other = self.heights_m, other.heights_m
        if h_self is None or h_other is None:
            same_h = h_self is None and h_other is None
        else:
            same_h = np.array_equal(h_self, h_other)
        return (self.district_size_m == other.district_size_m and same_h
                and np.array_equal(self.buildings_m, other.buildings_m))

    __hash__ = None  # type: ignore[assignment]

    def to_json_dict(self, wind: WindCondition | None = None) -> dict[str, Any]:
        """The DESIGN.md JSON form in metres (``wind`` added when given)."""
        d: dict[str, Any] = {"units": "m", "district_size": float(self.district_size_m),
                             "buildings": self.buildings_m.tolist()}
        if self.heights_m is not None:
            d["heights"] = self.heights_m.tolist()
        if wind is not None:
            d["wind"] = wind.to_json_dict()
        return d

    @staticmethod
    def from_json_dict(d: Any) -> tuple["Layout", WindCondition | None]:
        """Parse and validate the DESIGN.md JSON form; returns the layout and its wind (or None)."""
        if not isinstance(d, dict):
            raise LayoutError(f"layout: must be a JSON object, got {type(d).__name__}")
        units = d.get("units", "m")
        if units not in _UNITS:
            raise LayoutError(f"units: unknown units {units!r}; use 'm' or 'ft'")
        scale = _UNITS[units]
        size = d.get("district_size", DISTRICT_SIZE_M / scale)
        if isinstance(size, bool) or not isinstance(size, (int, float)) or not math.isfinite(size) or size <= 0:
            raise LayoutError(f"district_size: must be a positive finite number, got {size!r}")
        lo, hi = DISTRICT_RANGE_M
        if not lo <= size * scale <= hi:   # a reader's check: a Layout object itself may be any size
            raise LayoutError(f"district_size: {size * scale:g} m is outside the sensible range [{lo:g}, {hi:g}] m "
                              "(check the units: \"units\": \"m\" or \"ft\")")
        if "buildings" not in d:
            raise LayoutError("buildings: missing (a list of [xmin, ymin, xmax, ymax])")
        raw = d["buildings"]
        if not isinstance(raw, list):
            raise LayoutError(f"buildings: must be a list, got {type(raw).__name__}")
        if len(raw) > MAX_BUILDINGS:
            raise LayoutError(f"buildings: {len(raw)} buildings exceed the maximum of {MAX_BUILDINGS}")
        for i, r in enumerate(raw):
            if not isinstance(r, (list, tuple)) or len(r) != 4:
                raise LayoutError(f"buildings[{i}]: must be [xmin, ymin, xmax, ymax], got {r!r}")
            for v in r:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise LayoutError(f"buildings[{i}]: entries must be numbers, got {r!r}")
        buildings = np.array(raw, dtype=np.float64).reshape(-1, 4) * scale
        heights = None
        if d.get("heights") is not None:
            h = d["heights"]
            if not isinstance(h, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in h):
                raise LayoutError("heights: must be a list of numbers (metres)")
            heights = np.array(h, dtype=np.float64)
        wind = WindCondition.from_json_dict(d["wind"]) if d.get("wind") is not None else None
        return Layout(buildings, heights, float(size) * scale), wind


def _validate(layout: Layout) -> None:
    b, size = layout.buildings_m, layout.district_size_m
    if not (isinstance(size, (int, float)) and math.isfinite(size) and size > 0):
        raise LayoutError(f"district_size: must be a positive finite number, got {size!r}")
    if b.ndim != 2 or b.shape[1] != 4:
        raise LayoutError(f"buildings: must have shape (n, 4), got {b.shape}")
    if b.shape[0] > MAX_BUILDINGS:
        raise LayoutError(f"buildings: {b.shape[0]} buildings exceed the maximum of {MAX_BUILDINGS}")
    bad = ~np.isfinite(b).all(axis=1)
    if bad.any():
        raise LayoutError(f"buildings[{int(np.argmax(bad))}]: non-finite coordinate")
    for cond, what in ((b[:, 0] >= b[:, 2], "xmin >= xmax"), (b[:, 1] >= b[:, 3], "ymin >= ymax")):
        if cond.any():
            i = int(np.argmax(cond))
            raise LayoutError(f"buildings[{i}]: {what} in {b[i].tolist()}")
    outside = (b[:, :2] < -_EDGE_TOL_M).any(axis=1) | (b[:, 2:] > size + _EDGE_TOL_M).any(axis=1)
    if outside.any():
        i = int(np.argmax(outside))
        raise LayoutError(f"buildings[{i}]: {b[i].tolist()} lies outside the district [0, {size}] m")
    h = layout.heights_m
    if h is not None:
        if h.shape != (b.shape[0],):
            raise LayoutError(f"heights: expected {b.shape[0]} values (one per building), got shape {h.shape}")
        if not np.isfinite(h).all() or (h <= 0).any():
            raise LayoutError("heights: every height must be a positive finite number of metres")


def load_layout_file(path: str | Path) -> tuple[Layout, WindCondition | None]:
    """Read a layout JSON file (DESIGN.md format). Raises LayoutError with the file name on bad content."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise LayoutError(f"{p}: no such layout file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise LayoutError(f"{p}: not valid JSON ({e})") from None
    try:
        return Layout.from_json_dict(d)
    except LayoutError as e:
        raise LayoutError(f"{p}: {e}") from None


def random_layout(seed: int, n_buildings: int = 49, side_range_m: tuple[float, float] = (39.624, 79.248),
                  min_gap_m: float = 9.144, height_range_m: tuple[float, float] = (61.0, 122.0),
                  district_size_m: float = DISTRICT_SIZE_M, max_tries: int = 200_000) -> Layout:
    """Random non-overlapping buildings by rejection sampling with ``numpy.random.default_rng(seed)``.

    Defaults follow the paper (Sec. 4.2) and the shared data sets: 49 buildings, sides uniform in 130-260 ft
    (39.6-79.2 m), at least 30 ft (9.1 m) apart, heights uniform in 200-400 ft (61-122 m), inside a 3000 ft square.
    """
    rng = np.random.default_rng(seed)
    lo, hi = side_range_m
    boxes = np.zeros((0, 4))
    for _ in range(max_tries):
        if boxes.shape[0] == n_buildings:
            break
        w, d = rng.uniform(lo, hi, size=2)
        x0 = rng.uniform(0.0, district_size_m - w)
        y0 = rng.uniform(0.0, district_size_m - d)
        cand = np.array([x0, y0, x0 + w, y0 + d])
        if boxes.shape[0]:
            sep = ((cand[0] - min_gap_m < boxes[:, 2]) & (boxes[:, 0] < cand[2] + min_gap_m)
                   & (cand[1] - min_gap_m < boxes[:, 3]) & (boxes[:, 1] < cand[3] + min_gap_m))
            if sep.any():
                continue
        boxes = np.vstack([boxes, cand])
    if boxes.shape[0] < n_buildings:
        raise LayoutError(f"random_layout(seed={seed}): placed only {boxes.shape[0]} of {n_buildings} buildings "
                          f"in {max_tries} tries; use fewer or smaller buildings or a smaller gap")
    heights = rng.uniform(*height_range_m, size=n_buildings)
    return Layout(boxes, heights, district_size_m)


def cell_centres_m(n: int, district_size_m: float = DISTRICT_SIZE_M) -> np.ndarray:
    """(n,) float64 cell-centre coordinates ``(i + 0.5) * L / n`` along one axis, metres."""
    return (np.arange(n) + 0.5) * (district_size_m / n)


def rasterize_solid(layout: Layout, n: int = DEFAULT_GRID_N) -> np.ndarray:
    """(n, n) uint8 ``[iy, ix]`` mask: 1 where the cell CENTRE lies in a building (inclusive edges, like
    OpenFOAM's boxToCell), 0 in air."""
    c = cell_centres_m(n, layout.district_size_m)
    b = layout.buildings_m
    in_x = (c[None, :] >= b[:, 0:1]) & (c[None, :] <= b[:, 2:3])  # (nb, n) over ix
    in_y = (c[None, :] >= b[:, 1:2]) & (c[None, :] <= b[:, 3:4])  # (nb, n) over iy
    solid = np.einsum("bi,bj->ij", in_y.astype(np.int32), in_x.astype(np.int32)) > 0
    return solid.astype(np.uint8)
