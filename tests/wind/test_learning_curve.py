"""Learning-curve helpers: the power-law fit and the nested layout subsets (hand-computed)."""

from __future__ import annotations

import math

import pytest

from benchmarks.wind_learning_curve import layouts_for, power_law
from protocol.layout import random_layout
from wind_server.data.cases import Case
from wind_server.surrogate.train import subset_layouts


def test_power_law_recovers_an_exact_law() -> None:
    sizes = [10, 20, 40, 80]
    a, b = power_law(sizes, [2.0 * n ** -0.5 for n in sizes])
    assert a == pytest.approx(2.0) and b == pytest.approx(-0.5)
    # 2 N^-0.5 = 0.1  ->  N = 400
    assert layouts_for(a, b, 0.1) == pytest.approx(400.0)
    assert math.isinf(layouts_for(1.0, 0.02, 0.1))     # a rising curve never gets there
    with pytest.raises(ValueError, match=">= 2 sizes"):
        power_law([10], [0.3])


def _cases(n: int) -> list[Case]:
    import numpy as np

    from protocol.layout import WindCondition
    z = np.zeros((2, 2), np.float32)
    return [Case(name=f"c{i}", seed=i, layout=random_layout(i), wind=WindCondition(0.0, 5.0), ux=z, uy=z, p=z,
                 solid=z.astype(np.uint8), source="test", wall_time_s=0.0) for i in range(n)]


def test_subsets_are_nested_and_seeded() -> None:
    cases = _cases(10)
    small, big = subset_layouts(cases, 3, seed=0), subset_layouts(cases, 6, seed=0)
    assert len({c.layout_key for c in small}) == 3 and len({c.layout_key for c in big}) == 6
    assert {c.name for c in small} <= {c.name for c in big}
    assert [c.name for c in subset_layouts(cases, 3, seed=0)] == [c.name for c in small]
    with pytest.raises(ValueError, match="1..10"):
        subset_layouts(cases, 11, seed=0)


def test_recipes_name_real_config_fields_and_data() -> None:
    from pathlib import Path

    from benchmarks.wind_learning_curve import RECIPES
    from wind_server.surrogate.model import ModelConfig
    from wind_server.surrogate.train import TrainConfig

    root = Path(__file__).resolve().parents[2]
    for t_over, m_over in RECIPES.values():
        TrainConfig(**t_over)          # an unknown field raises TypeError
        ModelConfig(**m_over)
        if t_over.get("pseudo"):
            assert (root / t_over["pseudo"]).is_file(), t_over["pseudo"]
