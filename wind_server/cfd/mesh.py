"""Mesh geometry of the 2D district case: graded margins, the solid mask, courtyards, blockMesh/topoSet dictionaries.

Frame: district frame in metres (origin at the SW corner of the district, x east, y north); the margins extend to
negative coordinates and beyond L. The mesh is one cell thick in z (0 <= z <= dx).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from protocol.layout import Layout, rasterize_solid

from .dicts import foam_header


@dataclass(frozen=True)
class MarginGrading:
    """Geometric margin cells: ``n_cells`` cells, the first (next to the district) exactly ``first_m`` wide,
    each next one ``ratio`` times wider, summing to ``width_m``."""

    n_cells: int
    ratio: float
    first_m: float
    width_m: float

    @property
    def expansion(self) -> float:
        """blockMesh expansion ratio last/first cell, in the direction away from the district."""
        return self.ratio ** (self.n_cells - 1)

    def cell_widths_m(self) -> np.ndarray:
        """(n_cells,) widths from the district outwards, metres."""
        return self.first_m * self.ratio ** np.arange(self.n_cells)


def _solve_ratio(n_cells: int, cells_in_width: float) -> float:
    """Ratio r > 1 with sum_{i<n} r^i = cells_in_width (bisection to machine precision)."""
    lo, hi = 1.0, 4.0
    for _ in range(200):
        r = 0.5 * (lo + hi)
        s = (r ** n_cells - 1.0) / (r - 1.0) if r > 1.0 else float(n_cells)
        if s < cells_in_width:
            lo = r
        else:
            hi = r
    return 0.5 * (lo + hi)


def margin_grading(dx_m: float, width_m: float, max_ratio: float = 1.08) -> MarginGrading:
    """Fewest margin cells whose geometric growth from ``dx_m`` fills ``width_m`` with ratio <= ``max_ratio``.

    At 128 cells over 914.4 m with a 914.4 m margin this gives 32 cells, ratio 1.0776 (7.1 m to 72 m).
    """
    a = width_m / dx_m
    if a <= 1.0:
        raise ValueError(f"margin {width_m} m is not wider than one district cell ({dx_m} m)")
    n = 1
    while True:
        if n >= a:  # uniform cells of dx would overshoot: fall back to ratio 1 with the closest count
            return MarginGrading(int(round(a)), 1.0, width_m / round(a), width_m)
        r = _solve_ratio(n, a)
        if r <= max_ratio:
            return MarginGrading(n, r, dx_m, width_m)
        n += 1


def fill_courtyards(solid: np.ndarray) -> tuple[np.ndarray, int]:
    """Fill air cells that are not 4-connected (through faces) to the edge of the grid.

    Args:
        solid: (n, n) uint8 ``[iy, ix]``, 1 in buildings.
    Returns:
        the filled mask (uint8) and the number of cells filled.
    """
    air = solid == 0
    ny, nx = air.shape
    reached = np.zeros_like(air)
    q: deque[tuple[int, int]] = deque()
    for iy in range(ny):
        for ix in (0, nx - 1):
            if air[iy, ix] and not reached[iy, ix]:
                reached[iy, ix] = True
                q.append((iy, ix))
    for ix in range(nx):
        for iy in (0, ny - 1):
            if air[iy, ix] and not reached[iy, ix]:
                reached[iy, ix] = True
                q.append((iy, ix))
    while q:
        iy, ix = q.popleft()
        for jy, jx in ((iy + 1, ix), (iy - 1, ix), (iy, ix + 1), (iy, ix - 1)):
            if 0 <= jy < ny and 0 <= jx < nx and air[jy, jx] and not reached[jy, jx]:
                reached[jy, jx] = True
                q.append((jy, jx))
    filled = (air & ~reached)
    out = solid.astype(np.uint8).copy()
    out[filled] = 1
    return out, int(filled.sum())


def solid_mask(layout: Layout, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Building mask by cell centre (like boxToCell) with closed courtyards filled.

    Returns the filled (n, n) uint8 mask and the (m, 2) int array ``[iy, ix]`` of filled courtyard cells.
    """
    raw = rasterize_solid(layout, n)
    filled, _ = fill_courtyards(raw)
    extra = np.argwhere((filled == 1) & (raw == 0))
    return filled, extra


def _f(v: float) -> str:
    return repr(float(v))


def block_mesh_dict(n: int, district_size_m: float, grading: MarginGrading) -> str:
    """blockMeshDict text: 3 x 3 blocks, the centre one the uniform n x n x 1 district, graded margins."""
    L, dx, M = district_size_m, district_size_m / n, grading.width_m
    xs = [-M, 0.0, L, L + M]
    verts = []
    for z in (0.0, dx):
        for j in range(4):
            for i in range(4):
                verts.append(f"    ({_f(xs[i])} {_f(xs[j])} {_f(z)})")

    def vid(i: int, j: int, k: int) -> int:
        return k * 16 + j * 4 + i

    counts = [grading.n_cells, n, grading.n_cells]
    grad = [1.0 / grading.expansion, 1.0, grading.expansion]  # cells grow away from the district
    blocks = []
    for j in range(3):
        for i in range(3):
            v = [vid(i, j, 0), vid(i + 1, j, 0), vid(i + 1, j + 1, 0), vid(i, j + 1, 0),
                 vid(i, j, 1), vid(i + 1, j, 1), vid(i + 1, j + 1, 1), vid(i, j + 1, 1)]
            blocks.append(f"    hex ({' '.join(map(str, v))}) ({counts[i]} {counts[j]} 1) "
                          f"simpleGrading ({_f(grad[i])} {_f(grad[j])} 1)")

    def quad(a: tuple[int, int], b: tuple[int, int]) -> str:
        # the side face between corners a and b (both k levels), ordered to point out of the domain
        return f"            ({vid(*a, 0)} {vid(*b, 0)} {vid(*b, 1)} {vid(*a, 1)})"

    sides = {
        "west": [quad((0, j + 1), (0, j)) for j in range(3)],
        "east": [quad((3, j), (3, j + 1)) for j in range(3)],
        "south": [quad((i, 0), (i + 1, 0)) for i in range(3)],
        "north": [quad((i + 1, 3), (i, 3)) for i in range(3)],
    }
    fb = []
    for j in range(3):
        for i in range(3):
            fb.append(f"            ({vid(i, j, 0)} {vid(i, j + 1, 0)} {vid(i + 1, j + 1, 0)} {vid(i + 1, j, 0)})")
            fb.append(f"            ({vid(i, j, 1)} {vid(i + 1, j, 1)} {vid(i + 1, j + 1, 1)} {vid(i, j + 1, 1)})")
    patches = []
    for name, faces in sides.items():
        patches.append(f"    {name}\n    {{\n        type patch;\n        faces\n        (\n"
                       + "\n".join(faces) + "\n        );\n    }")
    patches.append("    frontAndBack\n    {\n        type empty;\n        faces\n        (\n"
                   + "\n".join(fb) + "\n        );\n    }")
    patches.append("    buildings\n    {\n        type wall;\n        faces ();\n    }")
    return (foam_header("dictionary", "blockMeshDict") + "scale 1;\n\nvertices\n(\n" + "\n".join(verts)
            + "\n);\n\nblocks\n(\n" + "\n".join(blocks) + "\n);\n\nedges ();\n\nboundary\n(\n"
            + "\n".join(patches) + "\n);\n\nmergePatchPairs ();\n")


def topo_set_dict(layout: Layout, extra_cells: np.ndarray, n: int) -> str:
    """topoSetDict: cellSet ``solid`` = boxToCell over the buildings (and filled courtyard cells), then invert.

    z of each box spans (-dz, 2 dz) so the single cell layer is inside; selection is by cell centre, inclusive.
    """
    dx = layout.district_size_m / n
    boxes = [f"            ({_f(b[0])} {_f(b[1])} {_f(-dx)}) ({_f(b[2])} {_f(b[3])} {_f(2 * dx)})"
             for b in layout.buildings_m]
    for iy, ix in np.asarray(extra_cells, dtype=int).reshape(-1, 2):
        cx, cy = (ix + 0.5) * dx, (iy + 0.5) * dx
        h = 0.25 * dx
        boxes.append(f"            ({_f(cx - h)} {_f(cy - h)} {_f(-dx)}) ({_f(cx + h)} {_f(cy + h)} {_f(2 * dx)})")
    if not boxes:  # an empty district: select nothing, keep everything after invert
        boxes.append(f"            ({_f(-10 * dx)} {_f(-10 * dx)} {_f(-dx)}) ({_f(-9 * dx)} {_f(-9 * dx)} {_f(-dx / 2)})")
    return (foam_header("dictionary", "topoSetDict") + "actions\n(\n    {\n        name fluid;\n"
            "        type cellSet;\n        action new;\n        source boxToCell;\n        boxes\n        (\n"
            + "\n".join(boxes) + "\n        );\n    }\n    {\n        name fluid;\n        type cellSet;\n"
            "        action invert;\n    }\n);\n")


def map_centres(centres_m: np.ndarray, n: int, district_size_m: float, solid: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Map mesh cell centres 1:1 onto the district grid and check the mapping exactly.

    Args:
        centres_m: (ncells, 2 or 3) cell centres, metres.
        solid: (n, n) uint8 mask the mesh was cut with.
    Returns:
        ``cells`` (m,) indices of the district mesh cells and ``flat`` (m,) their grid indices ``iy * n + ix``.
    Raises:
        RuntimeError: when a centre is off its grid centre by >= 1e-3 dx, two cells share a grid cell, a cell
        lies in a solid grid cell, or an air grid cell has no mesh cell.
    """
    L, dx = district_size_m, district_size_m / n
    c = np.asarray(centres_m, dtype=np.float64)[:, :2]
    inside = (c[:, 0] > 0) & (c[:, 0] < L) & (c[:, 1] > 0) & (c[:, 1] < L)
    cells = np.nonzero(inside)[0]
    ix = np.rint(c[cells, 0] / dx - 0.5).astype(np.int64)
    iy = np.rint(c[cells, 1] / dx - 0.5).astype(np.int64)
    err = np.max(np.abs(c[cells] - np.stack([(ix + 0.5) * dx, (iy + 0.5) * dx], axis=1)), initial=0.0)
    if err >= 1e-3 * dx:
        raise RuntimeError(f"cell-centre mapping: a centre is {err:.3g} m off its grid centre (limit "
                           f"{1e-3 * dx:.3g} m); write the centres with writePrecision >= 10")
    flat = iy * n + ix
    if np.unique(flat).size != flat.size:
        raise RuntimeError("cell-centre mapping: two mesh cells fall in the same grid cell")
    in_solid = solid.reshape(-1)[flat] != 0
    if in_solid.any():
        raise RuntimeError(f"cell-centre mapping: {int(in_solid.sum())} mesh cells lie in building cells of the "
                           "mask; the topoSet selection and the numpy mask disagree")
    n_air = int((solid == 0).sum())
    if flat.size != n_air:
        raise RuntimeError(f"cell-centre mapping: {flat.size} district mesh cells but {n_air} air cells in the mask")
    return cells, flat
