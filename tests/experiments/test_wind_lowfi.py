"""experiments.wind_lowfi's metric, hand-computed, and its refusal of an unknown split."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.wind_lowfi import LowFiConfig, rel_l2_velocity, run


def test_rel_l2_velocity_over_air_only() -> None:
    """Truth (1, 0) on 2 air cells, prediction (1, 1) and (1, 0): ||(0, 1)|| / ||(1, 0), (1, 0)|| = 1 / sqrt 2;
    the solid cell's wild value does not count."""
    tx, ty = np.array([1.0, 1.0, 0.0]), np.zeros(3)
    ux, uy = np.array([1.0, 1.0, 50.0]), np.array([1.0, 0.0, 50.0])
    air = np.array([True, True, False])
    assert rel_l2_velocity(ux, uy, tx, ty, air) == pytest.approx(1 / np.sqrt(2))


def test_unknown_split_is_refused() -> None:
    with pytest.raises(ValueError, match="no cases in split"):
        run(LowFiConfig(split="holdout"))
