"""Uniform free-stream baseline: U = U_in d everywhere in air, 0 in solid cells (the CFD's mask)."""

from __future__ import annotations

import numpy as np

from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition
from protocol.schemas import WindField
from wind_server.geometry import solid_mask


def uniform_field(layout: Layout, wind: WindCondition, n: int = DEFAULT_GRID_N) -> WindField:
    """The inlet velocity in every air cell (m/s, [iy, ix]); model "uniform"."""
    f = WindField.uniform(wind, n, layout.district_size_m)
    air = solid_mask(layout, n) == 0
    return WindField(ux=np.where(air, f.ux, 0).astype(np.float32), uy=np.where(air, f.uy, 0).astype(np.float32),
                     dx_m=f.dx_m, p=None, wind=wind, model="uniform")
