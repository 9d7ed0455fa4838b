"""Street grids (protocol.street_grid) and the spawn rule on them: start/target at street and avenue mouths,
random-layout episodes unchanged, a clear error only when a side is closed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from protocol.layout import FT_TO_M, Layout, load_layout_file, random_layout
from protocol.street_grid import StreetGridConfig, street_grid_layout, wind_from_azimuth
from sim_server.district import open_side_points, rect_distance, sample_start_target

REPO = Path(__file__).resolve().parents[2]
MANHATTAN = REPO / "data" / "manhattan" / "manhattan.json"


def test_grid_blocks_and_gaps_hand_computed():
    lay = street_grid_layout(StreetGridConfig())
    # columns: [0,450] [550,1350] [1450,2250] [2350,3000] ft; rows start at -100 ft with a 260 ft period -> 12 rows
    assert lay.n_buildings == 4 * 12
    np.testing.assert_allclose(lay.buildings_m[0], np.array([0, 0, 450, 100]) * FT_TO_M)
    np.testing.assert_allclose(lay.buildings_m[1], np.array([550, 0, 1350, 100]) * FT_TO_M)
    np.testing.assert_allclose(lay.buildings_m[4], np.array([0, 160, 450, 360]) * FT_TO_M)
    assert lay.buildings_m[:, 2].max() == pytest.approx(914.4)     # blocks run to the district edge
    assert ((lay.heights_m >= 61) & (lay.heights_m <= 122)).all()


def test_wind_azimuth_in_the_rotated_grid_frame():
    # grid +y points 29 deg east of north: a wind from the NW (315) blows towards 344 deg, from the SE towards 164
    assert wind_from_azimuth(315.0, 5.0, 29.0).angle_deg == pytest.approx(344.0)
    assert wind_from_azimuth(135.0, 5.0, 29.0).angle_deg == pytest.approx(164.0)
    # no rotation: DESIGN.md's rule 270 - phi (a wind from the west blows towards east = 0 deg)
    assert wind_from_azimuth(270.0, 5.0, 0.0).angle_deg == pytest.approx(0.0)


def test_committed_manhattan_layout_is_the_default_grid():
    lay, _ = load_layout_file(MANHATTAN)
    assert lay == street_grid_layout(StreetGridConfig())
    cases = json.loads(MANHATTAN.read_text())["validation_cases"]
    assert {k: (v["angle_deg"], v["speed_ms"]) for k, v in cases.items()} == {
        "nw_5ms": (344.0, 5.0), "nw_10ms": (344.0, 10.0), "se_5ms": (164.0, 5.0), "se_10ms": (164.0, 10.0)}


def _on_avenue(p: np.ndarray) -> bool:
    """Inside one of the three avenues (x gaps 450-550, 1350-1450, 2250-2350 ft)."""
    x_ft = p[0] / FT_TO_M
    return any(a < x_ft < a + 100 for a in (450, 1350, 2250))


def test_street_grid_spawns_at_street_mouths():
    lay = street_grid_layout(StreetGridConfig())
    half_street = 60 * FT_TO_M / 2          # 9.14 m either side of a cross street's centre line
    for r in range(40):
        start, target = sample_start_target(np.random.default_rng(r), lay, 15.0, 8.0, (10.0, 50.0))
        for p in (start, target):
            d = rect_distance(np.array([p[0]]), np.array([p[1]]), lay.buildings_m).min()
            assert 8.0 <= d <= half_street + 1e-6 or d >= 8.0 and _on_avenue(p)   # a street (9.1 m) or avenue mouth
            assert 10.0 <= p[2] <= 50.0
        on_ew = [min(abs(p[0] - 15.0), abs(p[0] - 899.4)) < 1e-6 for p in (start, target)]
        assert on_ew[0] == on_ew[1]                                   # opposite sides


def test_open_side_points_fall_back_to_gap_centres():
    # west side line x = 15 crosses two blocks leaving a 6 m gap (half-width 3 m < clearance 8 m)
    lay = Layout(np.array([[0.0, 0.0, 100.0, 400.0], [0.0, 406.0, 100.0, 914.4]]), None, 914.4)
    pts = open_side_points(lay, 0, 15.0, 8.0, 2.0)
    np.testing.assert_allclose(pts, [[15.0, 403.0]])               # the one gap's centre
    assert open_side_points(lay, 0, 15.0, 8.0, 3.5).shape == (0, 2)  # narrower than the floor: none
    with pytest.raises(RuntimeError, match="no open point along side 0"):
        for r in range(20):   # some draw starts or ends on the closed west side
            sample_start_target(np.random.default_rng(r), lay, 15.0, 8.0, (10.0, 50.0), min_clearance_m=3.5)


def test_random_layout_episodes_unchanged():
    # recorded with the rule before street grids (64 uniform candidates, first clear one): same seeds, same points
    start, target = sample_start_target(np.random.default_rng(1), random_layout(7), 15.0, 8.0, (10.0, 50.0))
    np.testing.assert_allclose(start, [899.4, 855.59009303, 21.27511309])
    np.testing.assert_allclose(target, [15.0, 205.33894704, 22.52191435])
