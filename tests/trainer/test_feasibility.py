"""The planner replay that decides which evaluation episodes are flyable: faithful (the planner's own episodes,
replayed, end the same way), cached by content, and summarised by hand-computed rules."""

from __future__ import annotations

from pathlib import Path

import pytest
from tqdm import tqdm

from trainer.eval_summary import feasibility_summary, summarize
from trainer.feasibility import planner_outcomes


def _flown(mode: str) -> list[dict]:
    from flight.loop import fly_episodes
    from sim_server.tasks import eval_task
    from trainer.envs import make_env, make_sim_config
    from trainer.pilots import ExpertPilot

    cfg = make_sim_config(4, 5, eval_task(mode),
                          wind_source="uniform" if mode != "none" else "none", layout_seed0=777000, n_layouts=10**6)
    env = make_env(cfg)
    try:
        with tqdm(total=4, disable=True) as bar:
            recs, _ = fly_episodes(ExpertPilot(env), env, 4, bar, max_steps=5000, keep_scenarios=True)
    finally:
        env.close()
    return recs


@pytest.mark.parametrize("mode", ["none", "random"])
def test_replaying_the_planners_own_episodes_gives_its_outcomes(mode: str, tmp_path: Path) -> None:
    recs = _flown(mode)
    scen = [r["scenario"] for r in recs]
    assert planner_outcomes(scen, None, batch_envs=4, cache_dir=tmp_path) == [r["outcome"] for r in recs]
    cached = list(tmp_path.glob("planner_*.json"))
    assert len(cached) == 1
    assert planner_outcomes(scen, None, batch_envs=4, cache_dir=tmp_path) == [r["outcome"] for r in recs]


def test_feasibility_summary_hand_computed() -> None:
    rec = [{"outcome": "success", "planner_outcome": "success"},
           {"outcome": "timeout", "planner_outcome": "success"},
           {"outcome": "success", "planner_outcome": "timeout"},      # the policy beat the planner
           {"outcome": "timeout", "planner_outcome": "timeout"}]
    assert feasibility_summary(rec) == {"planner_success_rate": 0.5, "feasible_episodes": 2,
                                        "success_rate_feasible": 0.5, "policy_wins_planner_lost": 1}
    assert feasibility_summary([{"outcome": "success"}]) == {}
    s = summarize([dict(r, time_s=1.0, path_m=1.0) for r in rec])
    assert s["success_rate"] == 0.5 and s["success_rate_feasible"] == 0.5
