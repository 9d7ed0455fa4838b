"""Summaries of evaluation episodes (numpy only, so the evaluation CLI answers fast): outcome rates, the
feasibility split (trainer/feasibility.py), rates by inlet speed, the episodes per wind mode, the plots to draw."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from sim_server.outcomes import OUTCOMES


def split_episodes(n: int, modes: tuple[str, ...]) -> dict[str, int]:
    """Episodes per wind mode following the cycle's ratio (largest remainder), summing to ``n``."""
    c = Counter(modes)
    exact = {m: n * c[m] / len(modes) for m in c}
    out = {m: int(v) for m, v in exact.items()}
    for m in sorted(c, key=lambda m: -(exact[m] - out[m]))[: n - sum(out.values())]:
        out[m] += 1
    return {m: k for m, k in out.items() if k > 0}


def pick_plots(trajs: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """Up to ``n`` trajectories to draw, failures included: non-successes fill up to half (rounded up) of the
    places first, then successes, then any remaining failures; each group in flight order."""
    fail = [k for k, t in enumerate(trajs) if t["outcome"] != "success"]
    succ = [k for k, t in enumerate(trajs) if t["outcome"] == "success"]
    k_fail = min(len(fail), max(n - len(succ), (n + 1) // 2))
    chosen = fail[:k_fail] + succ[: n - k_fail]
    return [trajs[k] for k in sorted(chosen)]


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(records)
    rate = {o: sum(r["outcome"] == o for r in records) / n if n else float("nan") for o in OUTCOMES}
    succ = [r for r in records if r["outcome"] == "success"]
    return {"episodes": n, **{f"{o}_rate": rate[o] for o in OUTCOMES},
            "mean_reward": float(np.mean(rew)) if (rew := [r["reward"] for r in records if "reward" in r]) else None,
            "mean_time_s": float(np.mean([r["time_s"] for r in succ])) if succ else None,
            "mean_path_m": float(np.mean([r["path_m"] for r in succ])) if succ else None,
            **feasibility_summary(records)}


def by_inlet_speed(records: list[dict[str, Any]], modes: dict[str, int], top_airspeed_ms: float
                   ) -> dict[str, dict[str, Any]]:
    """``summarize`` per windy mode, split at the drone's top airspeed: a headwind above it cannot be flown
    against in the open. Keys ``<mode>_inlet_le_13.4`` / ``<mode>_inlet_gt_13.4`` (the top airspeed, as given)."""
    return {f"{m}_inlet_{'le' if le else 'gt'}_{top_airspeed_ms:g}": summarize(
        [r for r in records if r["wind_mode"] == m and (r["inlet_speed_ms"] <= top_airspeed_ms) == le])
        for m in modes if m != "none" for le in (True, False)}


def feasibility_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Planner success and the policy's success on the planner's wins, for records carrying ``planner_outcome``
    (trainer/feasibility.py; empty when none do)."""
    rec = [r for r in records if r.get("planner_outcome")]
    if not rec:
        return {}
    wins = [r for r in rec if r["planner_outcome"] == "success"]
    both = sum(r["outcome"] == "success" for r in wins)
    beyond = sum(r["outcome"] == "success" and r["planner_outcome"] != "success" for r in rec)
    return {"planner_success_rate": len(wins) / len(rec), "feasible_episodes": len(wins),
            "success_rate_feasible": both / len(wins) if wins else None,
            "policy_wins_planner_lost": beyond}
