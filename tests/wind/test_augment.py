"""The 8 symmetries: hand-checked on a tiny array, and equivariance of the inputs and of the CFD data."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.layout import WindCondition, random_layout
from wind_server.data import augment as A
from wind_server.data.dataset import COS_CH, SIN_CH
from wind_server.geometry import input_channels, solid_mask


def test_quarter_turn_hand_checked() -> None:
    # 4x4 grid, solid cell at (iy=0, ix=1): centre (1.5, 0.5) dx. A CCW quarter turn about the centre maps
    # (x, y) -> (L - y, x) = (3.5, 1.5) dx -> cell (iy=1, ix=3); an eastward velocity becomes northward.
    solid = np.zeros((4, 4), dtype=np.uint8)
    solid[0, 1] = 1
    ux = np.zeros((4, 4))
    uy = np.zeros((4, 4))
    ux[2, 0] = 1.0                     # cell (iy=2, ix=0): centre (0.5, 2.5) -> (1.5, 0.5): cell (iy=0, ix=1)
    r = A.transform_scalar(solid, 1)
    assert r[1, 3] == 1 and r.sum() == 1
    rx, ry = A.transform_vector(ux, uy, 1)
    assert ry[0, 1] == 1.0 and rx[0, 1] == 0.0 and np.abs(rx).sum() == 0 and ry.sum() == 1.0
    assert A.transform_angle(0.0, 1) == 90.0


def test_mirror_hand_checked() -> None:
    solid = np.zeros((4, 4), dtype=np.uint8)
    solid[0, 1] = 1                    # mirror x -> L - x: (1.5, 0.5) -> (2.5, 0.5): cell (iy=0, ix=2)
    ux = np.zeros((4, 4))
    uy = np.zeros((4, 4))
    ux[0, 1], uy[0, 1] = 1.0, 2.0
    assert A.transform_scalar(solid, 4)[0, 2] == 1
    rx, ry = A.transform_vector(ux, uy, 4)
    assert rx[0, 2] == -1.0 and ry[0, 2] == 2.0
    assert A.transform_angle(30.0, 4) == 150.0


@pytest.mark.parametrize("s", range(8))
def test_layout_and_mask_transform_together(s: int) -> None:
    lay = random_layout(7)
    wind = WindCondition(33.0, 5.0)
    lay_s, wind_s = A.transform_layout(lay, s), A.transform_wind(wind, s)
    assert np.array_equal(solid_mask(lay_s), A.transform_scalar(solid_mask(lay), s))
    # the direction vector turns like the velocity components
    d = wind.unit_vector()
    vx, vy = A.transform_vector(np.full((2, 2), d[0]), np.full((2, 2), d[1]), s)
    assert np.allclose([vx[0, 0], vy[0, 0]], wind_s.unit_vector(), atol=1e-12)
    # inputs are equivariant: recomputing from the moved layout = moving the channels (cos/sin reset)
    x0 = input_channels(lay, wind)
    xs = A.transform_scalar(x0, s)
    xs[COS_CH], xs[SIN_CH] = wind_s.unit_vector()
    assert np.allclose(input_channels(lay_s, wind_s), xs, atol=1e-5)


def test_group_closure() -> None:
    a = np.arange(16.0).reshape(4, 4)
    images = {A.transform_scalar(a, s).tobytes() for s in range(8)}
    assert len(images) == 8
    for s in range(8):
        assert A.transform_angle(A.transform_angle(10.0, s), 0) == pytest.approx(A.transform_angle(10.0, s))
    with pytest.raises(ValueError):
        A.transform_scalar(a, 8)
