"""The seed spread of the quick run's learning check, hand-computed."""

from __future__ import annotations

import pytest

from benchmarks.quick_spread import spread


def _curve(succ: list[float], rew: list[float]) -> list[dict]:
    return [{"iteration": it, "success_rate": s, "mean_reward": r} for it, s, r in zip((0, 40), succ, rew)]


def test_spread_is_min_max_mean_and_population_sd() -> None:
    rows = spread({1: _curve([0.0, 0.125], [-10.0, 50.0]), 2: _curve([0.0, 0.375], [-10.0, 70.0])})
    assert rows[0] == {"iteration": 0, "success_min": 0.0, "success_max": 0.0, "success_mean": 0.0,
                       "success_sd": 0.0, "reward_min": -10.0, "reward_max": -10.0, "reward_mean": -10.0,
                       "reward_sd": 0.0}
    # success 0.125, 0.375: mean 0.25, population sd 0.125; reward 50, 70: mean 60, sd 10
    assert rows[1] == {"iteration": 40, "success_min": 0.125, "success_max": 0.375, "success_mean": 0.25,
                       "success_sd": 0.125, "reward_min": 50.0, "reward_max": 70.0, "reward_mean": 60.0,
                       "reward_sd": 10.0}


def test_one_seed_has_no_spread() -> None:
    (row, _) = spread({3: _curve([0.5, 0.25], [1.0, 2.0])})
    assert row["success_min"] == row["success_max"] == 0.5 and row["success_sd"] == 0.0


def test_seeds_checked_at_different_iterations_are_refused() -> None:
    other = [{"iteration": 0, "success_rate": 0.0, "mean_reward": 0.0}]
    with pytest.raises(ValueError, match="different iterations"):
        spread({1: _curve([0.0, 0.1], [0.0, 1.0]), 2: other})
