"""Baselines: uniform error on a hand case, analytic model sanity, superposition of one building."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from protocol.layout import Layout, WindCondition, random_layout
from wind_server.baselines.analytic import AnalyticParams, analytic_field, rel_l2
from wind_server.baselines.superposition import superposition_field
from wind_server.baselines.uniform import uniform_field
from wind_server.geometry import solid_mask
from wind_server.surrogate.inference import Surrogate

DX = 914.4 / 128


def test_uniform_error_known_value() -> None:
    lay = Layout(np.array([[40 * DX, 40 * DX, 60 * DX, 60 * DX]]), None)
    wind = WindCondition(0.0, 10.0)
    f = uniform_field(lay, wind)
    air = solid_mask(lay) == 0
    assert (f.ux[~air] == 0).all() and np.allclose(f.ux[air], 10.0) and np.allclose(f.uy, 0.0, atol=1e-5)
    # truth = twice the free stream: error |10 - 20| / |20| = 0.5; truth = a quarter turn: sqrt(2)
    assert rel_l2(f.ux, f.uy, 2 * f.ux, 2 * f.uy, air) == pytest.approx(0.5, rel=1e-6)
    assert rel_l2(f.ux, f.uy, np.zeros_like(f.ux), f.ux.copy(), air) == pytest.approx(np.sqrt(2), rel=1e-5)


def test_analytic_wake_and_speedup() -> None:
    """With the hand-set constants (the fitted ones nearly switch the speed-ups off, see analytic_params.json)."""
    lay = Layout(np.array([[400.0, 400.0, 460.0, 460.0]]), None)
    wind = WindCondition(0.0, 10.0)
    f = analytic_field(lay, wind, params=AnalyticParams())
    speed = np.hypot(f.ux, f.uy)
    iy, ix_behind, ix_front = int(430 / DX), int(520 / DX), int(360 / DX)
    assert speed[iy, ix_behind] < 8.0 and speed[iy, ix_front] < 10.0      # wake and stagnation
    iy_side = int(475 / DX)
    assert speed[iy_side, int(430 / DX)] > 10.0                            # corner speed-up beside it
    assert (speed[solid_mask(lay) == 1] == 0).all() and np.isfinite(speed).all()
    assert f.model == "analytic" and f.ux.dtype == np.float32


def test_fitted_analytic_sanity() -> None:
    lay = Layout(np.array([[400.0, 400.0, 460.0, 460.0]]), None)
    f = analytic_field(lay, WindCondition(0.0, 10.0))
    speed = np.hypot(f.ux, f.uy)
    assert np.isfinite(speed).all() and speed.max() <= 20.0 + 1e-3
    assert speed[int(430 / DX), int(520 / DX)] < speed[int(430 / DX), int(100 / DX)]   # wake slower than upstream


def test_analytic_is_fast_on_a_district() -> None:
    lay = random_layout(5)
    analytic_field(lay, WindCondition(33.0, 5.0))
    f = analytic_field(lay, WindCondition(33.0, 5.0))
    assert f.compute_ms < 500


def test_superposition_of_one_building_is_the_surrogate(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    lay = Layout(np.array([[400.0, 400.0, 460.0, 460.0]]), None)
    wind = WindCondition(20.0, 6.0)
    sup = superposition_field(model, lay, wind)
    ref = model.predict([lay], [wind])[0]
    assert np.allclose(sup.ux, ref.ux, atol=1e-4) and np.allclose(sup.uy, ref.uy, atol=1e-4)
