"""The forecast observation's route block (sim_server/forecast_route.py), against hand-computed cost-to-go."""

from __future__ import annotations

import numpy as np

from sim_server.forecast_route import ROUTE_CLIP, RouteGuide
from sim_server.route import RouteConfig, ground_speed

TOP = 10.0
RADIUS = 100.0


def _guide(rects: list[list[float]], ux: np.ndarray | None = None, uy: np.ndarray | None = None) -> RouteGuide:
    g = RouteGuide(1, RouteConfig(cell_m=4.0), TOP, 5.0)
    g.set_scene(0, np.array(rects, float).reshape(-1, 4), 400.0, ux, uy)
    return g


def _observe(g: RouteGuide, px: list[float], py: list[float], pos: tuple[float, float], target: tuple[float, float],
             heading: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    rel, direction, _ = g.observe(np.array([px]), np.array([py]), np.array([[*pos, 30.0]]),
                                  np.array([[*target, 30.0]]), np.array([400.0]), np.array([heading]), RADIUS,
                                  np.zeros((1, 2)), np.array([[[-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3]]]),
                                  np.array([[True]]))
    return rel, direction


def test_open_ground_in_still_air_is_distance_over_top_speed() -> None:
    """No building, no wind, far from the edges: along a grid row the cost-to-go falls by metres / top speed, so a
    point 40 m ahead reads -40 / RADIUS and 40 m behind +40 / RADIUS; the look-ahead points at the target."""
    g = _guide([])
    rel, direction = _observe(g, [242.0, 162.0, 202.0], [202.0, 202.0, 202.0], (202.0, 202.0), (362.0, 202.0))
    assert np.allclose(rel[0], [-0.4, 0.4, 0.0], atol=1e-5)
    assert np.allclose(direction[0], [1.0, 0.0], atol=1e-6)


def test_outside_the_district_reads_the_clip_and_a_building_reads_as_a_hill() -> None:
    g = _guide([[250.0, 150.0, 300.0, 250.0]])            # a wall between the drone and the target
    rel, direction = _observe(g, [-10.0, 275.0, 240.0], [202.0, 202.0, 202.0], (202.0, 202.0), (362.0, 202.0))
    assert rel[0, 0] == ROUTE_CLIP
    assert rel[0, 1] > rel[0, 2]                          # inside the building costs more than just before it
    assert abs(direction[0, 1]) > 0.3                     # the plan goes round the wall, not into it


def test_the_plan_is_wind_aware_and_follows_the_forecast_given() -> None:
    """A tail wind along the row lowers the cost per metre to 1 / (top + wind): 40 m ahead reads -40/(10+5)/(R/10)."""
    ux, uy = np.full((32, 32), 5.0, np.float32), np.zeros((32, 32), np.float32)
    g = _guide([], ux, uy)
    rel, _ = _observe(g, [242.0], [202.0], (202.0, 202.0), (362.0, 202.0))
    v = float(ground_speed(1.0, 0.0, np.array(5.0), np.array(0.0), TOP))
    assert v == 15.0
    assert np.allclose(rel[0], [-40.0 / v / (RADIUS / TOP)], atol=1e-5)


def test_a_new_target_replans() -> None:
    g = _guide([])
    _, d1 = _observe(g, [202.0], [202.0], (202.0, 202.0), (362.0, 202.0))
    _, d2 = _observe(g, [202.0], [202.0], (202.0, 202.0), (202.0, 362.0))
    assert np.allclose(d1[0], [1.0, 0.0], atol=1e-6) and np.allclose(d2[0], [0.0, 1.0], atol=1e-6)


def test_the_plans_command_is_the_map_planners_action_in_still_air() -> None:
    """With no wind to correct for, the route block's command is exactly the planning pilot's action (one route
    definition, sim_server/route.py), for drones spawned clear of the walls."""
    import torch

    from flight.batch import scenario_env
    from flight.scenario import Scenario
    from protocol.layout import random_layout
    from sim_server.forecast import ForecastConfig
    from trainer.expert import ExpertConfig, PlanningExpert

    env = scenario_env([Scenario(random_layout(21), field=None, plan_field=None)], 6, seed=2,
                       forecast=ForecastConfig(enabled=True))
    try:
        expert = PlanningExpert(env, ExpertConfig())
        for _ in range(3):
            block = env.get_observations()["forecast"].numpy()
            a = expert.actions()
            assert np.allclose(block[:, -3:], a, atol=1e-5)
            env.step(torch.as_tensor(a))
    finally:
        env.close()
