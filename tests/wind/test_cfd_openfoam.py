"""The whole OpenFOAM pipeline on a small fast case (32 x 32 grid, shortened run): CI-sized, needs OpenFOAM."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol.layout import Layout, random_layout
from tests.wind.openfoam_mark import OPENFOAM
from wind_server.cfd.case import run_case
from wind_server.cfd.config import CfdConfig
from wind_server.cfd.generate import layout_json_ft, wind_angle_for_seed
from wind_server.cfd.mesh import solid_mask
from wind_server.cfd.runner import CfdError

REPO = Path(__file__).resolve().parents[2]

pytestmark = OPENFOAM

SEED = 7  # outside the shared seeds 1000-1044
N = 32
SCALE = "0.2"


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "wind_server.cfd", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=240)


def test_generate_resume_and_reproduce_small_case(tmp_path: Path) -> None:
    out, work = tmp_path / "out", tmp_path / "work"
    r = _cli("generate", "--out", str(out), "--seeds", f"{SEED}:{SEED + 1}", "--n", str(N),
             "--steps-scale", SCALE, "--work-dir", str(work))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["generated_now"] == 1
    path = out / f"case_{SEED:07d}.npz"
    assert path.is_file() and not list(out.glob(".*tmp*"))  # atomic: no temporary left
    assert list(work.iterdir()) == []  # case folder deleted after extraction

    with np.load(path) as d:
        assert set(d.files) == {"Ux", "Uy", "p", "k", "solid", "layout_json", "meta_json"}
        for key in ("Ux", "Uy", "p", "k"):
            assert d[key].shape == (N, N) and d[key].dtype == np.float32 and np.isfinite(d[key]).all()
        solid = d["solid"]
        assert solid.dtype == np.uint8
        lj, meta = json.loads(str(d["layout_json"])), json.loads(str(d["meta_json"]))
        ux, uy, p, k = d["Ux"], d["Uy"], d["p"], d["k"]
    assert lj == layout_json_ft(random_layout(SEED)) and lj["units"] == "ft"
    layout, _ = Layout.from_json_dict(lj)
    assert np.array_equal(solid, solid_mask(layout, N)[0])
    sm = solid == 1
    assert (ux[sm] == 0).all() and (uy[sm] == 0).all() and (p[sm] == 0).all() and (k[sm] == 0).all()
    air = ~sm
    assert (k[air] > 0).all()
    assert meta["ncells_district"] == int(air.sum())  # the 1:1 mapping covered every air cell
    assert meta["angle_deg"] == wind_angle_for_seed(SEED) and meta["seed"] == SEED and meta["speed_ms"] == 5.0
    for key in ("steady_iterations", "steady_change_per_chunk", "steady_final_residuals", "urans_steps",
                "urans_time", "timings_wall", "timings_cpu", "wall_time", "info", "tag", "solver"):
        assert key in meta
    # flow roughly aligned with the inlet direction, and of a physical magnitude
    a = math.radians(meta["angle_deg"])
    mean_u = np.array([ux[air].mean(), uy[air].mean()])
    assert mean_u @ np.array([math.cos(a), math.sin(a)]) > 0.8 * np.linalg.norm(mean_u)
    speed = np.hypot(ux[air], uy[air])
    assert 0.1 * 5.0 < speed.mean() < 1.5 * 5.0 and speed.max() < 4 * 5.0

    mtime = path.stat().st_mtime_ns
    r2 = _cli("generate", "--out", str(out), "--seeds", f"{SEED}:{SEED + 1}", "--n", str(N),
              "--steps-scale", SCALE, "--work-dir", str(work))
    assert r2.returncode == 0, r2.stderr
    assert json.loads(r2.stdout.strip().splitlines()[-1])["generated_now"] == 0
    assert path.stat().st_mtime_ns == mtime  # resumable: finished cases are skipped

    r_mix = _cli("generate", "--out", str(out), "--seeds", f"{SEED + 1}:{SEED + 2}", "--n", "16",
                 "--steps-scale", SCALE, "--work-dir", str(work))
    assert r_mix.returncode == 2 and "other settings" in r_mix.stderr  # never mix recipes in one folder

    res = tmp_path / "repro.json"
    r3 = _cli("reproduce", str(path), "--results", str(res), "--work-dir", str(work))
    assert r3.returncode == 0, r3.stderr
    rec = json.loads(res.read_text())["cases"][f"case_{SEED:07d}"]
    assert rec["rel_l2_velocity"] < 1e-3 and rec["solid_cells_differing"] == 0  # serial runs are deterministic
    assert rec["settings"]["n"] == N and rec["settings"]["steps_scale"] == float(SCALE)


def test_failure_keeps_case_and_names_log(tmp_path: Path) -> None:
    layout = Layout(np.array([[300.0, 300.0, 420.0, 400.0]]))
    cfg = CfdConfig(n=16, steps_scale=0.1, tool_timeout_s=1e-9)  # killed at the first poll
    with pytest.raises(CfdError, match=r"see log .*log\.blockMesh"):
        run_case(layout, 0.0, cfg, tmp_path / "case")
    assert (tmp_path / "case" / "log.blockMesh").is_file()


def test_oblique_wind_small_direct_run(tmp_path: Path) -> None:
    layout = Layout(np.array([[300.0, 300.0, 420.0, 400.0], [550.0, 500.0, 640.0, 700.0]]))
    res = run_case(layout, 135.0, CfdConfig(n=N, steps_scale=0.1), tmp_path / "case")
    air = res.solid == 0
    assert res.meta["info"]["sides"] == {"west": "outlet", "east": "inlet", "south": "inlet", "north": "outlet"}
    assert res.ux[air].mean() < 0 < res.uy[air].mean()


def test_sigterm_stops_parallel_generation_and_its_tools(tmp_path: Path) -> None:
    """SIGTERM to a 2-worker generation: the queued cases are dropped and the running OpenFOAM tools die with
    it (within seconds, not after the queue); no half-written case file is left."""
    import signal
    import time
    out, work = tmp_path / "out", tmp_path / "work"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "wind_server.cfd", "generate", "--out", str(out), "--seeds",
                             "10:30", "--n", "32", "--steps-scale", SCALE, "--workers", "2", "--work-dir", str(work)],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(4.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=15) != 0
    time.sleep(0.5)
    alive = subprocess.run(["pgrep", "-f", str(work)], capture_output=True, text=True).stdout.split()
    tools = []   # OpenFOAM tools still running in this test's case folders (others on the machine are not ours)
    for cwd in Path("/proc").glob("[0-9]*/cwd"):
        try:
            if str(cwd.resolve()).startswith(str(work)):
                tools.append(cwd.parent.name)
        except OSError:
            continue
    assert alive == [] and tools == [], f"processes left: generator {alive}, tools {tools}"
    assert len(list(out.glob("case_*.npz"))) < 20 and not list(out.glob(".*tmp*"))


def test_steady_fidelity_stops_after_simplefoam(tmp_path: Path) -> None:
    """``fidelity="steady"``: the low-fidelity label is stage 1 alone (no pimpleFoam run), with the same mesh and
    extraction as the truth, tagged ``mode: steady``; the stored case loads as a steady Case."""
    from wind_server.cfd.generate import save_case_npz
    from wind_server.data.cases import load_case
    layout = Layout(np.array([[300.0, 300.0, 420.0, 400.0]]))
    res = run_case(layout, 30.0, CfdConfig(n=N, steps_scale=0.1, fidelity="steady"), tmp_path / "case")
    assert res.meta["mode"] == "steady" and "pimpleFoam" not in res.meta["timings_wall"]
    assert res.meta["steady_iterations"] >= 5 and "simpleFoam" in res.meta["timings_wall"]
    air = res.solid == 0
    assert np.isfinite(res.ux).all() and res.ux[air].mean() > 0 and res.uy[air].mean() > 0
    assert (res.ux[~air] == 0).all()
    path = tmp_path / "case_0000001.npz"
    save_case_npz(path, res, layout_json_ft(layout))
    assert load_case(path).fidelity == "steady"
    with pytest.raises(ValueError, match="fidelity"):
        CfdConfig(fidelity="les")
