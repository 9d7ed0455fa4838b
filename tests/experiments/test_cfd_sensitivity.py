"""Helpers of experiments.cfd_sensitivity (the CFD runs themselves are exercised by the OpenFOAM tests)."""

import numpy as np
import pytest

from experiments.cfd_sensitivity import rel_l2_common, shifted_layout
from protocol.layout import Layout
from wind_server.cfd.boundary import classify_sides


def test_rel_l2_common_hand_computed() -> None:
    air = np.array([[True, True], [True, False]])
    bx, by = np.array([[3.0, 0.0], [0.0, 9.0]]), np.array([[4.0, 1.0], [0.0, 9.0]])   # |b| = 5, 1, 0 on air
    ax, ay = bx + np.array([[0.0, 1.0], [0.0, 7.0]]), by.copy()                      # error 0, 1, 0 on air
    assert rel_l2_common(ax, ay, bx, by, air) == pytest.approx(1.0 / np.sqrt(26.0))


def test_shifted_layout_moves_one_building_by_whole_cells() -> None:
    lay = Layout(buildings_m=np.array([[100.0, 100.0, 160.0, 150.0], [850.0, 10.0, 910.0, 60.0]]),
                 district_size_m=914.4)
    moved, i = shifted_layout(lay, np.random.default_rng(0), dx_m=7.14375, cells=2)
    assert i == 0                             # the second building would leave the district
    np.testing.assert_allclose(moved.buildings_m[0], [114.2875, 100.0, 174.2875, 150.0])
    np.testing.assert_array_equal(moved.buildings_m[1], lay.buildings_m[1])


def test_one_degree_near_an_axis_changes_the_boundary_types() -> None:
    """Why the benchmark flags such rows: within 1.15 deg of an axis a side is slip, beyond it inlet/outlet."""
    assert classify_sides(270.987) != classify_sides(271.987)
    assert classify_sides(64.66) == classify_sides(65.66)
