"""Shared fixtures for the simulator tests: hand-made layout files (metres)."""

import json
from pathlib import Path

import pytest

# Hand-made district for perception tests. The drone stands at (100, 450, 30) looking east (yaw 0).
#  A: directly ahead (nearest point 50 m); B: behind A, fully hidden; C: partly in the FOV's left edge
#  (92.2 m); D: partly in the right edge (186.0 m); E: behind the drone; F: 500 m away (out of range).
HAND_BUILDINGS = {
    "A": [150.0, 430.0, 200.0, 470.0],
    "B": [300.0, 400.0, 350.0, 500.0],
    "C": [160.0, 520.0, 200.0, 560.0],
    "D": [250.0, 300.0, 290.0, 340.0],
    "E": [0.0, 430.0, 40.0, 470.0],
    "F": [600.0, 420.0, 650.0, 480.0],
}
HAND_HEIGHTS = {"A": 80.0, "B": 90.0, "C": 70.0, "D": 100.0, "E": 65.0, "F": 120.0}


def _write(path: Path, buildings: list, heights: list | None) -> str:
    d = {"units": "m", "district_size": 914.4, "buildings": buildings}
    if heights is not None:
        d["heights"] = heights
    path.write_text(json.dumps(d))
    return str(path)


@pytest.fixture
def empty_layout_file(tmp_path: Path) -> str:
    """A district with no buildings (pure flight dynamics)."""
    return _write(tmp_path / "empty.json", [], None)


@pytest.fixture
def hand_layout_file(tmp_path: Path) -> str:
    names = list(HAND_BUILDINGS)
    return _write(tmp_path / "hand.json", [HAND_BUILDINGS[k] for k in names], [HAND_HEIGHTS[k] for k in names])
