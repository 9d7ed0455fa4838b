"""Fast tests of the pure-Python parts of the OpenFOAM generator (no OpenFOAM needed)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol.layout import Layout
from wind_server.cfd.boundary import classify_sides, initial_fields
from wind_server.cfd.config import CfdConfig
from wind_server.cfd.foam_io import count_time_steps, final_residuals, read_internal_field
from wind_server.cfd.generate import layout_json_ft, wind_angle_for_seed
from wind_server.cfd.mesh import block_mesh_dict, fill_courtyards, map_centres, margin_grading, solid_mask
from wind_server.cfd.runner import OpenFoamMissingError, check_openfoam

L = 914.4
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("n, cells", [(128, 32), (256, 40)])
def test_margin_grading_matches_shared_recipe(n: int, cells: int) -> None:
    dx = L / n
    g = margin_grading(dx, L, 1.08)
    assert g.n_cells == cells  # README / notes: 32 margin cells at 128^2, 40 at 256^2
    assert 1.0 < g.ratio <= 1.08
    w = g.cell_widths_m()
    assert w[0] == dx  # first margin cell exactly one district cell
    assert w.sum() == pytest.approx(L, rel=1e-12)
    assert w[-1] / w[0] == pytest.approx(g.expansion, rel=1e-12)
    # one cell fewer would need a ratio above 1.08: sum_{i<n-1} 1.08^i < L/dx
    assert (1.08 ** (cells - 1) - 1) / 0.08 < n


def test_margin_grading_128_values() -> None:
    g = margin_grading(L / 128, L)
    assert g.ratio == pytest.approx(1.0776114, abs=1e-6)
    assert g.cell_widths_m()[-1] == pytest.approx(72.486, abs=1e-2)  # "cells grow from 7.1 m to 72 m"


def test_block_mesh_district_block_is_uniform_and_exact() -> None:
    n = 128
    g = margin_grading(L / n, L)
    text = block_mesh_dict(n, L, g)
    verts = re.findall(r"^\s+\(([-0-9.e]+) ([-0-9.e]+) ([-0-9.e]+)\)$", text, flags=re.MULTILINE)
    xs = sorted({float(v[0]) for v in verts})
    assert xs == [-L, 0.0, L, 2 * L]  # district corners exactly at 0 and L: centres at (i + 1/2) dx
    zs = sorted({float(v[2]) for v in verts})
    assert zs == [0.0, L / n]  # one cell thick, dz = dx
    hexes = re.findall(r"hex \(([\d ]+)\) \((\d+) (\d+) 1\) simpleGrading \(([-0-9.e]+) ([-0-9.e]+) 1\)", text)
    assert len(hexes) == 9
    centre = hexes[4]
    assert (int(centre[1]), int(centre[2])) == (n, n) and float(centre[3]) == 1.0 and float(centre[4]) == 1.0
    assert float(hexes[0][3]) == pytest.approx(1 / g.expansion) and float(hexes[2][3]) == pytest.approx(g.expansion)
    assert "buildings\n    {\n        type wall;\n        faces ();" in text


@pytest.mark.parametrize("angle, expect", [
    (0.0, {"west": "inlet", "east": "outlet", "south": "slip", "north": "slip"}),
    (90.0, {"west": "slip", "east": "slip", "south": "inlet", "north": "outlet"}),
    (180.0, {"west": "outlet", "east": "inlet", "south": "slip", "north": "slip"}),
    (270.0, {"west": "slip", "east": "slip", "south": "outlet", "north": "inlet"}),
    (45.0, {"west": "inlet", "east": "outlet", "south": "inlet", "north": "outlet"}),
    (213.831, {"west": "outlet", "east": "inlet", "south": "outlet", "north": "inlet"}),  # shared case 1001
    (330.607, {"west": "inlet", "east": "outlet", "south": "outlet", "north": "inlet"}),  # shared case 1000
    (1.0, {"west": "inlet", "east": "outlet", "south": "slip", "north": "slip"}),  # sin 1 deg = 0.0175 < 0.02
    (2.0, {"west": "inlet", "east": "outlet", "south": "inlet", "north": "outlet"}),  # sin 2 deg = 0.0349
    (88.9, {"west": "slip", "east": "slip", "south": "inlet", "north": "outlet"}),  # cos = 0.0192 < 0.02
])
def test_side_classification(angle: float, expect: dict) -> None:
    assert classify_sides(angle, 0.02) == expect


def test_initial_fields_inlet_outlet_values() -> None:
    cfg = CfdConfig()
    f = initial_fields(cfg, 0.0)
    assert cfg.inlet_turbulence()["k_in"] == pytest.approx(0.375)  # 1.5 (0.1 * 5)^2
    assert cfg.inlet_turbulence()["eps_in"] == pytest.approx(0.09 ** 0.75 * 0.375 ** 1.5 / 10)
    assert "inletValue      uniform (5.0 0.0 0)" in f["U"]  # outlet inletValue = U_in, never 0
    west = f["U"].split("west")[1].split("}")[0]
    assert "fixedValue" in west
    assert "slip" in f["U"].split("south")[1].split("}")[0]
    assert "epsilonWallFunction" in f["epsilon"] and "kqRWallFunction" in f["k"] and "nutkWallFunction" in f["nut"]
    east_p = f["p"].split("east")[1].split("}")[0]
    assert "fixedValue" in east_p and "uniform 0" in east_p


def test_fill_courtyards() -> None:
    s = np.zeros((9, 9), np.uint8)
    s[1:8, 1:8] = 1
    s[3:6, 3:6] = 0  # a 3x3 courtyard enclosed by a 2-cell ring
    s[4, 7] = 0  # a notch from the east edge into the ring, not reaching the courtyard
    filled, count = fill_courtyards(s)
    assert count == 9
    assert filled[3:6, 3:6].all() and filled[4, 7] == 0 and filled[4, 8] == 0
    s[4, 6] = 0  # open the notch into the courtyard: nothing is enclosed any more
    assert fill_courtyards(s)[1] == 0
    # diagonal contact does not connect (faces only): the corner cell is enclosed
    d = np.zeros((5, 5), np.uint8)
    d[1, 2] = d[2, 1] = d[2, 3] = d[3, 2] = 1
    f2, c2 = fill_courtyards(d)
    assert c2 == 1 and f2[2, 2] == 1
    # an open U-shape stays open
    u = np.zeros((5, 5), np.uint8)
    u[1:4, 1] = u[1:4, 3] = u[3, 1:4] = 1
    assert fill_courtyards(u)[1] == 0


def test_solid_mask_fills_courtyard_of_ring_layout() -> None:
    dx = L / 32
    ring = np.array([[5 * dx, 5 * dx, 12 * dx, 6 * dx], [5 * dx, 11 * dx, 12 * dx, 12 * dx],
                     [5 * dx, 5 * dx, 6 * dx, 12 * dx], [11 * dx, 5 * dx, 12 * dx, 12 * dx]])
    solid, extra = solid_mask(Layout(ring), 32)
    assert len(extra) == 5 * 5  # cells 6..10 in both axes
    assert solid[6:11, 6:11].all()


def test_map_centres_exact_and_checks() -> None:
    n, dx = 8, L / 8
    solid = np.zeros((n, n), np.uint8)
    solid[2, 3] = 1
    iy, ix = np.nonzero(solid == 0)
    grid_c = np.stack([(ix + 0.5) * dx, (iy + 0.5) * dx, np.full(ix.size, 0.5 * dx)], axis=1)
    margin = np.array([[-5.0, 10.0, 0.5], [L + 3.0, 50.0, 0.5], [100.0, -2.0, 0.5]])
    rng = np.random.default_rng(0)
    centres = np.vstack([margin, grid_c])[rng.permutation(ix.size + 3)]
    cells, flat = map_centres(centres + 1e-6, n, L, solid)
    assert cells.size == n * n - 1
    assert np.array_equal(np.sort(flat), np.sort(iy * n + ix))
    c = centres[cells]
    assert np.allclose(np.rint(c[:, 0] / dx - 0.5) + n * np.rint(c[:, 1] / dx - 0.5), flat)
    with pytest.raises(RuntimeError, match="off its grid centre"):
        map_centres(grid_c + [0.002 * dx, 0, 0], n, L, solid)
    with pytest.raises(RuntimeError, match="air cells"):
        map_centres(grid_c[1:], n, L, solid)
    with pytest.raises(RuntimeError, match="building cells"):
        map_centres(grid_c, n, L, np.ones((n, n), np.uint8))
    with pytest.raises(RuntimeError, match="same grid cell"):
        map_centres(np.vstack([grid_c, grid_c[:1]]), n, L, solid)


def test_read_internal_field(tmp_path: Path) -> None:
    (tmp_path / "U").write_text("FoamFile{}\ninternalField   nonuniform List<vector> \n3\n(\n(1 2 0)\n(3.5 -4e-1 0)\n"
                                "(0 0 1)\n)\n;\nboundaryField { a { type fixedValue; value nonuniform List<vector> "
                                "2((9 9 9) (9 9 9)); } }\n")
    u = read_internal_field(tmp_path / "U")
    assert u.shape == (3, 3) and u[1, 0] == 3.5 and u[1, 1] == -0.4
    (tmp_path / "p").write_text("internalField   uniform 0;\n")
    assert np.array_equal(read_internal_field(tmp_path / "p", 4), np.zeros(4))
    (tmp_path / "k").write_text("internalField   nonuniform List<scalar> 2(0.5 0.25);\n")
    assert np.array_equal(read_internal_field(tmp_path / "k"), [0.5, 0.25])


def test_log_parsing() -> None:
    log = ("Time = 1\n\nsmoothSolver:  Solving for Ux, Initial residual = 0.5, Final\n"
           "GAMG:  Solving for p, Initial residual = 0.2, Final\nTime = 2\n"
           "smoothSolver:  Solving for Ux, Initial residual = 0.01, Final\nExecutionTime = 1 s\n")
    assert final_residuals(log) == {"Ux": 0.01, "p": 0.2}
    assert count_time_steps(log) == 2


def test_angle_and_layout_json() -> None:
    a = wind_angle_for_seed(2000)
    assert 0.0 <= a < 360.0 and a == round(a, 3) and a == wind_angle_for_seed(2000)
    angles = [wind_angle_for_seed(s) for s in range(2000, 2200)]
    assert 150 < np.mean(angles) < 210 and min(angles) < 30 and max(angles) > 330
    lay = Layout(np.array([[0.3048, 3.048, 30.48, 304.8]]))
    assert layout_json_ft(lay) == {"units": "ft", "district_size": 3000.0, "buildings": [[1.0, 10.0, 100.0, 1000.0]]}


def test_openfoam_missing_message(tmp_path: Path) -> None:
    with pytest.raises(OpenFoamMissingError, match=r"apt-get install -y openfoam"):
        check_openfoam(path=str(tmp_path))
    env = dict(os.environ, PATH=str(tmp_path), PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "wind_server.cfd", "generate", "--out", str(tmp_path / "o"),
                        "--seeds", "2000:2001"], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "apt-get install -y openfoam" in r.stderr and "OpenFOAM not found" in r.stderr
    assert not (tmp_path / "o").exists()


def test_shared_seeds_refused(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "wind_server.cfd", "generate", "--out", str(tmp_path / "o"),
                        "--seeds", "1040:1050"], cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)),
                       capture_output=True, text=True, timeout=60)
    if "OpenFOAM not found" in r.stderr:
        pytest.skip("OpenFOAM not installed")
    assert r.returncode == 2 and "1000-1044" in r.stderr
