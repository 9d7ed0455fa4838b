"""Fly a pilot through fixed (layout, wind field) cases, many cases in one vectorised batch.

The engine of ``benchmarks.validation`` and ``benchmarks.fig12``. Env ``j`` of a batch flies case ``j // E``
(``E`` episodes per case) through ``SimConfig.env_layout_files`` and ``sim_server.wind.PerEnvFieldWind``; every
env flies exactly ONE counted episode (quota 1), so the start/target pairs depend only on the sim seed and the
batch's list of layouts, never on the field or the pilot: the same cases flown in two fields (OpenFOAM and the
surrogate's prediction of it) or by two pilots get identical start/target pairs, episode for episode
(``FlightResult.starts_m`` / ``targets_m`` let a caller check it).
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from protocol.layout import Layout
from protocol.schemas import WindField


@dataclass(frozen=True)
class FlightCase:
    """One (layout, inlet wind) case. ``group`` is the bootstrap unit (the layout's id); ``layout`` in metres."""

    name: str
    group: str
    layout: Layout
    angle_deg: float
    speed_ms: float


@dataclass
class FlightResult:
    """Per-episode records (case, episode, outcome, time_s, path_m) and the start/target of every env, (N, 3) m."""

    records: list[dict[str, Any]]
    starts_m: np.ndarray
    targets_m: np.ndarray
    trajectories: list[dict[str, Any]]


def _layout_files(cases: list[FlightCase], folder: Path) -> list[str]:
    paths: list[str] = []
    seen: dict[int, str] = {}
    for c in cases:
        key = id(c.layout)
        if key not in seen:
            p = folder / f"layout_{len(seen):04d}.json"
            p.write_text(json.dumps(c.layout.to_json_dict()))
            seen[key] = str(p)
        paths.append(seen[key])
    return paths


def fly_cases(pilot: str, cases: list[FlightCase], fields: list[WindField], episodes_per_case: int, seed: int,
              checkpoint: str = "checkpoints/policy.pt", max_episode_s: float | None = None,
              plot_envs: set[int] | None = None, desc: str = "fly",
              escape: bool | dict[str, float] = False, plan_fields: list[WindField] | None = None,
              local_wind: str = "truth", planner_filter: bool = False, map_keep: int = 0) -> FlightResult:
    """Fly ``pilot`` ("policy": the checkpoint's actor with its safety filter setting and the perception it was
    trained with; "expert": the privileged planner, no filter; "hybrid": the policy handing stuck drones to the
    map-informed planner, trainer/hybrid.py) ``episodes_per_case`` times through each case, in its field
    (``fields[k]`` for ``cases[k]``, m/s). Deterministic actions; no retries (a timeout is a failure).
    ``escape``: the policy flies with the stuck recovery on (trainer/escape.py; inside its filter); a dict turns
    it on with these
    ``ShieldConfig.escape_<key>`` settings (``{"detour_s": 6.0}``), :func:`escape_settings` checks the keys.
    ``plan_fields`` (one per case) / ``local_wind``: the planner plans in these fields instead of the flown ones
    and corrects for this local wind (trainer/expert.py: the map-informed planner; the hybrid's planner too).
    ``planner_filter``: the expert flies through the safety filter (trainer/shield.py, default settings) too.
    ``map_keep`` > 0: the policy's (and the hybrid's) filter also respects the map's nearest footprints
    (``ShieldConfig.map_keep``)."""
    from sim_server.wind import PerEnvFieldWind
    from trainer.curriculum import PhaseTask
    from trainer.envs import make_env, make_sim_config, sim_task
    from trainer.evaluate import ExpertPilot, load_actor, run_mode, shield_config, trained_perception
    from trainer.shield import ShieldedEnv

    if pilot not in ("policy", "expert", "hybrid"):
        raise ValueError(f"fly_cases: pilot must be 'policy', 'expert' or 'hybrid', got {pilot!r}")
    if plan_fields is not None and (pilot == "policy" or len(plan_fields) != len(cases)):
        raise ValueError(f"fly_cases: plan_fields are for the expert and hybrid pilots, one per case "
                         f"({len(plan_fields)} for {len(cases)} cases, pilot {pilot!r})")
    if pilot == "hybrid" and plan_fields is None:
        raise ValueError("fly_cases: the hybrid pilot needs plan_fields (its planner's map-informed field)")
    if len(cases) != len(fields) or not cases:
        raise ValueError(f"fly_cases: need one field per case and at least one case ({len(cases)} cases, "
                         f"{len(fields)} fields)")
    e = int(episodes_per_case)
    n = len(cases) * e
    torch.manual_seed(seed)
    with tempfile.TemporaryDirectory(prefix="windsar-flight-") as tmp:
        files = _layout_files(cases, Path(tmp))
        env_files = tuple(f for f in files for _ in range(e))
        env_fields = [f for f in fields for _ in range(e)]
        task = PhaseTask("random", False, False, (1.3, 20.0))   # any windy mode: each env flies its own field
        # a policy sees what it was trained with (oracle boxes, or the front camera's); the planner needs none
        mode = trained_perception(checkpoint) if pilot != "expert" else "oracle"
        extra = {"perception": {"mode": mode}} if mode != "oracle" else {}
        sim_cfg = make_sim_config(n, seed, task, wind_source="none", env_layout_files=env_files, **extra)
        if max_episode_s is not None:
            sim_cfg = dataclasses.replace(sim_cfg, task=sim_task(task, max_episode_s))
        env = make_env(sim_cfg, wind=PerEnvFieldWind(env_fields))
        try:
            st = env.privileged()
            starts, targets = st.start_w_m.copy(), st.target_w_m.copy()
            cfg = None
            plan = None if plan_fields is None else [(f.ux, f.uy) for f in plan_fields for _ in range(e)]
            if pilot == "expert":
                actor: Any = ExpertPilot(env, plan_fields=plan, local_wind=local_wind)
            else:
                actor, cfg = load_actor(checkpoint, env.get_observations())
                if pilot == "hybrid":
                    from trainer.hybrid import HybridPilot

                    sh = cfg.shield if cfg is not None else None
                    actor = HybridPilot(actor, ExpertPilot(env, plan_fields=plan, local_wind=local_wind), n,
                                        env.cfg.control_hz, window_s=sh.escape_window_s if sh else 10.0,
                                        min_progress_m=sh.escape_progress_m if sh else 5.0,
                                        top_airspeed_ms=float(env.cfg.drone.top_airspeed_ms),
                                        max_climb_ms=float(env.cfg.drone.max_climb_ms))
            shield = shield_config("config", cfg, "on" if escape is not False and pilot == "policy" else "off")
            if isinstance(escape, dict) and pilot == "policy":
                shield = dataclasses.replace(shield, **escape_settings(escape))
            if planner_filter and pilot == "expert":
                shield = dataclasses.replace(shield, enabled=True)
            if map_keep and pilot != "expert":
                if not shield.enabled:
                    raise ValueError(f"map_keep={map_keep}: {checkpoint} flies without the safety filter; the map's "
                                     "footprints constrain the filter, so train or fly it with the filter on")
                shield = dataclasses.replace(shield, map_keep=map_keep)
            if shield.enabled:
                env = ShieldedEnv(env, shield)
            max_steps = 3 * int(env.max_episode_length) + 10
            with tqdm(total=n, desc=desc, unit="ep", leave=False, dynamic_ncols=True) as bar:
                recs, trajs = run_mode(actor, env, n, 0, max_steps, bar, plot_envs=plot_envs or set())
        finally:
            env.close()
    for r in recs:
        k = r["env"] // e
        r.update({"case": cases[k].name, "group": cases[k].group, "episode": r["env"] % e,
                  "case_speed_ms": cases[k].speed_ms})
    recs.sort(key=lambda r: r["env"])
    return FlightResult(recs, starts, targets, trajs)


def escape_settings(overrides: dict[str, float]) -> dict[str, Any]:
    """``{"detour_s": 6}`` -> ``{"escape_detour_s": 6.0}``, the ``ShieldConfig`` fields of the stuck recovery;
    raises ValueError naming the known keys for any other."""
    from trainer.config import ShieldConfig

    known = {f.name.removeprefix("escape_"): f for f in dataclasses.fields(ShieldConfig)
             if f.name.startswith("escape_")}
    bad = sorted(set(overrides) - set(known))
    if bad:
        raise ValueError(f"escape settings {bad} unknown; known: {sorted(known)}")
    return {f"escape_{k}": type(getattr(ShieldConfig(), f"escape_{k}"))(v) for k, v in overrides.items()}


def json_safe(x: Any) -> Any:
    """``x`` with every NaN / inf float replaced by None (strict JSON), recursively."""
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def rates(records: list[dict[str, Any]]) -> dict[str, float]:
    """Success / collision / timeout / out-of-bounds shares of ``records``."""
    n = max(len(records), 1)
    return {f"{o}_rate": sum(r["outcome"] == o for r in records) / n
            for o in ("success", "collision", "timeout", "out_of_bounds")}


def cfd_field(case: FlightCase, cfd_case: Any) -> WindField:
    """The OpenFOAM truth of ``cfd_case`` (a ``wind_server.data.cases.Case``, fields U / U_in) at the flown inlet
    speed, m/s (U / U_in is Reynolds-independent to 0.14 % on these cases)."""
    from protocol.layout import WindCondition

    s = case.speed_ms
    return WindField((cfd_case.ux * s).astype(np.float32), (cfd_case.uy * s).astype(np.float32),
                     cfd_case.layout.district_size_m / cfd_case.ux.shape[0],
                     wind=WindCondition(case.angle_deg, s), model="openfoam")


def outcome_by_group(records: list[dict[str, Any]], outcome: str,
                     skip_groups: tuple[str, ...] = ()) -> dict[str, list[float]]:
    """{group: [1.0 if the episode ended in ``outcome`` else 0.0, ...]} in episode order."""
    g: dict[str, list[float]] = {}
    for r in records:
        if r["group"] not in skip_groups:
            g.setdefault(r["group"], []).append(float(r["outcome"] == outcome))
    return g


def paired_gap(a_records: list[dict[str, Any]], b_records: list[dict[str, Any]], outcome: str, n_boot: int,
               seed: int, skip_groups: tuple[str, ...] = ()) -> tuple[float, float, float]:
    """Rate of ``outcome`` in ``a`` minus in ``b`` (paired episodes) and its 95 % interval over groups; the
    interval is (nan, nan) with a single group or ``n_boot`` 0."""
    a = outcome_by_group(a_records, outcome, skip_groups)
    b = outcome_by_group(b_records, outcome, skip_groups)
    if len(a) > 1 and n_boot > 0:
        return bootstrap_gap(a, b, n_boot, seed)
    return float(np.mean(sum(a.values(), [])) - np.mean(sum(b.values(), []))), float("nan"), float("nan")


def bootstrap_gap(a: dict[str, list[float]], b: dict[str, list[float]], n_boot: int = 2000,
                  seed: int = 0) -> tuple[float, float, float]:
    """Mean of (a - b) over episodes and its 95 % bootstrap interval, resampling GROUPS (layouts) with
    replacement: ``a[g]`` and ``b[g]`` are the paired per-episode values (0/1) of group ``g``."""
    groups = sorted(a)
    diff = np.array([np.mean(a[g]) - np.mean(b[g]) for g in groups])
    w = np.array([len(a[g]) for g in groups], dtype=np.float64)
    point = float(np.sum(diff * w) / np.sum(w))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(groups), size=(n_boot, len(groups)))
    boots = np.sum(diff[idx] * w[idx], axis=1) / np.sum(w[idx], axis=1)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return point, float(lo), float(hi)
