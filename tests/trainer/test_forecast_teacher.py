"""The forecast-planning teacher (ImitationConfig.teacher "forecast", PlanningExpert(plan_forecast=True)).

Hand-checked identity: planning in the episode's forecast and correcting for the forecast's own wind at the drone
IS the map planner whose command the route block carries, so those actions equal the block's last 3 values in wind
(the plumbing of Scene.forecast_* through the env); with the true local wind the labels move by the wind only."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from protocol.schemas import WindField
from sim_server.config import SimConfig, TaskConfig
from sim_server.forecast import FORECAST_KEY, ForecastConfig
from sim_server.vec_env import DistrictVecEnv
from trainer.config import ImitationConfig, TrainConfig
from trainer.expert import ExpertConfig, PlanningExpert


def _uniform(layout, wind):
    return WindField.uniform(wind, n=32, district_size_m=layout.district_size_m)


def _env(forecast: bool = True, n: int = 4) -> DistrictVecEnv:
    cfg = SimConfig(num_envs=n, seed=5, wind_source="uniform", task=TaskConfig(wind_mode="random"),
                    forecast=ForecastConfig(enabled=forecast, error_deg=10.0, error_pct=15.0))
    return DistrictVecEnv(cfg, forecaster=_uniform if forecast else None)


def test_scenes_carry_the_forecast_read_not_the_field_flown() -> None:
    env = _env()
    try:
        core = env.core
        assert core is not None and core.forecast is not None
        for i, sc in enumerate(env.scenes(np.arange(4))):
            assert sc.forecast_ux_ms is not None and sc.wind_ux_ms is not None
            np.testing.assert_array_equal(sc.forecast_ux_ms, core.forecast.grid.ux[i])
            assert not np.allclose(sc.forecast_ux_ms, sc.wind_ux_ms)
    finally:
        env.close()


def test_planning_in_the_forecast_with_its_own_wind_is_the_route_blocks_command() -> None:
    env = _env()
    try:
        same = PlanningExpert(env, ExpertConfig(), local_wind="plan", plan_forecast=True)
        teacher = PlanningExpert(env, ExpertConfig(), local_wind="truth", plan_forecast=True)
        for _ in range(4):
            block = env.get_observations()[FORECAST_KEY].numpy()
            a, t = same.actions(), teacher.actions()
            np.testing.assert_allclose(a, block[:, -3:], atol=1e-4)
            assert np.abs(t[:, :2] - a[:, :2]).max() > 1e-3        # the true wind at the drone is not the forecast's
            np.testing.assert_allclose(t[:, 2], a[:, 2], atol=1e-6)  # the climb does not depend on the wind
            env.step(torch.as_tensor(t))
    finally:
        env.close()


def test_refused_without_a_forecast() -> None:
    env = _env(forecast=False, n=2)
    try:
        with pytest.raises(ValueError, match="gives no forecast"):
            PlanningExpert(env, ExpertConfig(), plan_forecast=True).actions()
        with pytest.raises(ValueError, match="not both"):
            PlanningExpert(env, ExpertConfig(), plan_fields=[(np.zeros((4, 4)), np.zeros((4, 4)))] * 2,
                           plan_forecast=True)
    finally:
        env.close()
    with pytest.raises(ValueError, match="needs the forecast observation"):
        TrainConfig(imitation=ImitationConfig(teacher="forecast"))
    with pytest.raises(ValueError, match="teacher must be one of"):
        ImitationConfig(teacher="oracle")
