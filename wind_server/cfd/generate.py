"""Data-set generation (many seeds, resumable, atomic npz writes) and reproduction of stored cases.

npz format (the shared ``openfoam-urans-128`` set): ``Ux``, ``Uy``, ``p``, ``k`` float32 (n, n) ``[iy, ix]``;
``solid`` uint8; ``layout_json`` (str, units "ft" like the shared set); ``meta_json`` (str).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from protocol.layout import DISTRICT_SIZE_M, FT_TO_M, Layout, random_layout

from .case import CaseResult, rel_l2, run_case
from .config import CfdConfig

SHARED_SEEDS = range(1000, 1045)
"""Layout seeds of the shared data set: never generated again by this project."""
ANGLE_STREAM = 0x57494E44  # "WIND": second entropy word of the per-case direction rng
DEFAULT_WORK_ROOT = Path(os.environ.get("TMPDIR", "/tmp")) / "windsar-cfd-work"


def case_name(seed: int) -> str:
    return f"case_{seed:07d}"


def wind_angle_for_seed(seed: int) -> float:
    """Wind direction (deg, towards, CCW from east) of a seed: uniform in [0, 360) from
    ``default_rng((seed, 0x57494E44))``, rounded to 1e-3 deg like the shared set."""
    a = round(float(np.random.default_rng((seed, ANGLE_STREAM)).uniform(0.0, 360.0)), 3)
    return 0.0 if a >= 360.0 else a


def layout_json_ft(layout: Layout) -> dict[str, Any]:
    """The shared set's layout JSON: units "ft", coordinates rounded to 1e-3 ft, no heights (2D)."""
    return {"units": "ft", "district_size": round(layout.district_size_m / FT_TO_M, 3),
            "buildings": [[round(float(v) / FT_TO_M, 3) for v in b] for b in layout.buildings_m]}


def save_case_npz(path: Path, res: CaseResult, layout_json: dict[str, Any]) -> None:
    """Write the npz atomically (temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.npz")
    try:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, Ux=res.ux, Uy=res.uy, p=res.p, k=res.k, solid=res.solid,
                                layout_json=np.array(json.dumps(layout_json)),
                                meta_json=np.array(json.dumps(res.meta)))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


LAYOUT_KINDS = ("random", "streets")
"""What a seed draws: ``random`` the data set's 49-building districts (``random_layout``), ``streets`` a
Manhattan-like street grid (``protocol.street_grid.random_street_grid``)."""


def layout_for_seed(seed: int, kind: str = "random") -> Layout:
    if kind == "random":
        return random_layout(seed)
    if kind == "streets":
        from protocol.street_grid import random_street_grid, street_grid_layout
        return street_grid_layout(random_street_grid(seed))
    raise ValueError(f"layout kind {kind!r}: use one of {LAYOUT_KINDS}")


def generate_one(seed: int, out_dir: str | Path, cfg: CfdConfig, work_root: str | Path, tag: str,
                 keep_case: bool = False, kind: str = "random") -> dict[str, Any]:
    """Generate ``out_dir/case_SSSSSSS.npz`` for one layout seed (skipped when it exists); ``kind``: what the
    seed draws (``LAYOUT_KINDS``).

    Returns ``{"seed", "status": "done"|"skipped", "wall_s", "path"}``. On failure the case folder is kept and
    the CfdError names its log.
    """
    out = Path(out_dir) / f"{case_name(seed)}.npz"
    if out.exists():
        return {"seed": seed, "status": "skipped", "wall_s": 0.0, "path": str(out)}
    if seed in SHARED_SEEDS:
        raise ValueError(f"seed {seed} belongs to the shared data set (1000-1044); choose seeds outside that range")
    lj = layout_json_ft(layout_for_seed(seed, kind))
    layout, _ = Layout.from_json_dict(lj)  # mesh exactly what is stored, so a reproduction meshes the same
    angle = wind_angle_for_seed(seed)
    case_dir = Path(work_root) / f"{case_name(seed)}.{os.getpid()}"
    t0 = time.perf_counter()
    res = run_case(layout, angle, replace(cfg, district_size_m=layout.district_size_m), case_dir)
    res.meta.update({"tag": tag, "seed": seed, "generator": "wind_server.cfd", "layout_kind": kind,
                     "angle_rng": f"default_rng(({seed}, {ANGLE_STREAM:#x})).uniform(0, 360), rounded 1e-3"})
    save_case_npz(out, res, lj)
    if not keep_case:
        shutil.rmtree(case_dir, ignore_errors=True)
    return {"seed": seed, "status": "done", "wall_s": time.perf_counter() - t0, "path": str(out)}


def generate_layout_case(layout: Layout, wind_angle_deg: float, name: str, out_dir: str | Path, cfg: CfdConfig,
                         work_root: str | Path, tag: str, source: str, keep_case: bool = False) -> dict[str, Any]:
    """Generate ``out_dir/NAME.npz`` for a given layout (e.g. a street grid) and wind direction; skipped when it
    exists (resumable). ``cfg.speed_ms`` is the inlet speed; ``source`` (the layout file) goes into meta_json."""
    out = Path(out_dir) / f"{name}.npz"
    if out.exists():
        return {"name": name, "status": "skipped", "wall_s": 0.0, "path": str(out)}
    lj = layout_json_ft(layout)
    stored, _ = Layout.from_json_dict(lj)  # mesh exactly what is stored (1e-3 ft rounding)
    case_dir = Path(work_root) / f"{name}.{os.getpid()}"
    t0 = time.perf_counter()
    res = run_case(stored, wind_angle_deg, replace(cfg, district_size_m=stored.district_size_m), case_dir)
    res.meta.update({"tag": tag, "name": name, "layout_source": source, "generator": "wind_server.cfd"})
    save_case_npz(out, res, lj)
    if not keep_case:
        shutil.rmtree(case_dir, ignore_errors=True)
    return {"name": name, "status": "done", "wall_s": time.perf_counter() - t0, "path": str(out)}


def load_case(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any], dict[str, Any]]:
    """Arrays, layout JSON dict and meta dict of a stored case."""
    with np.load(path) as d:
        arrays = {k: d[k] for k in ("Ux", "Uy", "p", "k", "solid")}
        return arrays, json.loads(str(d["layout_json"])), json.loads(str(d["meta_json"]))


def compare_fields(res: CaseResult, ref: dict[str, np.ndarray], speed_ms: float) -> dict[str, float]:
    """Relative L2 differences over the reference's air cells: velocity (both components), |U|, p (mean
    removed, scaled by U_in^2) and k."""
    air = ref["solid"] == 0
    u_new = np.stack([res.ux[air], res.uy[air]], axis=1).astype(np.float64)
    u_ref = np.stack([ref["Ux"][air], ref["Uy"][air]], axis=1).astype(np.float64)
    p_new, p_ref = res.p[air].astype(np.float64), ref["p"][air].astype(np.float64)
    return {
        "rel_l2_velocity": rel_l2(u_new, u_ref),
        "rel_l2_speed": rel_l2(np.linalg.norm(u_new, axis=1), np.linalg.norm(u_ref, axis=1)),
        "rel_l2_p_mean_removed": rel_l2(p_new - p_new.mean(), p_ref - p_ref.mean()),
        "rel_l2_k": rel_l2(res.k[air].astype(np.float64), ref["k"][air].astype(np.float64)),
        "solid_cells_differing": int((res.solid != ref["solid"]).sum()),
        "mean_speed_over_u_in": float(np.linalg.norm(u_new, axis=1).mean() / speed_ms),
    }


def reproduce(case_npz: str | Path, cfg: CfdConfig, work_root: str | Path, save_npz: str | Path | None = None,
              keep_case: bool = False) -> dict[str, Any]:
    """Rebuild a stored case from its ``layout_json`` and ``meta_json`` angle/speed/grid and compare."""
    ref, lj, meta = load_case(case_npz)
    layout, _ = Layout.from_json_dict(lj)
    n = int(meta.get("n", int(ref["Ux"].shape[0])))
    speed = float(meta.get("speed_ms", meta.get("speed", cfg.speed_ms)))
    angle = float(meta["angle_deg"])
    # cases made by this generator carry their settings; the shared ones use the defaults (the README recipe)
    scale = float(meta.get("settings", {}).get("steps_scale", cfg.steps_scale))
    run_cfg = replace(cfg, n=n, speed_ms=speed, steps_scale=scale, district_size_m=layout.district_size_m)
    name = Path(case_npz).stem
    case_dir = Path(work_root) / f"reproduce_{name}.{os.getpid()}"
    res = run_case(layout, angle, run_cfg, case_dir)
    res.meta.update({"tag": "reproduction", "reproduces": str(case_npz), "generator": "wind_server.cfd"})
    if save_npz:
        save_case_npz(Path(save_npz), res, lj)
    if not keep_case:
        shutil.rmtree(case_dir, ignore_errors=True)
    cmp = compare_fields(res, ref, speed)
    return {"case": name, "source": str(case_npz), "angle_deg": angle, "speed_ms": speed, "n": n,
            **cmp, "wall_s": res.meta["wall_time"], "reference_wall_s": meta.get("wall_time"),
            "steady_iterations": res.meta["steady_iterations"],
            "reference_steady_iterations": meta.get("steady_iterations"),
            "urans_steps": res.meta["urans_steps"], "reference_urans_steps": meta.get("urans_steps"),
            "mean_change_last_window": res.meta["mean_change_last_window"],
            "timings_wall": res.meta["timings_wall"], "timings_cpu": res.meta["timings_cpu"],
            "cpu_s": sum(res.meta["timings_cpu"].values()),
            "reference_cpu_s": sum(meta.get("timings_cpu", {}).values()) or None,
            "settings": run_cfg.to_json_dict()}


__all__ = ["DISTRICT_SIZE_M", "SHARED_SEEDS", "case_name", "generate_layout_case", "generate_one", "layout_json_ft", "load_case",
           "reproduce", "save_case_npz", "wind_angle_for_seed"]
