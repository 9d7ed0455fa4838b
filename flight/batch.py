"""A batch of scenarios as one vectorised env: env ``j`` flies scenario ``j // E`` (``E`` episodes each).

The layouts reach the simulator as ``Layout`` objects (``DistrictVecEnv(cfg, layouts=...)``), the flown fields
through ``sim_server.wind.PerEnvFieldWind``; scenarios with end points are placed there (``DistrictVecEnv.place``),
the others keep the end points the simulator draws from ``seed`` and the batch's layouts, so the same scenarios
flown in two fields or by two pilots get identical start/target pairs, episode for episode. Every env flies ONE
counted episode (quota 1). A batch is all windy or all still air (a still-air batch flies no field).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from flight.scenario import Scenario
from protocol.layout import WindCondition
from protocol.schemas import WindField
from sim_server.config import SimConfig, TaskConfig
from sim_server.forecast import ForecastConfig
from sim_server.tasks import task


def scenario_env(scenarios: list[Scenario], episodes_each: int, seed: int, *, perception: str = "oracle",
                 max_episode_s: float | None = None, task_cfg: TaskConfig | None = None,
                 forecast: ForecastConfig | None = None) -> Any:
    """The ``DistrictVecEnv`` of ``len(scenarios) * episodes_each`` envs flying ``scenarios`` (see the module
    docstring); ``task_cfg`` defaults to the registry's ``cfd_validation`` task (``eval/none`` in still air).
    ``forecast`` (enabled): the envs give the forecast observation, each scenario's ``plan_field`` as its
    forecast (the field of its weather report, never the flown one: ``sim_server.forecast.ScenarioForecaster``)."""
    from sim_server.forecast import ScenarioForecaster
    from sim_server.vec_env import DistrictVecEnv
    from sim_server.wind import PerEnvFieldWind

    if not scenarios or episodes_each < 1:
        raise ValueError(f"scenario_env: need at least one scenario and one episode each, got {len(scenarios)} "
                         f"scenarios x {episodes_each}")
    windy = {s.windy for s in scenarios}
    if len(windy) != 1:
        raise ValueError("scenario_env: a batch is all windy or all still air; split the scenarios by Scenario.windy")
    placed = {s.start_w_m is not None for s in scenarios}
    if len(placed) != 1:
        raise ValueError("scenario_env: give every scenario of a batch its start and target, or none of them")
    e = int(episodes_each)
    is_windy = windy.pop()
    if is_windy:
        fields: list[WindField] = [s.field for s in scenarios for _ in range(e)]   # type: ignore[misc]
    else:
        fields = [WindField.uniform(WindCondition(0.0, 0.0))]
    tcfg = task_cfg or task("cfd_validation" if is_windy else "eval/none")
    if max_episode_s is not None:
        tcfg = dataclasses.replace(tcfg, max_episode_s=float(max_episode_s))
    n = len(scenarios) * e
    forecaster = None
    if forecast is not None and forecast.enabled:
        if is_windy and any(s.plan_field is None or s.inlet is None for s in scenarios):
            raise ValueError("scenario_env: a forecast-reading pilot needs every windy scenario's forecast "
                             "(Scenario.plan_field: the field of its weather report)")
        forecast = dataclasses.replace(forecast, error_deg=0.0, error_pct=0.0)   # the report: the forecast's own
        forecaster = ScenarioForecaster([(s.layout, s.inlet, s.plan_field) for s in scenarios  # type: ignore[misc]
                                         if s.plan_field is not None and s.inlet is not None])
    cfg = SimConfig(num_envs=n, seed=seed, wind_source="none", task=tcfg, forecast=forecast or ForecastConfig(),
                    perception=dataclasses.replace(SimConfig().perception, mode=perception))
    env = DistrictVecEnv(cfg, wind=PerEnvFieldWind(fields), layouts=[s.layout for s in scenarios for _ in range(e)],
                         forecaster=forecaster)
    if placed.pop():
        try:
            env.place(np.arange(n), np.stack([s.start_w_m for s in scenarios for _ in range(e)]),  # type: ignore[misc]
                      np.stack([s.target_w_m for s in scenarios for _ in range(e)]))             # type: ignore[misc]
        except BaseException:
            env.close()
            raise
    return env
