"""The training-throughput benchmark runs every variant (paper net sequential / overlapped / 2 epochs, and rsl-rl's
builtin RNNModel) in the real loop and finds the variant of the config's defaults."""

from __future__ import annotations

import pytest

from benchmarks.train_speed import VARIANTS, BenchConfig, default_variant, measure


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_trains_in_the_benchmark(variant: str) -> None:
    bc = BenchConfig(env_counts=(4,), iterations=2, num_steps_per_env=4)
    r = measure(4, bc, variant)
    assert r["samples_per_s"] > 0 and 0.0 < r["rollout_frac"] <= 1.0


def test_default_variant_is_one_of_them() -> None:
    assert default_variant() in VARIANTS and not VARIANTS[default_variant()][2]
