"""The paper's per-building method: the surrogate applied to each building alone, disturbances summed.

    U = U_in + sum_b (U_b - U_in),    U_b = surrogate(layout with building b only, same wind)

(the paper's Sec. 5.2 / Fig. 11 linear superposition, which it notes is inexact for many buildings), then 0 in the
full layout's solid cells. Costs one network pass per building (batched).
"""

from __future__ import annotations

import time

import numpy as np

from protocol.layout import Layout, WindCondition
from protocol.schemas import WindField
from wind_server.geometry import solid_mask
from wind_server.surrogate.inference import Surrogate


def superposition_field(model: Surrogate, layout: Layout, wind: WindCondition, batch: int = 49) -> WindField:
    """The superposed field (m/s, [iy, ix]); model "superposition"; p is None."""
    t0 = time.perf_counter()
    n = model.n
    unit = WindCondition(wind.angle_deg, 1.0)
    d = unit.unit_vector()
    sx = np.zeros((n, n), dtype=np.float64)
    sy = np.zeros((n, n), dtype=np.float64)
    singles = [Layout(layout.buildings_m[i:i + 1], None, layout.district_size_m) for i in range(layout.n_buildings)]
    for i in range(0, len(singles), batch):
        chunk = singles[i:i + batch]
        out, air = model.predict_world_normalised(chunk, [unit] * len(chunk))
        # outside its own building a single-building field's disturbance is u_b - d; inside it, the building
        # itself: the full-layout mask below zeroes those cells
        sx += (out[:, 0] - d[0] * air).sum(axis=0)
        sy += (out[:, 1] - d[1] * air).sum(axis=0)
    air_full = solid_mask(layout, n) == 0
    s = wind.speed_ms
    ux = np.where(air_full, (d[0] + sx) * s, 0.0).astype(np.float32)
    uy = np.where(air_full, (d[1] + sy) * s, 0.0).astype(np.float32)
    return WindField(ux=ux, uy=uy, dx_m=layout.district_size_m / n, p=None, wind=wind, model="superposition",
                     compute_ms=(time.perf_counter() - t0) * 1e3)
