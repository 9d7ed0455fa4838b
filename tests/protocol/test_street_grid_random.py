"""Random street grids for training data: seeded, inside the district, never the validation grid."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.street_grid import StreetGridConfig, random_street_grid, street_grid_layout


def test_random_street_grids_are_seeded_valid_and_not_the_validation_grid() -> None:
    val = StreetGridConfig()
    seen = set()
    for seed in range(20):
        a, b = random_street_grid(seed), random_street_grid(seed)
        assert a == b
        assert a != val
        lay = street_grid_layout(a)
        r = lay.buildings_m
        assert lay.n_buildings >= 4
        assert (r[:, :2] >= 0).all() and (r[:, 2:] <= lay.district_size_m + 1e-9).all()
        long_side, short_side = max(a.block_x_ft, a.block_y_ft), min(a.block_x_ft, a.block_y_ft)
        assert 300 <= long_side <= 900 or 150 <= long_side <= 400
        assert 150 <= short_side <= 900
        assert 60 <= a.avenue_ft <= 150 and 40 <= a.street_ft <= 100
        seen.add((a.block_x_ft > a.block_y_ft))
    assert seen == {True, False}          # both orientations occur


def test_layout_for_seed_kinds() -> None:
    from protocol.layout import random_layout
    from wind_server.cfd.generate import layout_for_seed
    np.testing.assert_array_equal(layout_for_seed(3).buildings_m, random_layout(3).buildings_m)
    np.testing.assert_array_equal(layout_for_seed(3, "streets").buildings_m,
                                  street_grid_layout(random_street_grid(3)).buildings_m)
    with pytest.raises(ValueError, match="layout kind"):
        layout_for_seed(3, "hexagons")
