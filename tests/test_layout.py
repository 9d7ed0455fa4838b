"""Layout JSON parsing, validation, random layouts and rasterisation (hand-computed expectations)."""

import json
from pathlib import Path

import numpy as np
import pytest

from protocol.layout import (
    FT_TO_M,
    MAX_BUILDINGS,
    Layout,
    LayoutError,
    WindCondition,
    load_layout_file,
    random_layout,
    rasterize_solid,
)

FIXTURES = Path(__file__).parent / "fixtures"


def test_ft_conversion_and_round_trip():
    layout, wind = Layout.from_json_dict({"units": "ft", "district_size": 3000, "buildings": [[100, 200, 300, 400]],
                                          "wind": {"angle_deg": 30, "speed_ms": 9}})
    assert layout.district_size_m == pytest.approx(914.4)
    np.testing.assert_allclose(layout.buildings_m, [[30.48, 60.96, 91.44, 121.92]])
    assert wind == WindCondition(30.0, 9.0)
    again, wind2 = Layout.from_json_dict(json.loads(json.dumps(layout.to_json_dict(wind))))
    assert again == layout and wind2 == wind


@pytest.mark.parametrize("doc, field", [
    ({"units": "yd", "buildings": []}, "units"),
    ({"buildings": [[10, 10, 5, 20]]}, "buildings[0]: xmin >= xmax"),
    ({"buildings": [[10, 30, 20, 20]]}, "buildings[0]: ymin >= ymax"),
    ({"buildings": [[0, 0, 10, 10], [900, 900, 950, 950]]}, "buildings[1]"),
    ({"buildings": [[0, 0, float("inf"), 10]]}, "non-finite"),
    ({"buildings": [[0, 0, 10, 10]] * (MAX_BUILDINGS + 1)}, "maximum"),
    ({"buildings": [[0, 0, 10]]}, "buildings[0]"),
    ({"buildings": [[0, 0, 10, 10]], "heights": [1, 2]}, "heights"),
    ({"buildings": [], "wind": {"angle_deg": 0}}, "wind.speed_ms"),
    ({"buildings": [], "wind": {"angle_deg": float("nan"), "speed_ms": 3}}, "wind.angle_deg"),
    ({}, "buildings"),
    ([], "layout"),
])
def test_readers_reject_bad_input_naming_the_field(doc, field):
    with pytest.raises(LayoutError, match=field.replace("[", r"\[").replace("]", r"\]")):
        Layout.from_json_dict(doc)


def test_load_layout_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(LayoutError, match="bad.json"):
        load_layout_file(p)
    with pytest.raises(LayoutError, match="no such layout file"):
        load_layout_file(tmp_path / "missing.json")


def test_rasterize_by_cell_centre_inclusive():
    # 4 x 4 grid over a 40 m district: cell centres at 5, 15, 25, 35 m.
    layout = Layout(np.array([[5.0, 0.0, 15.0, 12.0]]), None, 40.0)
    solid = rasterize_solid(layout, 4)
    expected = np.zeros((4, 4), np.uint8)
    expected[0, 0:2] = 1  # x centres 5 and 15 (edges inclusive); y centre 5 only (15 > 12 is outside)
    np.testing.assert_array_equal(solid, expected)


def test_random_layout_matches_paper_ranges_and_is_seeded():
    a, b = random_layout(7), random_layout(7)
    assert a == b and a.n_buildings == 49
    w = a.buildings_m[:, 2] - a.buildings_m[:, 0]
    d = a.buildings_m[:, 3] - a.buildings_m[:, 1]
    assert w.min() >= 130 * FT_TO_M - 1e-9 and w.max() <= 260 * FT_TO_M + 1e-9
    assert d.min() >= 130 * FT_TO_M - 1e-9 and d.max() <= 260 * FT_TO_M + 1e-9
    assert a.heights_m.min() >= 61.0 and a.heights_m.max() <= 122.0
    bx = a.buildings_m
    gap = 30 * FT_TO_M
    for i in range(49):
        for j in range(i + 1, 49):
            overlap = (bx[i, 0] - gap < bx[j, 2] and bx[j, 0] < bx[i, 2] + gap
                       and bx[i, 1] - gap < bx[j, 3] and bx[j, 1] < bx[i, 3] + gap)
            assert not overlap


def test_random_layout_reproduces_a_shared_case_layout():
    """The shared data set's layouts come from random_layout(seed); the fixture holds seed 1000's."""
    stored, _ = load_layout_file(FIXTURES / "layout_seed1000_ft.json")
    ours = random_layout(1000)
    np.testing.assert_allclose(ours.buildings_m, stored.buildings_m, atol=1e-3)
