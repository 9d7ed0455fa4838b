"""The forecast observation (sim_server/forecast.py), hand-computed: the weather report's error, the patch in the
target frame, the map's occupancy, the felt-wind history; the forecast read is never the field flown, and a
paper-87 env is unchanged beside a forecast one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from protocol.layout import WindCondition
from protocol.schemas import WindField
from sim_server.config import SimConfig, TaskConfig
from sim_server.forecast import (
    FORECAST_KEY,
    ForecastConfig,
    occupancy,
    patch_offsets,
    report_inlet,
    to_target_frame,
)
from sim_server.vec_env import DistrictVecEnv

TOP = 13.4


def uniform_forecast(layout, wind):
    return WindField.uniform(wind, n=32, district_size_m=layout.district_size_m)


def _env(forecast: ForecastConfig | None, seed: int = 3, n: int = 4) -> DistrictVecEnv:
    cfg = SimConfig(num_envs=n, seed=seed, wind_source="uniform", task=TaskConfig(wind_mode="random"),
                    forecast=forecast or ForecastConfig())
    return DistrictVecEnv(cfg, forecaster=uniform_forecast if forecast else None)


def test_the_report_is_off_by_the_configured_error_and_exact_at_zero() -> None:
    w = WindCondition(355.0, 10.0)
    assert report_inlet(w, np.array([1.0, -1.0]), 10.0, 15.0) == WindCondition(5.0, 8.5)   # 365 -> 5 deg; -15 %
    assert report_inlet(w, np.array([-1.0, 1.0]), 20.0, 25.0) == WindCondition(335.0, 12.5)
    assert report_inlet(w, np.array([1.0, 1.0]), 0.0, 0.0) == w


def test_the_block_size_and_patch_layout() -> None:
    cfg = ForecastConfig(enabled=True)
    assert cfg.dim == 4 * 121 + 2 * 8 + 3 + 5 == 508
    assert ForecastConfig(route=False).dim == 3 * 121 + 2 * 8 + 3 == 382
    ox, oy = patch_offsets(ForecastConfig(patch_cells=3, cell_m=20.0))
    # row-major over y', then x': (-20,-20), (0,-20), (20,-20), (-20,0), ...
    assert ox.tolist() == [-20, 0, 20] * 3 and oy.tolist() == [-20] * 3 + [0] * 3 + [20] * 3
    with pytest.raises(ValueError, match="odd"):
        ForecastConfig(patch_cells=10)


def test_vectors_into_the_target_frame() -> None:
    # heading 90 deg (target due north): an east wind (1, 0) blows to the drone's right: (0, -1)
    u, v = to_target_frame(np.array([[1.0]]), np.array([[0.0]]), np.array([math.pi / 2]))
    assert np.allclose([u[0, 0], v[0, 0]], [0.0, -1.0])


def test_occupancy_marks_footprints_and_the_outside_of_the_district() -> None:
    rects = np.array([[[100.0, 100.0, 150.0, 160.0]]])           # one building, env 0
    valid = np.array([[True]])
    px = np.array([[120.0, 99.0, 200.0, -1.0, 400.0]])
    py = np.array([[130.0, 130.0, 130.0, 50.0, 50.0]])
    assert occupancy(px, py, rects, valid, np.array([300.0])).tolist() == [[1.0, 0.0, 0.0, 1.0, 1.0]]
    assert occupancy(px, py, rects, ~valid, np.array([300.0])).tolist() == [[0.0, 0.0, 0.0, 1.0, 1.0]]


def test_a_uniform_forecast_reads_the_report_in_the_target_frame() -> None:
    env = _env(ForecastConfig(enabled=True, route=False))
    try:
        obs = env.get_observations()
        core = env.core
        assert core is not None and core.forecast is not None
        block = obs[FORECAST_KEY].numpy()
        assert block.shape == (4, 382)
        p2 = 121
        for i in range(4):
            rep = core.forecast.reports[i]
            assert rep is not None
            d = core.target[i, :2] - core.pos[i, :2]
            rel = math.radians(rep.angle_deg) - math.atan2(d[1], d[0])
            u, v = rep.speed_ms * math.cos(rel) / TOP, rep.speed_ms * math.sin(rel) / TOP
            assert np.allclose(block[i, :p2], u, atol=1e-5) and np.allclose(block[i, p2:2 * p2], v, atol=1e-5)
            assert np.allclose(block[i, -3:], [rep.speed_ms / TOP, math.cos(rel), math.sin(rel)], atol=1e-5)
            assert np.all(block[i, 3 * p2:3 * p2 + 16] == 0.0)     # no felt wind before the first step
    finally:
        env.close()


def test_the_forecast_read_is_not_the_field_flown() -> None:
    env = _env(ForecastConfig(enabled=True, error_deg=10.0, error_pct=15.0))
    try:
        core = env.core
        assert core is not None and core.forecast is not None
        for i in range(4):
            flown, rep = core.winds[i], core.forecast.reports[i]
            assert flown is not None and rep is not None and flown.speed_ms > 0
            assert rep != flown
            off = (rep.angle_deg - flown.angle_deg + 180.0) % 360.0 - 180.0
            assert abs(abs(off) - 10.0) < 1e-9 and abs(rep.speed_ms / flown.speed_ms - 1.0) == pytest.approx(0.15)
            f_fly, f_read = core.fields[i], core.forecast.fields[i]
            assert f_fly is not None and f_read is not None and not np.allclose(f_fly.ux[0, 0], f_read.ux[0, 0])
    finally:
        env.close()


def test_the_felt_wind_history_is_newest_first() -> None:
    env = _env(ForecastConfig(enabled=True, history_steps=3))
    try:
        core = env.core
        assert core is not None and core.forecast is not None
        env.step(torch.zeros(4, 3))
        first = core.drift[:, :2].copy()
        env.step(torch.zeros(4, 3))
        h = core.forecast.history
        alive = core.steps == 2                 # envs whose episode did not restart
        assert np.allclose(h[alive, 0], core.drift[alive, :2]) and np.allclose(h[alive, 1], first[alive])
        assert np.all(h[alive, 2] == 0.0)
    finally:
        env.close()


def test_the_paper_observation_is_unchanged_beside_a_forecast_env() -> None:
    """The report's errors come from their own seeded stream: the same seed flies the same episodes."""
    a, b = _env(None), _env(ForecastConfig(enabled=True))
    try:
        assert FORECAST_KEY not in a.get_observations().keys()
        act = torch.tensor([[0.5, 0.2, 0.0]] * 4)
        for _ in range(5):
            oa, ra, _, _ = a.step(act)
            ob, rb, _, _ = b.step(act)
            assert torch.equal(oa["policy"], ob["policy"]) and torch.equal(ra, rb)
    finally:
        a.close()
        b.close()


def test_misconfigurations_are_refused() -> None:
    with pytest.raises(ValueError, match="workers=1"):
        SimConfig(workers=2, forecast=ForecastConfig(enabled=True))
    with pytest.raises(ValueError, match="forecaster="):
        DistrictVecEnv(SimConfig(num_envs=2, forecast=ForecastConfig(enabled=True)))
    cfg = SimConfig(forecast=ForecastConfig(enabled=True, error_deg=5.0))
    assert SimConfig.from_dict(dataclasses.asdict(cfg)) == cfg
