"""Geometry channels on hand-made layouts: solid mask, SDF values at known points, region labels per direction."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.layout import Layout, WindCondition
from wind_server import geometry as g

L = 914.4
N = 128
DX = L / N


def one_building() -> Layout:
    # cells ix 40..59, iy 60..69 have centres inside [40 dx, 60 dx] x [60 dx, 70 dx]
    return Layout(np.array([[40 * DX, 60 * DX, 60 * DX, 70 * DX]]), None, L)


def test_solid_mask_and_sdf1_at_known_points() -> None:
    lay = one_building()
    solid = g.solid_mask(lay, N)
    assert solid[60:70, 40:60].all() and solid.sum() == 200
    sdf1, sdf2 = g.sdf_channels(lay, solid)
    c = lambda i: (i + 0.5) * DX  # noqa: E731
    # cell (iy=65, ix=30): straight west of the building, distance 40 dx - c(30)
    assert sdf1[65, 30] == pytest.approx(40 * DX - c(30), rel=1e-5)
    # diagonal cell (iy=80, ix=70): distance to the corner (60 dx, 70 dx)
    assert sdf1[80, 70] == pytest.approx(np.hypot(c(70) - 60 * DX, c(80) - 70 * DX), rel=1e-5)
    # inside cell (iy=61, ix=50): nearest face is the south face, 1.5 dx away, negative
    assert sdf1[61, 50] == pytest.approx(-1.5 * DX, rel=1e-5)
    # SDF2: distance to the building centre (50 dx, 65 dx), negative inside
    assert sdf2[65, 30] == pytest.approx(np.hypot(50 * DX - c(30), 0.5 * DX), rel=1e-5)
    assert sdf2[61, 50] == pytest.approx(-np.hypot(c(50) - 50 * DX, c(61) - 65 * DX), rel=1e-5)


def test_sdf2_uses_the_nearest_building() -> None:
    lay = Layout(np.array([[10 * DX, 10 * DX, 20 * DX, 20 * DX], [100 * DX, 100 * DX, 110 * DX, 110 * DX]]), None, L)
    solid = g.solid_mask(lay, N)
    _, sdf2 = g.sdf_channels(lay, solid)
    assert sdf2[15, 25] == pytest.approx(np.hypot(25.5 * DX - 15 * DX, 0.5 * DX), rel=1e-5)
    assert sdf2[105, 95] == pytest.approx(np.hypot(95.5 * DX - 105 * DX, 0.5 * DX), rel=1e-5)


def test_courtyard_is_filled() -> None:
    ring = [[20, 20, 60, 25], [20, 55, 60, 60], [20, 25, 25, 55], [55, 25, 60, 55]]
    lay = Layout(np.array(ring, dtype=float) * DX + np.array([0.1, 0.1, -0.1, -0.1]) * DX, None, L)
    solid = g.solid_mask(lay, N)
    assert solid[40, 40] == 1 and solid[10, 10] == 0


@pytest.mark.parametrize("angle, inlet, outlet", [
    (0.0, ["west"], ["east"]), (90.0, ["south"], ["north"]), (180.0, ["east"], ["west"]),
    (45.0, ["west", "south"], ["east", "north"]), (0.5, ["west"], ["east"]),
])
def test_labels_on_edges_per_direction(angle: float, inlet: list[str], outlet: list[str]) -> None:
    lay = one_building()
    lab = g.region_labels(g.solid_mask(lay, N), WindCondition(angle, 5.0))
    edges = {"west": lab[1:-1, 0], "east": lab[1:-1, -1], "south": lab[0, 1:-1], "north": lab[-1, 1:-1]}
    for side, e in edges.items():
        want = g.LABEL_INLET if side in inlet else g.LABEL_OUTLET if side in outlet else g.LABEL_AIR
        assert (e == want).all(), (side, np.unique(e))
    assert (lab[60:70, 40:60] == g.LABEL_BUILDING).all()
    assert (lab[65, 39] == g.LABEL_WALL) and (lab[59, 50] == g.LABEL_WALL) and lab[58, 50] == g.LABEL_AIR


def test_slip_sides_at_the_threshold() -> None:
    # 1 degree: |d.n| = sin(1 deg) = 0.017 < 0.02 on south/north -> slip; 2 degrees: 0.035 -> south inlet
    assert g.side_types(WindCondition(1.0, 1.0))["south"] == "slip"
    assert g.side_types(WindCondition(2.0, 1.0))["south"] == "inlet"
    assert g.side_types(WindCondition(2.0, 1.0))["north"] == "outlet"


def test_input_channels_shape_and_direction() -> None:
    x = g.input_channels(one_building(), WindCondition(30.0, 7.0), N)
    assert x.shape == (g.N_CHANNELS, N, N) and x.dtype == np.float32
    assert np.allclose(x[:5].sum(axis=0), 1.0)  # one-hot
    assert np.allclose(x[7], np.cos(np.deg2rad(30))) and np.allclose(x[8], np.sin(np.deg2rad(30)))
