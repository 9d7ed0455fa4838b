"""The wind-frame round trip: exact where the rotated cells land on the district's cell centres."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.wind_frame_resample import rotation_matrix, round_trip


@pytest.mark.parametrize("angle", [0.0, 90.0, 180.0, 270.0])
def test_axis_angles_round_trip_exactly(angle: float) -> None:
    """At a multiple of 90 deg and the district cell size the rotated grid is the district grid turned: every
    rotated cell centre is a district cell centre, so bilinear resampling is exact both ways."""
    rng = np.random.default_rng(0)
    ux, uy = rng.normal(size=(2, 32, 32)).astype(np.float32)
    solid = np.zeros((32, 32), np.uint8)
    _, m = rotation_matrix(angle, 32, 1.0)
    assert m == 32
    for masked in (False, True):
        bx, by, _ = round_trip(ux, uy, solid, angle, 1.0, masked)
        np.testing.assert_allclose(bx, ux, atol=1e-5)
        np.testing.assert_allclose(by, uy, atol=1e-5)


def test_oblique_grid_holds_the_turned_square() -> None:
    """At 45 deg the turned square needs side n * sqrt 2 cells (rounded up to a multiple of 16)."""
    _, m = rotation_matrix(45.0, 128, 1.0)
    assert m == 192 and m >= 128 * np.sqrt(2.0)
    _, m2 = rotation_matrix(45.0, 128, float(np.sqrt(2.0)))
    assert m2 == 128
