"""``SplitWind`` and ``SimConfig.cfd_pool_env_fraction``: part of the envs on the CFD pool's OpenFOAM fields, the
rest on another source (the wind service in training), each part seeing its own envs numbered from 0."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from protocol.layout import Layout, WindCondition
from protocol.schemas import WindField
from sim_server.wind import Episode, SplitWind, UniformWind, WindSource

L = 914.4


class _Recording(WindSource):
    """Returns the drawn (layout, wind) with a uniform field whose ux is ``tag``; records the ids it was asked."""

    def __init__(self, tag: float, wait_s: float) -> None:
        super().__init__()
        self.tag, self.asked, self.wait_s_total = tag, [], wait_s
        self.closed = False

    def next_episodes(self, env_ids: Any) -> list[Episode]:
        self.asked.append(list(env_ids))
        return super().next_episodes(env_ids)

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        return WindField(ux=np.full((2, 2), self.tag), uy=np.zeros((2, 2)), dx_m=L / 2, wind=wind)

    def close(self) -> None:
        self.closed = True


def _draw_log() -> tuple[list[int], Any]:
    drawn: list[int] = []
    lay = Layout(buildings_m=np.zeros((0, 4)))

    def draw(env_id: int) -> tuple[Layout, WindCondition]:
        drawn.append(env_id)
        return lay, WindCondition(float(env_id), 5.0)      # the angle names the global env id
    return drawn, draw


def test_each_part_sees_its_own_envs_from_zero_and_the_order_is_kept() -> None:
    """5 envs, 2 on ``first``: asking for envs [4, 0, 3, 1] asks ``first`` for [0, 1] and ``rest`` for [2, 1]
    (envs 4 and 3 renumbered), draws the global envs 0, 1, 4, 3, and returns them in the asked order."""
    a, b = _Recording(1.0, 0.25), _Recording(2.0, 0.5)
    split = SplitWind(a, b, 2)
    drawn, draw = _draw_log()
    split.bind(5, draw)
    assert (a.num_envs, b.num_envs) == (2, 3)
    out = split.next_episodes([4, 0, 3, 1])
    assert a.asked == [[0, 1]] and b.asked == [[2, 1]]
    assert sorted(drawn) == [0, 1, 3, 4]
    assert [w.angle_deg for _, w, _ in out] == [4.0, 0.0, 3.0, 1.0]
    assert [float(f.ux[0, 0]) for _, _, f in out if f is not None] == [2.0, 1.0, 2.0, 1.0]
    assert split.wait_s_total == pytest.approx(0.75)
    assert split.next_episodes([2])[0][1].angle_deg == 2.0 and a.asked == [[0, 1]]   # one part only
    split.close()
    assert a.closed and b.closed


def test_bad_splits_and_ids_are_refused() -> None:
    with pytest.raises(ValueError, match="n_first must be >= 1"):
        SplitWind(UniformWind(), UniformWind(), 0)
    _, draw = _draw_log()
    with pytest.raises(ValueError, match="below num_envs"):
        SplitWind(UniformWind(), UniformWind(), 3).bind(3, draw)
    split = SplitWind(UniformWind(), UniformWind(), 1)
    split.bind(2, draw)
    with pytest.raises(ValueError, match="env ids must be in 0..1"):
        split.next_episodes([2])


def test_the_fraction_is_checked_and_rounds_to_at_least_one_env() -> None:
    from sim_server.config import SimConfig

    with pytest.raises(ValueError, match="cfd_pool_env_fraction"):
        SimConfig(cfd_pool_file="p.npz", cfd_pool_env_fraction=0.0)
    with pytest.raises(ValueError, match="needs cfd_pool_file"):
        SimConfig(cfd_pool_env_fraction=0.5)
    assert SimConfig(num_envs=64, cfd_pool_file="p.npz", cfd_pool_env_fraction=0.25).pool_envs() == 16
    assert SimConfig(num_envs=3, cfd_pool_file="p.npz", cfd_pool_env_fraction=0.01).pool_envs() == 1
    assert SimConfig(num_envs=3, cfd_pool_file="p.npz").pool_envs() == 3
    assert SimConfig(num_envs=4, cfd_pool_file="p.npz", cfd_pool_env_fraction=0.9).pool_envs() == 3  # not 4: a split
    assert SimConfig(num_envs=3).pool_envs() == 0


def test_the_env_flies_half_its_envs_in_the_pool_and_half_in_the_given_source(tmp_path: Path) -> None:
    """4 envs, fraction 0.5: envs 0-1 fly pool layouts in their OpenFOAM fields (|U| = 0.5 U_in everywhere in
    this hand-made pool), envs 2-3 random layouts in the uniform free stream (|U| = U_in); without a source for
    the others, or with one env only, the env says what to do."""
    from sim_server.config import SimConfig, TaskConfig
    from sim_server.vec_env import DistrictVecEnv
    from tests.sim.test_cfd_pool import _write_pool

    path = _write_pool(tmp_path / "p.npz", angles=(30.0, 200.0), ux=0.5, uy=0.0)
    cfg = SimConfig(num_envs=4, seed=5, wind_source="cfd_pool", cfd_pool_file=str(path), cfd_pool_env_fraction=0.5,
                    task=TaskConfig(wind_mode="random", speed_range_ms=(4.0, 8.0)))
    with pytest.raises(ValueError, match="pass their wind source"):
        DistrictVecEnv(cfg)
    with pytest.raises(ValueError, match="at least 2 envs"):
        DistrictVecEnv(dataclasses.replace(cfg, num_envs=1), wind=UniformWind())
    env = DistrictVecEnv(cfg, wind=UniformWind())
    try:
        core = env.core
        assert core.pool is not None
        for _ in range(3):
            for i in range(4):
                lay, wind, field = core.layouts[i], core.winds[i], core.fields[i]
                assert lay is not None and wind is not None and field is not None
                on_pool = core.pool.pair_of(lay) is not None
                assert on_pool == (i < 2)
                speed = float(np.hypot(field.ux, field.uy).mean())
                assert speed == pytest.approx((0.5 if i < 2 else 1.0) * wind.speed_ms, rel=1e-3)
            env.core.reset(np.arange(4))
    finally:
        env.close()
