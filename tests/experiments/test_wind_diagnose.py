"""Region masks of the surrogate diagnosis, hand-computed on a 16 x 16 grid with one building."""

from __future__ import annotations

import numpy as np

from experiments.wind_diagnose import REGIONS, DiagnoseConfig, regions


def test_regions_are_disjoint_cover_the_air_and_follow_their_priority() -> None:
    n = 16
    solid = np.zeros((n, n), np.uint8)
    solid[5:7, 5:7] = 1
    speed = np.full((n, n), 0.8)
    speed[10, 10] = 1.5        # a jet cell away from walls and edges -> jet
    speed[11, 4] = 0.2         # a slow cell -> wake
    speed[0, 6] = 2.0          # on the edge: edge wins over jet
    m = regions(solid, speed, DiagnoseConfig())
    stack = np.stack([m[k] for k in REGIONS])
    assert (stack.sum(axis=0) == (solid == 0)).all()            # every air cell in exactly one region
    assert m["edge"][0, 6] and not m["jet"][0, 6]
    assert m["edge"].sum() == n * n - (n - 6) ** 2              # the 3-cell frame
    assert m["wall"][4, 4] and m["wall"][7, 8] and not m["wall"][5, 5]      # within 2 cells of the block
    assert m["jet"][10, 10] and m["wake"][11, 4]
    assert m["open"][12, 12] and not m["open"][2, 12]
