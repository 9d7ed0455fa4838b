"""Geometry inputs of the wind surrogate on the N x N district grid (the paper's Sec. 3.3, adapted to a district).

Grid: arrays ``[iy, ix]``, N x N cells of side ``dx = L / N``, cell centres at ``((ix + 0.5) dx, (iy + 0.5) dx)``,
district frame (metres, origin at the SW corner, x east, y north). The solid mask is
``protocol.layout.rasterize_solid`` (cell centre inside a rectangle, inclusive) with closed courtyards filled
(air cells not 4-connected to the district edge become solid), exactly as the CFD generator meshes a case.

Channels (see :func:`input_channels`):

* region labels (one-hot, 5 channels): 0 building, 1 air, 2 no-slip wall, 3 inlet, 4 outlet.
  - 2 "no-slip wall" = AIR cells that share a face (4-neighbourhood) with a solid cell, i.e. the fluid cells whose
    faces lie on the ``buildings`` wall patch of the CFD mesh. Building cells stay 0.
  - 3/4 = air cells in the outermost ring of the district on a side whose outward normal n satisfies
    d.n < -0.02 (inlet) or d.n > 0.02 (outlet), d the unit vector the wind blows towards; other sides (slip) keep
    their interior label. Precedence: building > inlet/outlet > wall > air (a corner cell on two inlet/outlet
    sides takes the inlet label, since the inlet value fixes it).
* SDF1 (Eq. 1): signed distance to the nearest building boundary, metres / L, negative inside solid. Computed
  exactly from the rectangles (distance to a union of disjoint rectangles = min over rectangles); the sign comes
  from the final solid mask, so filled courtyards are negative too.
* SDF2 (Eq. 2, generalised): the paper's single obstacle gives L(x) = planar distance from x to the obstacle's
  centre, negated inside. With many buildings we take the centre of the building NEAREST to x (the one whose
  boundary attains SDF1), i.e. SDF2(x) = +-|x - c_b*(x)| / L, b*(x) = argmin_b d(x, building b), negative in solid.
  For a single building this is exactly Eq. 2.
* direction: two constant channels cos(theta), sin(theta) (exact for any angle, rotate like a vector under the
  square's symmetries), plus the streamwise coordinate ((x - centre) . d) / L, which tells the network how far a
  cell is from the inlet.
* optional ray channels (``RAY_CHANNELS``, chosen per model by ``ModelConfig.channels``): the distance from a
  cell centre to the first building cell along the wind direction d, measured upstream (-d: the sheltering
  building, what a wake needs), downstream (+d), to the left (d turned +90 deg) and to the right, capped at
  ``RAY_MAX_M`` (no building within reach, or the district edge first) and divided by it; 0 in solid cells.
  Why: a wake or a street-canyon jet is set by the building upstream of a cell and by the cross-wind gap, which
  a small network learns slowly from the SDFs alone (measured in docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import numpy as np

from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition, cell_centres_m, rasterize_solid

N_LABELS = 5
LABEL_BUILDING, LABEL_AIR, LABEL_WALL, LABEL_INLET, LABEL_OUTLET = 0, 1, 2, 3, 4
SIDE_TOL = 0.02
"""|d.n| threshold of the CFD set-up: inlet where d.n < -0.02, outlet where d.n > 0.02, slip otherwise."""
CHANNELS = ("lab_building", "lab_air", "lab_wall", "lab_inlet", "lab_outlet", "sdf1", "sdf2", "cos", "sin", "stream")
N_CHANNELS = len(CHANNELS)
RAY_CHANNELS = ("ray_up", "ray_down", "ray_left", "ray_right")
ALL_CHANNELS = CHANNELS + RAY_CHANNELS
RAY_MAX_M = 320.0
RAY_STEP_CELLS = 0.5
SIDE_NORMALS = {"west": (-1.0, 0.0), "east": (1.0, 0.0), "south": (0.0, -1.0), "north": (0.0, 1.0)}


def fill_courtyards(solid: np.ndarray) -> np.ndarray:
    """Return a copy of ``solid`` (uint8 [iy, ix]) with air regions not 4-connected to the district edge set to 1."""
    air = solid == 0
    reach = np.zeros_like(air)
    reach[0, :], reach[-1, :], reach[:, 0], reach[:, -1] = air[0, :], air[-1, :], air[:, 0], air[:, -1]
    while True:
        grown = reach.copy()
        grown[1:, :] |= reach[:-1, :]
        grown[:-1, :] |= reach[1:, :]
        grown[:, 1:] |= reach[:, :-1]
        grown[:, :-1] |= reach[:, 1:]
        grown &= air
        if np.array_equal(grown, reach):
            break
        reach = grown
    return np.where(reach, 0, 1).astype(np.uint8)


def solid_mask(layout: Layout, n: int = DEFAULT_GRID_N) -> np.ndarray:
    """(n, n) uint8 [iy, ix]: the CFD's solid cells (rasterised rectangles, closed courtyards filled)."""
    return fill_courtyards(rasterize_solid(layout, n))


def side_types(wind: WindCondition) -> dict[str, str]:
    """'inlet' | 'outlet' | 'slip' per district side, from the wind direction (the CFD's rule)."""
    d = wind.unit_vector()
    out = {}
    for side, nrm in SIDE_NORMALS.items():
        dn = float(d[0] * nrm[0] + d[1] * nrm[1])
        out[side] = "inlet" if dn < -SIDE_TOL else "outlet" if dn > SIDE_TOL else "slip"
    return out


def region_labels(solid: np.ndarray, wind: WindCondition) -> np.ndarray:
    """(n, n) uint8 region labels [iy, ix] (module docstring: 0 building, 1 air, 2 wall, 3 inlet, 4 outlet)."""
    s = solid.astype(bool)
    lab = np.full(s.shape, LABEL_AIR, dtype=np.uint8)
    near = np.zeros_like(s)
    near[1:, :] |= s[:-1, :]
    near[:-1, :] |= s[1:, :]
    near[:, 1:] |= s[:, :-1]
    near[:, :-1] |= s[:, 1:]
    lab[near] = LABEL_WALL
    edge = np.zeros(s.shape, dtype=np.uint8)
    sides = side_types(wind)
    rows: dict[str, tuple[int | slice, int | slice]] = {
        "west": (slice(None), 0), "east": (slice(None), -1), "south": (0, slice(None)), "north": (-1, slice(None))}
    for kind, val in (("outlet", LABEL_OUTLET), ("inlet", LABEL_INLET)):  # inlet written last: wins at corners
        for side, t in sides.items():
            if t == kind:
                edge[rows[side]] = val
    lab = np.where(edge > 0, edge, lab)
    lab[s] = LABEL_BUILDING
    return lab


def building_distances(layout: Layout, n: int = DEFAULT_GRID_N) -> tuple[np.ndarray, np.ndarray]:
    """Unsigned distance (metres) from every cell centre to the nearest building boundary, and that building's
    index: ((n, n) float64, (n, n) int64). With no buildings the distance is +inf and the index -1."""
    c = cell_centres_m(n, layout.district_size_m).astype(np.float32)
    b = layout.buildings_m.astype(np.float32)
    if b.shape[0] == 0:
        return np.full((n, n), np.inf), np.full((n, n), -1, dtype=np.int64)
    # per-axis gaps: positive outside the slab, negative inside (minus the distance to the nearer face)
    gx = np.maximum(b[:, 0:1] - c[None, :], c[None, :] - b[:, 2:3])  # (nb, n) over ix
    gy = np.maximum(b[:, 1:2] - c[None, :], c[None, :] - b[:, 3:4])  # (nb, n) over iy
    px2, py2 = np.maximum(gx, 0.0) ** 2, np.maximum(gy, 0.0) ** 2
    # |box SDF|: outside hypot of the positive gaps, inside the distance to the nearest face
    dist = np.abs(np.sqrt(py2[:, :, None] + px2[:, None, :])
                  + np.minimum(np.maximum(gy[:, :, None], gx[:, None, :]), 0.0))  # (nb, n_iy, n_ix)
    idx = np.argmin(dist, axis=0)
    return np.take_along_axis(dist, idx[None], axis=0)[0].astype(np.float64), idx


def sdf_channels(layout: Layout, solid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(SDF1, SDF2) in metres, (n, n) float64 [iy, ix]; negative in solid (module docstring)."""
    n = solid.shape[0]
    dist, idx = building_distances(layout, n)
    sign = np.where(solid.astype(bool), -1.0, 1.0)
    if layout.n_buildings == 0:
        big = np.full((n, n), np.sqrt(2.0) * layout.district_size_m)
        return big, big
    c = cell_centres_m(n, layout.district_size_m)
    b = layout.buildings_m
    cx, cy = 0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])
    l2 = np.hypot(c[None, :] - cx[idx], c[:, None] - cy[idx])
    return sign * dist, sign * l2


def ray_distances_m(solid: np.ndarray, direction: np.ndarray, dx_m: float, max_m: float = RAY_MAX_M) -> np.ndarray:
    """(n, n) float32 distance (m) from each cell centre along the unit ``direction`` (x, y) to the first solid
    cell: samples at (k - 1/2) h, h = ``RAY_STEP_CELLS`` cells, the distance reported as (k - 1) h (exact for
    an axis-aligned ray to a cell face, within h otherwise); ``max_m`` when none is met within ``max_m`` or the
    ray leaves the grid first; 0 in solid cells."""
    n = solid.shape[0]
    s = solid.astype(bool)
    dist = np.full(n * n, max_m, dtype=np.float32)
    dist[s.reshape(-1)] = 0.0
    iy, ix = np.divmod(np.nonzero(~s.reshape(-1))[0], n)
    todo = iy * n + ix
    cx, cy = ix + 0.5, iy + 0.5
    flat = s.reshape(-1)
    h = RAY_STEP_CELLS
    for k in range(1, int(max_m / (h * dx_m)) + 2):
        t = (k - 0.5) * h       # samples between cell faces (never on one): the same from either side
        jx = np.floor(cx + t * direction[0]).astype(np.int64)
        jy = np.floor(cy + t * direction[1]).astype(np.int64)
        inside = (jx >= 0) & (jx < n) & (jy >= 0) & (jy < n)
        hit = np.zeros(todo.shape, dtype=bool)
        hit[inside] = flat[jy[inside] * n + jx[inside]]
        dist[todo[hit]] = min((k - 1) * h * dx_m, max_m)
        keep = inside & ~hit
        if not keep.any():
            break
        todo, cx, cy = todo[keep], cx[keep], cy[keep]
    return dist.reshape(n, n)


def ray_channels(solid: np.ndarray, wind: WindCondition, dx_m: float) -> np.ndarray:
    """(4, n, n) float32: the ``RAY_CHANNELS`` (upstream, downstream, left, right distances / ``RAY_MAX_M``)."""
    d = wind.unit_vector()
    dirs = (-d, d, np.array([-d[1], d[0]]), np.array([d[1], -d[0]]))
    return np.stack([ray_distances_m(solid, e, dx_m) / RAY_MAX_M for e in dirs]).astype(np.float32)


def input_channels(layout: Layout, wind: WindCondition, n: int = DEFAULT_GRID_N,
                   solid: np.ndarray | None = None, channels: tuple[str, ...] = CHANNELS) -> np.ndarray:
    """(len(channels), n, n) float32 network input in the order of ``channels`` (``CHANNELS``, optionally
    followed by ``RAY_CHANNELS``). Distances are divided by L (rays by ``RAY_MAX_M``).

    ``solid`` may be passed (e.g. the mask stored with a CFD case); by default :func:`solid_mask`.
    """
    check_channels(channels)
    if solid is None:
        solid = solid_mask(layout, n)
    base = _base_channels(layout, wind, n, solid)
    if len(channels) == N_CHANNELS:
        return base
    return np.concatenate([base, ray_channels(solid, wind, layout.district_size_m / n)])


def check_channels(channels: tuple[str, ...]) -> None:
    """The supported channel lists: ``CHANNELS`` or ``ALL_CHANNELS``."""
    if tuple(channels) not in (CHANNELS, ALL_CHANNELS):
        raise ValueError(f"input channels {list(channels)} are not supported; use {list(CHANNELS)} or that list "
                         f"followed by {list(RAY_CHANNELS)}")


def _base_channels(layout: Layout, wind: WindCondition, n: int, solid: np.ndarray) -> np.ndarray:
    L = layout.district_size_m
    lab = region_labels(solid, wind)
    sdf1, sdf2 = sdf_channels(layout, solid)
    d = wind.unit_vector()
    c = cell_centres_m(n, L) - 0.5 * L
    stream = (c[None, :] * d[0] + c[:, None] * d[1]) / L
    out = np.empty((N_CHANNELS, n, n), dtype=np.float32)
    for k in range(N_LABELS):
        out[k] = lab == k
    out[5], out[6] = sdf1 / L, sdf2 / L
    out[7], out[8] = d[0], d[1]
    out[9] = stream
    return out
