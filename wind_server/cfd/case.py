"""One OpenFOAM case end to end: write, mesh, steady start, URANS time-mean, extraction to the N x N grid.

Grids are ``[iy, ix]`` over the district (cell centres at ((ix + 0.5) dx, (iy + 0.5) dx), metres); velocities in
m/s in the district frame, p kinematic (m^2/s^2, 0 on the outlet sides), k in m^2/s^2; 0 in building cells.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from protocol.layout import Layout

from . import dicts
from .boundary import classify_sides, initial_fields
from .config import CfdConfig
from .foam_io import count_time_steps, final_residuals, latest_time, read_internal_field, time_dirs
from .mesh import block_mesh_dict, map_centres, margin_grading, solid_mask, topo_set_dict
from .runner import CfdError, check_openfoam, run_tool

SOLVER_NAME = "OpenFOAM v1912 pimpleFoam URANS time-mean, kEpsilon"
STEADY_SOLVER_NAME = "OpenFOAM v1912 simpleFoam steady, first-order upwind, kEpsilon (low fidelity)"


@dataclass
class CaseResult:
    """Extracted fields (float32 (n, n) [iy, ix]) and the case's metadata (the shared ``meta_json`` fields)."""

    ux: np.ndarray
    uy: np.ndarray
    p: np.ndarray
    k: np.ndarray
    solid: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| / ||b|| (0 when both are zero)."""
    nb = float(np.linalg.norm(b))
    return float(np.linalg.norm(a - b)) / nb if nb > 0 else float(np.linalg.norm(a))


class _Timer:
    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def add(self, name: str, run) -> None:
        self.wall[name] = self.wall.get(name, 0.0) + run.wall_s
        self.cpu[name] = self.cpu.get(name, 0.0) + run.cpu_s


def run_case(layout: Layout, angle_deg: float, cfg: CfdConfig, case_dir: str | Path,
             stage_cb: Callable[[str], None] | None = None) -> CaseResult:
    """Run the full recipe for one (layout, wind direction) in ``case_dir`` (created fresh; not deleted here).

    Args:
        layout: the district; its ``district_size_m`` overrides ``cfg.district_size_m``.
        angle_deg: direction the wind blows towards, degrees CCW from east.
        cfg: solver settings (``cfg.speed_ms`` is the inlet speed).
        stage_cb: called with a short stage name as the run proceeds (progress display).
    Raises:
        CfdError naming the failing tool and its log; OpenFoamMissingError when OpenFOAM is not installed.
    """
    check_openfoam()
    t_start = time.perf_counter()
    note = stage_cb or (lambda s: None)
    case = Path(case_dir).resolve()
    if case.exists():
        shutil.rmtree(case)
    (case / "0").mkdir(parents=True)
    L, n = float(layout.district_size_m), cfg.n
    dx = L / n
    grading = margin_grading(dx, cfg.margin_factor * L, cfg.max_ratio)
    solid, extra = solid_mask(layout, n)
    turb = cfg.inlet_turbulence()
    a = np.radians(angle_deg)
    u_in = cfg.speed_ms * np.array([np.cos(a), np.sin(a)])

    _write(case / "system/blockMeshDict", block_mesh_dict(n, L, grading))
    _write(case / "system/topoSetDict", topo_set_dict(layout, extra, n))
    _write(case / "system/controlDict", dicts.control_dict_steady(cfg.chunk_iters, cfg.chunk_iters,
                                                                  cfg.write_precision))
    _write(case / "system/fvSchemes", dicts.fv_schemes_steady())
    _write(case / "system/fvSolution", dicts.fv_solution_steady())
    _write(case / "constant/transportProperties", dicts.transport_properties(cfg.nu_m2s))
    _write(case / "constant/turbulenceProperties", dicts.turbulence_properties())
    for name, text in initial_fields(cfg, angle_deg).items():
        _write(case / "0" / name, text)

    timer = _Timer()
    to = cfg.tool_timeout_s
    note("mesh")
    timer.add("blockMesh", run_tool(["blockMesh"], case, "log.blockMesh", to))
    timer.add("topoSet", run_tool(["topoSet"], case, "log.topoSet", to))
    timer.add("subsetMesh", run_tool(["subsetMesh", "fluid", "-patch", "buildings", "-overwrite"], case,
                                     "log.subsetMesh", to))
    timer.add("writeCellCentres", run_tool(["postProcess", "-func", "writeCellCentres", "-time", "0"], case,
                                           "log.writeCellCentres", to))
    centres = read_internal_field(case / "0" / "C")
    for f in (case / "0").glob("C*"):
        f.unlink()
    total_before = (n + 2 * grading.n_cells) ** 2
    n_solid = int(solid.sum())
    if centres.shape[0] != total_before - n_solid:
        raise CfdError(f"mesh in {case} has {centres.shape[0]} cells, expected {total_before} - {n_solid} building "
                       f"cells = {total_before - n_solid}; topoSet and the numpy mask disagree (see log.topoSet)")
    cells, flat = map_centres(centres, n, L, solid)
    ncells = int(centres.shape[0])

    def district_u(time_dir: Path, name: str = "U") -> np.ndarray:
        return read_internal_field(time_dir / name, ncells)[cells, :2]

    # Stage 1: steady simpleFoam in chunks until the district velocity settles.
    note("simpleFoam")
    changes: list[float] = []
    prev: np.ndarray | None = None
    it, converged_residual, steady_log = 0, False, ""
    while it < cfg.max_iters:
        it += cfg.chunk_iters
        _write(case / "system/controlDict", dicts.control_dict_steady(it, cfg.chunk_iters, cfg.write_precision))
        run = run_tool(["simpleFoam"], case, f"log.simpleFoam.{it}", to)
        timer.add("simpleFoam", run)
        steady_log = run.log.read_text(errors="replace")
        t_last, d_last = latest_time(case)
        u = district_u(d_last)
        if not np.isfinite(u).all():
            raise CfdError(f"simpleFoam diverged (non-finite U at iteration {t_last:g}) in {case}; see log {run.log}")
        for t, d in time_dirs(case):
            if 0 < t < t_last:
                shutil.rmtree(d)
        if t_last < it - 0.5:  # residualControl reached before endTime
            converged_residual, it = True, int(round(t_last))
            break
        if prev is not None:
            changes.append(rel_l2(u, prev))
            if changes[-1] < cfg.steady_tol:
                break
        prev = u
    t_last, d_last = latest_time(case)
    if t_last <= 0:
        raise CfdError(f"simpleFoam wrote no iteration in {case}; see log {case / f'log.simpleFoam.{it}'}")
    shutil.rmtree(case / "0")
    d_last.rename(case / "0")
    shutil.rmtree(case / "0" / "uniform", ignore_errors=True)

    def grid(values: np.ndarray) -> np.ndarray:
        g = np.zeros(n * n, dtype=np.float64)
        g[flat] = values
        return g.reshape(n, n).astype(np.float32)

    steady_meta: dict[str, Any] = {"steady_iterations": it, "steady_converged_residual": converged_residual,
                   "steady_change_per_chunk": changes, "steady_final_residuals": final_residuals(steady_log),
                   "L": L, "dx": dx, "n": n, "speed": cfg.speed_ms, "angle_deg": float(angle_deg), "nprocs": 1,
                   "ncells": ncells, "ncells_district": int(flat.size),
                   "info": {"total_cells_before_subset": total_before, "margin_cells": grading.n_cells,
                            "margin_ratio": grading.ratio, "courtyard_cells_filled": int(len(extra)),
                            "sides": classify_sides(angle_deg, cfg.side_threshold), "u_in": u_in.tolist(), **turb},
                   "speed_ms": cfg.speed_ms, "settings": cfg.to_json_dict(), "case": str(case)}
    if cfg.fidelity == "steady":
        note("extract")
        u0 = read_internal_field(case / "0" / "U", ncells)
        p0, k0 = read_internal_field(case / "0" / "p", ncells), read_internal_field(case / "0" / "k", ncells)
        out = CaseResult(grid(u0[cells, 0]), grid(u0[cells, 1]), grid(p0[cells]), grid(k0[cells]),
                         solid.astype(np.uint8))
        for name in ("ux", "uy", "p", "k"):
            if not np.isfinite(getattr(out, name)).all():
                raise CfdError(f"non-finite {name} in the steady field in {case}; see its simpleFoam logs")
        out.meta = {**steady_meta, "mode": "steady", "solver": STEADY_SOLVER_NAME, "timings_wall": timer.wall,
                    "timings_cpu": timer.cpu, "wall_time": time.perf_counter() - t_start}
        return out

    # Stage 2: URANS from the steady field; the time-mean is the ground truth.
    note("pimpleFoam")
    end_s = cfg.spinup_s + cfg.average_s
    dt0 = 0.25 * cfg.max_co * dx / cfg.speed_ms
    _write(case / "system/controlDict", dicts.control_dict_urans(end_s, cfg.write_interval_s, dt0, cfg.max_co,
                                                                 cfg.spinup_s, cfg.write_precision))
    _write(case / "system/fvSchemes", dicts.fv_schemes_urans())
    _write(case / "system/fvSolution", dicts.fv_solution_urans(cfg.n_correctors))
    run = run_tool(["pimpleFoam"], case, "log.pimpleFoam", to)
    timer.add("pimpleFoam", run)
    urans_steps = count_time_steps(run.log.read_text(errors="replace"))
    times = [(t, d) for t, d in time_dirs(case) if t > 0]
    if not times or abs(times[-1][0] - end_s) > 1e-6 * end_s + 1e-9 or not (times[-1][1] / "UMean").is_file():
        raise CfdError(f"pimpleFoam did not write the mean at t = {end_s:g} s in {case}; see log {run.log}")
    t_end, d_end = times[-1]
    note("extract")

    u_mean = read_internal_field(d_end / "UMean", ncells)
    p_mean = read_internal_field(d_end / "pMean", ncells)
    k_mean = read_internal_field(d_end / "kMean", ncells)
    out = CaseResult(grid(u_mean[cells, 0]), grid(u_mean[cells, 1]), grid(p_mean[cells]), grid(k_mean[cells]),
                     solid.astype(np.uint8))
    for name in ("ux", "uy", "p", "k"):
        if not np.isfinite(getattr(out, name)).all():
            raise CfdError(f"non-finite {name} in the URANS mean in {case}; see log {run.log}")
    window_change = None
    earlier = [(t, d) for t, d in times[:-1] if t > cfg.spinup_s + 1e-9 and (d / "UMean").is_file()]
    if earlier:
        window_change = rel_l2(u_mean[cells, :2], district_u(earlier[-1][1], "UMean"))

    out.meta = {**steady_meta, "mean_change_last_window": window_change, "urans_steps": urans_steps,
                "urans_time": [cfg.spinup_s, cfg.average_s], "mode": "urans", "solver": SOLVER_NAME,
                "timings_wall": timer.wall, "timings_cpu": timer.cpu, "wall_time": time.perf_counter() - t_start,
                "info": {**steady_meta["info"], "t_end": t_end}}
    return out
