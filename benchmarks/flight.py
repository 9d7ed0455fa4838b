"""The benchmarks' view of a flight: (layout, inlet wind) cases flown in given fields, and the paired statistics.

``fly_cases`` turns cases and their fields into ``flight.scenario.Scenario`` objects and flies them with
``trainer.fly.fly_scenarios`` (the engine every flight uses): env ``j`` of the batch flies case ``j // E`` (``E``
episodes per case), every env ONE counted episode, so the start/target pairs depend only on the sim seed and the
cases' layouts, never on the field or the pilot: the same cases flown in two fields (OpenFOAM and the surrogate's
prediction of it) or by two pilots get identical start/target pairs, episode for episode
(``FlightResult.starts_m`` / ``targets_m`` let a caller check it). ``benchmarks.validation``,
``benchmarks.pilots_cfd`` and ``benchmarks.fig12`` fly through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol.layout import Layout
from protocol.schemas import WindField
from sim_server.outcomes import OUTCOMES
from trainer.fly import FlightResult
from trainer.pilots import escape_settings

__all__ = ["FlightCase", "FlightResult", "bootstrap_gap", "cfd_field", "escape_settings", "fly_cases", "json_safe",
           "outcome_by_group", "paired_gap", "rates"]


@dataclass(frozen=True)
class FlightCase:
    """One (layout, inlet wind) case. ``group`` is the bootstrap unit (the layout's id); ``layout`` in metres."""

    name: str
    group: str
    layout: Layout
    angle_deg: float
    speed_ms: float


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
    it on with these ``ShieldConfig.escape_<key>`` settings (``{"detour_s": 6.0}``, ``trainer.pilots``).
    ``plan_fields`` (one per case) / ``local_wind``: the planner plans in these fields instead of the flown ones
    and corrects for this local wind (trainer/expert.py: the map-informed planner; the hybrid's planner too).
    ``planner_filter``: the expert flies through the safety filter (trainer/shield.py, default settings) too.
    ``map_keep`` > 0: the policy's (and the hybrid's) filter also respects the map's nearest footprints
    (``ShieldConfig.map_keep``)."""
    from flight.scenario import Scenario
    from trainer.fly import fly_scenarios
    from trainer.pilots import PilotSpec

    if pilot not in ("policy", "expert", "hybrid"):
        raise ValueError(f"fly_cases: pilot must be 'policy', 'expert' or 'hybrid', got {pilot!r}")
    if plan_fields is not None and len(plan_fields) != len(cases):
        raise ValueError(f"fly_cases: plan_fields are one per case ({len(plan_fields)} for {len(cases)} cases, "
                         f"pilot {pilot!r}): the planner's, the hybrid's planner's or a forecast policy's forecast")
    if pilot == "hybrid" and plan_fields is None:
        raise ValueError("fly_cases: the hybrid pilot needs plan_fields (its planner's map-informed field)")
    if len(cases) != len(fields) or not cases:
        raise ValueError(f"fly_cases: need one field per case and at least one case ({len(cases)} cases, "
                         f"{len(fields)} fields)")
    on_policy = pilot == "policy" and escape is not False
    spec = PilotSpec(pilot, checkpoint=checkpoint, shield="on" if planner_filter and pilot == "expert" else "config",
                     escape="on" if on_policy else "off",
                     escape_settings=tuple(sorted(escape.items())) if isinstance(escape, dict) and on_policy else (),
                     map_keep=map_keep if pilot != "expert" else 0, local_wind=local_wind)
    scenarios = [Scenario(c.layout, f, plan_field=None if plan_fields is None else plan_fields[k], name=c.name,
                          group=c.group) for k, (c, f) in enumerate(zip(cases, fields))]
    res = fly_scenarios(spec, scenarios, episodes_per_case, seed, max_episode_s=max_episode_s, plot_envs=plot_envs,
                        desc=desc)
    e = int(episodes_per_case)
    for r in res.records:
        k = r["env"] // e
        r.update({"case": cases[k].name, "group": cases[k].group, "episode": r["env"] % e,
                  "case_speed_ms": cases[k].speed_ms})
    return res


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
    return {f"{o}_rate": sum(r["outcome"] == o for r in records) / n for o in OUTCOMES}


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
