"""Distillation data: the symmetry-averaged teacher (TTA8) and the pseudo-labelled districts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from protocol.layout import WindCondition, random_layout
from wind_server.data.augment import transform_layout, transform_scalar, transform_vector, transform_wind
from wind_server.geometry import solid_mask
from wind_server.surrogate.distill import predict_tta, pseudo_cases
from wind_server.surrogate.inference import Surrogate


def test_tta_is_exactly_equivariant(tiny_checkpoint: Path) -> None:
    """The average over the whole symmetry group commutes with every symmetry, whatever the network: for each s,
    TTA(s(layout), s(wind)) == s(TTA(layout, wind)) (vectors rotate, the pressure moves as a scalar)."""
    model = Surrogate.load(tiny_checkpoint)
    layout, wind = random_layout(5), WindCondition(37.0, 1.0)
    base = predict_tta(model, layout, wind)
    for s in (1, 3, 4, 6):
        moved = predict_tta(model, transform_layout(layout, s), transform_wind(wind, s))
        ux, uy = transform_vector(base[0], base[1], s)
        np.testing.assert_allclose(moved[0], ux, atol=2e-5)
        np.testing.assert_allclose(moved[1], uy, atol=2e-5)
        np.testing.assert_allclose(moved[2], transform_scalar(base[2], s), atol=2e-5)


def test_tta_with_identity_only_is_the_model(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    layout, wind = random_layout(6), WindCondition(200.0, 7.0)
    one, _ = model.predict_world_normalised([layout], [WindCondition(200.0, 1.0)])
    np.testing.assert_allclose(predict_tta(model, layout, wind, symmetries=(0,)), one[0], atol=1e-6)


def test_pseudo_cases_are_seeded_and_refuse_real_layouts(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    a = pseudo_cases(model, 2, seed0=123, progress=False)
    b = pseudo_cases(model, 2, seed0=123, progress=False)
    assert [c.name for c in a] == ["pseudo_123", "pseudo_124"]
    assert [c.wind.angle_deg for c in a] == [c.wind.angle_deg for c in b]
    assert 0.0 <= a[0].wind.angle_deg < 360.0 and a[0].wind.speed_ms == 1.0
    np.testing.assert_array_equal(a[0].solid, solid_mask(a[0].layout, 128))
    assert np.all(a[0].ux[a[0].solid > 0] == 0.0)
    np.testing.assert_array_equal(a[1].ux, b[1].ux)
    with pytest.raises(ValueError, match="equals a CFD layout"):
        pseudo_cases(model, 1, seed0=123, exclude_keys={a[0].layout_key}, progress=False)
