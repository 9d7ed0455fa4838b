"""Fly a pilot (``trainer.pilots.PilotSpec``): through fixed scenarios (``fly_scenarios``: a benchmark's cases,
the planner's replay of an evaluation) or through the episodes an env draws itself (``fly_drawn``: an evaluation
over random districts). Both build the pilot with ``make_pilot`` and fly the one loop,
:func:`flight.loop.fly_episodes`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flight.batch import scenario_env
from flight.loop import Progress, fly_episodes
from flight.scenario import Scenario
from trainer.config import ShieldConfig, TrainConfig
from trainer.pilots import PilotSpec, make_pilot, trained_forecast, trained_perception


@dataclass
class FlightResult:
    """Per-episode records (env order), the start/target of every env ((N, 3) m) and the recorded paths."""

    records: list[dict[str, Any]]
    starts_m: np.ndarray
    targets_m: np.ndarray
    trajectories: list[dict[str, Any]]


def fly_scenarios(spec: PilotSpec, scenarios: list[Scenario], episodes_each: int, seed: int, *,
                  max_episode_s: float | None = None, plot_envs: set[int] | None = None, desc: str = "fly",
                  progress: Progress | None = None) -> FlightResult:
    """Fly ``spec`` ``episodes_each`` times through each scenario in one batch (``flight.batch``); env ``j`` flies
    scenario ``j // episodes_each``. A policy sees what it was trained with (oracle boxes, or the front camera's);
    the planner needs none. The planner (and the hybrid's) plans in the scenarios' ``plan_field`` when they have
    one (all or none of them), else in the flown field. Deterministic actions, no retries."""
    import torch
    from tqdm import tqdm

    with_plan = {s.plan_field is not None for s in scenarios}
    if len(with_plan) > 1:
        raise ValueError("fly_scenarios: give every scenario a plan_field or none of them")
    forecast = trained_forecast(spec.checkpoint) if spec.kind != "expert" else None
    reads_forecast = forecast is not None and forecast.enabled
    if spec.kind == "policy" and True in with_plan and not reads_forecast:
        raise ValueError("fly_scenarios: plan fields are for the planner, the hybrid and a forecast-reading policy; "
                         "this policy reads none")
    if spec.kind == "hybrid" and reads_forecast:
        raise ValueError("fly_scenarios: a forecast-reading policy flies alone (its plan fields are its forecast)")
    e = int(episodes_each)
    n = len(scenarios) * e
    torch.manual_seed(seed)
    perception = trained_perception(spec.checkpoint) if spec.kind != "expert" else "oracle"
    env = scenario_env(scenarios, e, seed, perception=perception, max_episode_s=max_episode_s, forecast=forecast)
    try:
        st = env.privileged()
        starts, targets = st.start_w_m.copy(), st.target_w_m.copy()
        plan = None
        if True in with_plan and not reads_forecast:
            plan = [(s.plan_field.ux, s.plan_field.uy) for s in scenarios for _ in range(e)]  # type: ignore[union-attr]
        pilot, env, _, _ = make_pilot(spec, env, plan_fields=plan)
        bar = progress if progress is not None else tqdm(total=n, desc=desc, unit="ep", leave=False,
                                                        dynamic_ncols=True)
        try:
            recs, trajs = fly_episodes(pilot, env, n, bar, max_steps=3 * int(env.max_episode_length) + 10,
                                       plot_envs=plot_envs or set())
        finally:
            if progress is None:
                bar.close()       # type: ignore[union-attr]
    finally:
        env.close()
    recs.sort(key=lambda r: r["env"])
    return FlightResult(recs, starts, targets, trajs)


def fly_drawn(spec: PilotSpec, sim_cfg: Any, wind: Any, n_episodes: int, progress: Progress, *, plot_budget: int = 0,
              stochastic: bool = False, keep_scenarios: bool = False, forecaster: Any = None
              ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], TrainConfig | None, ShieldConfig]:
    """Fly ``spec`` through ``n_episodes`` that the env of ``sim_cfg`` (a ``SimConfig``) draws itself in ``wind``
    (a ``sim_server.wind.WindSource`` or None); returns (records, trajectories, the checkpoint's config, the
    filter's config). ``forecaster``: the forecast observation's source when ``sim_cfg.forecast`` is on."""
    from sim_server.vec_env import DistrictVecEnv

    env: Any = DistrictVecEnv(sim_cfg, wind=wind, forecaster=forecaster)
    try:
        pilot, env, cfg, shield = make_pilot(spec, env)
        recs, trajs = fly_episodes(pilot, env, n_episodes, progress, plot_budget=plot_budget,
                                   max_steps=(n_episodes // env.num_envs + 2) * int(env.max_episode_length) + 10,
                                   stochastic=stochastic, keep_scenarios=keep_scenarios)
    finally:
        env.close()
    return recs, trajs, cfg, shield
