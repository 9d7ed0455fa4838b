"""Wind sources and the batched bilinear sampler."""

import numpy as np
import pytest

from protocol.layout import WindCondition
from protocol.schemas import WindField
from sim_server.config import SimConfig, TaskConfig
from sim_server.core import DistrictCore
from sim_server.wind import FieldFileWind, NoWind, UniformWind, WindGrid, sample_field


def test_bilinear_sampler_is_exact_on_linear_fields():
    n, L = 32, 914.4
    dx = L / n
    c = (np.arange(n) + 0.5) * dx
    ux = np.broadcast_to(0.01 * c[None, :], (n, n)).astype(np.float32)       # linear in x
    uy = np.broadcast_to(-0.02 * c[:, None], (n, n)).astype(np.float32)      # linear in y
    f = WindField(ux=np.ascontiguousarray(ux), uy=np.ascontiguousarray(uy), dx_m=dx)
    x = np.array([100.0, 333.3, 700.0])
    y = np.array([50.0, 420.0, 880.0])
    gx, gy = sample_field(f, x, y)
    np.testing.assert_allclose(gx, 0.01 * x, rtol=1e-5)
    np.testing.assert_allclose(gy, -0.02 * y, rtol=1e-5)
    grid = WindGrid(2, n)
    grid.set_field(0, f, L)
    grid.set_field(1, None, L)
    wx, wy = grid.sample(np.array([333.3, 333.3]), np.array([420.0, 420.0]))
    assert wx[0] == pytest.approx(3.333, rel=1e-4) and wx[1] == 0.0 and wy[1] == 0.0


def test_resampling_other_resolutions():
    f = WindField.uniform(WindCondition(90.0, 7.0), n=64)
    grid = WindGrid(1, 128)
    grid.set_field(0, f, 914.4)
    wx, wy = grid.sample(np.array([400.0]), np.array([400.0]))
    assert wy[0] == pytest.approx(7.0, rel=1e-5) and abs(wx[0]) < 1e-5


def test_sources_give_per_env_winds(tmp_path):
    task = TaskConfig(wind_mode="random", speed_range_ms=(3.0, 6.0))
    core = DistrictCore(SimConfig(num_envs=3, seed=1, task=task), wind=UniformWind())
    try:
        core.reset([0, 1, 2])
        speeds = [w.speed_ms for w in core.winds]
        assert len(set(speeds)) == 3 and all(3.0 <= s <= 6.0 for s in speeds)
        wx, wy = core.grid.sample(core.pos[:, 0], core.pos[:, 1])
        np.testing.assert_allclose(np.hypot(wx, wy), speeds, rtol=1e-5)
    finally:
        core.close()
    core = DistrictCore(SimConfig(num_envs=2, seed=1, task=task), wind=NoWind())
    try:
        core.reset([0, 1])
        assert not core.grid.active.any()
    finally:
        core.close()


def test_field_file_source(tmp_path, hand_layout_file):
    n = 128
    ux = np.full((n, n), 4.0, np.float32)
    ux[:, n // 2:] = 12.0
    path = tmp_path / "case.npz"
    np.savez(path, Ux=ux, Uy=np.zeros((n, n), np.float32), dx_m=914.4 / n)
    cfg = SimConfig(num_envs=1, layout_file=hand_layout_file, wind_source="field", wind_field_file=str(path),
                    task=TaskConfig(wind_mode="random"))
    core = DistrictCore(cfg)
    try:
        core.reset([0])
        wx, _ = core.grid.sample(np.array([100.0]), np.array([450.0]))
        assert wx[0] == pytest.approx(4.0)
        wx, _ = core.grid.sample(np.array([800.0]), np.array([450.0]))
        assert wx[0] == pytest.approx(12.0)
    finally:
        core.close()
    src = FieldFileWind(str(path))
    src.bind(1, lambda i: (None, WindCondition(0.0, 0.0)))
    assert src.next_episodes([0])[0][2] is None                     # wind_mode none still means still air


def test_wind_grid_refuses_non_finite_and_bad_fields() -> None:
    import pytest

    from protocol.schemas import WindField
    from sim_server.wind import WindGrid

    g = WindGrid(2, 8)
    ok = np.ones((8, 8), np.float32)
    g.set_field(0, WindField(ok, ok, 914.4 / 8), 914.4)
    assert g.active[0]
    bad = ok.copy()
    bad[2, 2] = np.nan
    with pytest.raises(ValueError, match="env 1: the wind field .* NaN"):
        g.set_field(1, WindField(bad, ok, 914.4 / 8), 914.4)
    with pytest.raises(ValueError, match="same N x N"):
        g.set_field(1, WindField(np.ones((1, 1), np.float32), np.ones((1, 1), np.float32), 914.4), 914.4)
