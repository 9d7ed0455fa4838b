"""Training in real OpenFOAM wind: a pool of CFD cases (layout + time-mean field), each flown at its 8 symmetries.

A pool file (npz, no pickles; written by ``python -m wind_server.data.pool``) holds C cases:

* ``format``: ``"windsar-cfd-pool-v1"``; ``names`` (C,) str
* ``buildings_m`` (C, B, 4) float64 ``[x0, y0, x1, y1]`` in the district frame, rows past ``n_buildings`` NaN
* ``n_buildings`` (C,) int; ``heights_m`` (C, B) float64 (NaN: unknown, the sim's default height)
* ``district_m`` (C,) float64; ``angle_deg`` (C,) the inlet direction (towards, deg CCW from east)
* ``ux``, ``uy`` (C, N, N) float16, ``[iy, ix]``: U / U_in (Reynolds-independent to 0.14 % on these cases), 0 in
  solid cells

Case ``c`` at symmetry ``s`` (``protocol.symmetry``) is one (layout, direction) pair; an episode draws a pair
uniformly, its inlet speed from the task, and flies the field U / U_in x speed. The direction is the case's own
(turned by ``s``), so the env's draw takes it from the pool: a random-wind episode flies it as it is, a headwind
episode picks a start / target pair facing it (``headwind_pair``).
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from protocol.layout import Layout, WindCondition
from protocol.schemas import WindField
from protocol.symmetry import N_SYMMETRIES, transform_angle, transform_layout, transform_vector
from sim_server.wind import Episode, WindSource

POOL_FORMAT = "windsar-cfd-pool-v1"
POOL_KEYS = ("format", "names", "buildings_m", "n_buildings", "heights_m", "district_m", "angle_deg", "ux", "uy")
MAKE_POOL_HINT = "make one: python -m wind_server.data.pool --split train --out runs/cfd_pool/train.npz"


class CfdPool:
    """The cases of a pool file; ``layout(c, s)`` is cached so that an env keeps one object per pair (the sim
    matches layouts by identity and builds each distinct district once)."""

    def __init__(self, path: str | Path, symmetries: int = N_SYMMETRIES) -> None:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"CFD pool {path} not found; {MAKE_POOL_HINT}")
        if not 1 <= symmetries <= N_SYMMETRIES:
            raise ValueError(f"CfdPool: symmetries must be in 1..{N_SYMMETRIES}, got {symmetries}")
        try:
            with np.load(path, allow_pickle=False) as d:
                arrays = {k: d[k] for k in d.files}
        except (OSError, EOFError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(f"CFD pool {path}: not a readable npz ({e}); {MAKE_POOL_HINT}") from None
        missing = [k for k in POOL_KEYS if k not in arrays]
        if missing:
            raise ValueError(f"CFD pool {path}: missing keys {missing}; {MAKE_POOL_HINT}")
        if str(arrays["format"]) != POOL_FORMAT:
            raise ValueError(f"CFD pool {path}: format {str(arrays['format'])!r}, expected {POOL_FORMAT!r}")
        self.path = path
        self.names = [str(v) for v in arrays["names"]]
        self.ux, self.uy = arrays["ux"], arrays["uy"]
        c = len(self.names)
        if c == 0 or self.ux.shape[0] != c or self.uy.shape != self.ux.shape or self.ux.shape[1] != self.ux.shape[2]:
            raise ValueError(f"CFD pool {path}: {c} names but fields {self.ux.shape} / {self.uy.shape}; need "
                             "(C, N, N) each with C >= 1")
        if not (np.isfinite(self.ux).all() and np.isfinite(self.uy).all()):
            raise ValueError(f"CFD pool {path}: non-finite values in ux / uy; rebuild it ({MAKE_POOL_HINT})")
        self.angle_deg = np.asarray(arrays["angle_deg"], np.float64)
        self.symmetries = int(symmetries)
        self._base: list[Layout] = []
        for k in range(c):
            nb = int(arrays["n_buildings"][k])
            h = arrays["heights_m"][k, :nb]
            self._base.append(Layout(arrays["buildings_m"][k, :nb], None if np.isnan(h).any() else h,
                                     float(arrays["district_m"][k])))
        self._layouts: dict[tuple[int, int], Layout] = {}
        self._pair_of: dict[int, tuple[int, int]] = {}

    def __len__(self) -> int:
        """Cases in the pool (each flown at ``symmetries`` directions)."""
        return len(self.names)

    @property
    def pairs(self) -> int:
        """Distinct (layout, direction) pairs."""
        return len(self) * self.symmetries

    def layout(self, c: int, s: int) -> Layout:
        key = (int(c), int(s))
        lay = self._layouts.get(key)
        if lay is None:
            lay = transform_layout(self._base[key[0]], key[1])
            self._layouts[key] = lay
            self._pair_of[id(lay)] = key
        return lay

    def draw(self, rng: np.random.Generator) -> Layout:
        """A uniform (case, symmetry) pair's layout."""
        return self.layout(int(rng.integers(len(self))), int(rng.integers(self.symmetries)))

    def pair_of(self, layout: Layout) -> tuple[int, int] | None:
        """(case, symmetry) of a layout this pool made, else None."""
        return self._pair_of.get(id(layout))

    def angle_of(self, layout: Layout) -> float | None:
        """The inlet direction (deg) of a pool layout, else None."""
        pair = self.pair_of(layout)
        return None if pair is None else transform_angle(float(self.angle_deg[pair[0]]), pair[1])

    def field(self, layout: Layout, speed_ms: float) -> WindField:
        """The OpenFOAM field of a pool layout at inlet ``speed_ms``, m/s."""
        pair = self.pair_of(layout)
        if pair is None:
            raise KeyError("CfdPool.field: this layout was not drawn from the pool")
        c, s = pair
        ux, uy = transform_vector(self.ux[c].astype(np.float32), self.uy[c].astype(np.float32), s)
        wind = WindCondition(transform_angle(float(self.angle_deg[c]), s), float(speed_ms))
        return WindField((ux * speed_ms).astype(np.float32), (uy * speed_ms).astype(np.float32),
                         layout.district_size_m / ux.shape[0], wind=wind, model="openfoam")

    def describe(self) -> dict[str, Any]:
        return {"path": str(self.path), "cases": len(self), "symmetries": self.symmetries}


def headwind_pair(sample: Callable[[], tuple[np.ndarray, np.ndarray]], angle_deg: float, jitter_deg: float,
                  tries: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A (start, target) pair with the wind (towards ``angle_deg``) blowing from the target to the start.

    ``sample()`` draws a pair (the env's spawn rule); either order is used, so each draw offers two headings. The
    first within ``jitter_deg`` is taken; after ``tries`` draws, the closest seen (on the 216 training cases x 8:
    2000 episodes all within 15 deg, median 7.7 deg; 32 tries left 1.3 % up to 22 deg)."""
    best, best_err = None, math.inf
    for _ in range(max(1, tries)):
        a, b = sample()
        for start, target in ((a, b), (b, a)):
            d = start[:2] - target[:2]
            heading = math.degrees(math.atan2(d[1], d[0]))
            err = abs((heading - angle_deg + 180.0) % 360.0 - 180.0)
            if err <= jitter_deg:
                return start, target
            if err < best_err:
                best, best_err = (start, target), err
    assert best is not None
    return best


class CfdPoolWind(WindSource):
    """The wind of a ``CfdPool``: each episode flies its pool layout's OpenFOAM field at the drawn speed (the
    env must draw its layouts from the same pool: ``SimConfig.cfd_pool_file``)."""

    name = "cfd_pool"

    def __init__(self, pool: CfdPool) -> None:
        super().__init__()
        self.pool = pool

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        out: list[Episode] = []
        for i in env_ids:
            layout, wind = self._drawn(i)
            if wind.speed_ms <= 0.0:
                out.append((layout, wind, None))
                continue
            f = self.pool.field(layout, wind.speed_ms)
            assert f.wind is not None
            if abs((f.wind.angle_deg - wind.angle_deg + 180.0) % 360.0 - 180.0) > 1e-6:
                raise RuntimeError(f"CfdPoolWind: env {i} drew wind towards {wind.angle_deg:.1f} deg but its pool "
                                   f"case blows towards {f.wind.angle_deg:.1f} deg; the env must take the direction "
                                   "from the pool (DistrictCore._draw)")
            out.append((layout, wind, f))
        return out

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        return self.pool.field(layout, wind.speed_ms) if wind.speed_ms > 0 else None

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, **self.pool.describe()}
