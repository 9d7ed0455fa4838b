"""What is flyable: the privileged planner replays every evaluation episode (same layout, wind field, start and
target), so the policy's success can be read on the episodes that can be won (``success_rate_feasible``).

Why: the evaluation draws headwinds up to 20 m/s against a drone whose top airspeed is 13.4 m/s; towards a target
in the open nobody can fly them. The planner (trainer/expert.py) knows the whole layout and wind field; an episode
it wins is feasible, and the policy's share of those is the honest headline. The full distribution stays beside it.

The replay: each recorded scenario (``flight.scenario.Scenario``: the episode's layout, field, start and target)
becomes one env of a batch (``trainer.fly.fly_scenarios``) and the planner flies one episode per env with the
evaluation's time limit. Results are cached under ``runs/eval_cache/`` by a key of the scenarios and the planner's
settings, so a repeated evaluation (same seed, same episodes) pays for the planner once.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from flight.scenario import Scenario
from trainer.config import save_json_atomic

CACHE_DIR = Path("runs/eval_cache")


def scenario_key(scenarios: list[Scenario], max_episode_s: float | None, extra: str = "") -> str:
    """A hex key of the scenarios' content (layouts, fields, starts, targets) and the time limit."""
    h = hashlib.blake2b(digest_size=12)
    for sc in scenarios:
        h.update(sc.content_key())
    h.update(f"{max_episode_s}|{extra}".encode())
    return h.hexdigest()


def planner_outcomes(scenarios: list[Scenario], max_episode_s: float | None, batch_envs: int = 25, seed: int = 0,
                     cache_dir: Path | None = CACHE_DIR) -> list[str]:
    """The planner's outcome ("success", "timeout", ...) on each scenario, in order; cached by content."""
    key = scenario_key(scenarios, max_episode_s, f"batch={batch_envs}|seed={seed}")
    path = None if cache_dir is None else Path(cache_dir) / f"planner_{key}.json"
    if path is not None and path.is_file():
        cached = json.loads(path.read_text(encoding="utf-8"))
        if len(cached.get("outcomes", [])) == len(scenarios):
            return list(cached["outcomes"])
    from trainer.fly import fly_scenarios
    from trainer.pilots import PilotSpec

    outcomes = [""] * len(scenarios)
    for windy in (False, True):
        idx = [k for k, sc in enumerate(scenarios) if sc.windy == windy]
        for b in range(0, len(idx), batch_envs):
            part = idx[b: b + batch_envs]
            res = fly_scenarios(PilotSpec("expert"), [scenarios[k] for k in part], 1, seed + b,
                                max_episode_s=max_episode_s, desc="planner replay")
            for k, r in zip(part, res.records):
                outcomes[k] = r["outcome"]
    if path is not None:
        save_json_atomic(path, {"key": key, "episodes": len(scenarios), "outcomes": outcomes})
    return outcomes
