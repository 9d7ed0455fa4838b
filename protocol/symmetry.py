"""The 8 symmetries of the square district (dihedral group D4) applied to a layout, a field and its wind alike.

Shared by the surrogate (training augmentation, the canonical frame) and the simulator (the OpenFOAM pool flown
at 8 directions per case, ``sim_server.cfd_pool``).

A symmetry ``s`` in 0..7 is ``k = s % 4`` counter-clockwise quarter turns about the district centre, preceded by
a mirror x -> L - x when ``s >= 4``. In the district frame (x east, y north):

* mirror:   (x, y) -> (L - x, y),  (ux, uy) -> (-ux, uy),   angle -> 180 - angle
* rotate:   (x, y) -> (L - y, x),  (ux, uy) -> (-uy, ux),   angle -> angle + 90

Arrays are [iy, ix] with iy growing northwards, so the mirror is ``a[:, ::-1]`` and the CCW quarter turn is
``np.rot90(a, k=-1)`` (new[iy, ix] = old[N-1-ix, iy]); scalars (solid, p, SDFs, labels) move, vectors also turn.
"""

from __future__ import annotations

import numpy as np

from protocol.layout import Layout, WindCondition

N_SYMMETRIES = 8


def _split(s: int) -> tuple[int, bool]:
    if not 0 <= s < N_SYMMETRIES:
        raise ValueError(f"symmetry index must be in 0..7, got {s}")
    return s % 4, s >= 4


def transform_scalar(a: np.ndarray, s: int) -> np.ndarray:
    """Move a scalar field (..., N, N) [iy, ix] by symmetry ``s`` (returns a contiguous copy)."""
    k, mirror = _split(s)
    if mirror:
        a = a[..., :, ::-1]
    return np.ascontiguousarray(np.rot90(a, k=-k, axes=(-2, -1)))


def transform_vector(ux: np.ndarray, uy: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray]:
    """Move and turn a vector field given by its components (each (..., N, N))."""
    k, mirror = _split(s)
    if mirror:
        ux = -ux
    for _ in range(k):
        ux, uy = -uy, ux
    return transform_scalar(ux, s), transform_scalar(uy, s)


def transform_angle(angle_deg: float, s: int) -> float:
    """The wind direction (towards, deg CCW from east) after symmetry ``s``, in [0, 360)."""
    k, mirror = _split(s)
    a = 180.0 - angle_deg if mirror else angle_deg
    return float((a + 90.0 * k) % 360.0)


def transform_wind(wind: WindCondition, s: int) -> WindCondition:
    return WindCondition(transform_angle(wind.angle_deg, s), wind.speed_ms)


def transform_layout(layout: Layout, s: int) -> Layout:
    """The layout's rectangles after symmetry ``s`` (heights follow their buildings)."""
    k, mirror = _split(s)
    L = layout.district_size_m
    b = np.array(layout.buildings_m, dtype=np.float64)
    if mirror:
        b = np.stack([L - b[:, 2], b[:, 1], L - b[:, 0], b[:, 3]], axis=1)
    for _ in range(k):
        b = np.stack([L - b[:, 3], b[:, 0], L - b[:, 1], b[:, 2]], axis=1)
    return Layout(b.reshape(-1, 4), layout.heights_m, L)


def inverse_symmetry(s: int) -> int:
    """The symmetry undoing ``s``: a quarter-turn k by 4 - k; a mirror followed by a turn is its own inverse."""
    k, mirror = _split(s)
    return s if mirror else (4 - k) % 4


def canonical_symmetry(angle_deg: float) -> int:
    """The symmetry that turns the wind direction ``angle_deg`` into [0, 45] deg (the lowest index on ties).

    A model trained in this canonical frame sees every flow arrive from the west / south-west; any other
    direction is moved there, predicted, and moved back (``wind_server.surrogate.inference``)."""
    for s in range(N_SYMMETRIES):
        if transform_angle(angle_deg, s) <= 45.0 + 1e-9:
            return s
    raise AssertionError(f"no symmetry maps {angle_deg} deg into [0, 45]")   # unreachable: D4 covers the circle
