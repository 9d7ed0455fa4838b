"""The training-throughput benchmark runs both of its models (the paper net and rsl-rl's builtin RNNModel)."""

from __future__ import annotations

from benchmarks.train_speed import BenchConfig, measure


def test_both_models_train_in_the_benchmark() -> None:
    bc = BenchConfig(env_counts=(4,), iterations=1, num_steps_per_env=4)
    for builtin in (False, True):
        r = measure(4, bc, builtin=builtin)
        assert r["samples_per_s"] > 0 and 0.0 < r["rollout_frac"] < 1.0
