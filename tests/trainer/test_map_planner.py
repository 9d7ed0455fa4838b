"""The map-informed planner (trainer/expert.py): plans in a given field, corrects for a chosen local wind."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sim_server.tasks import eval_task
from trainer.envs import make_env, make_sim_config
from trainer.expert import ExpertConfig, PlanningExpert


@pytest.fixture
def env():  # type: ignore[no-untyped-def]
    cfg = make_sim_config(2, 3, eval_task("none"), "none",
                          layout_seed0=10 ** 9, n_layouts=2)
    e = make_env(cfg)
    yield e
    e.close()


def _fields(n: int, g: int = 4) -> list[tuple[np.ndarray, np.ndarray]]:
    """ux = 1 m/s per cell index along x (column), uy = 2 m/s everywhere: ux(ix) = ix."""
    ux = np.tile(np.arange(g, dtype=np.float32), (g, 1))
    return [(ux.copy(), np.full((g, g), 2.0, np.float32)) for _ in range(n)]


def test_local_wind_from_the_plan_field_is_bilinear(env) -> None:  # type: ignore[no-untyped-def]
    """A 4 x 4 field over the district side L: cell centres at (i + 0.5) L / 4. At x = L / 2 (between the
    centres of columns 1 and 2) ux = 1.5; at x = 0 (clamped to the first centre) ux = 0; uy = 2 everywhere."""
    ex = PlanningExpert(env, ExpertConfig(), plan_fields=_fields(2), local_wind="plan")
    size = env.privileged().district_size_m
    pos = np.array([[size[0] / 2, size[0] / 3, 30.0], [0.0, 0.0, 30.0]])
    wx, wy = ex._local_wind(pos, size)
    np.testing.assert_allclose(wx, [1.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(wy, [2.0, 2.0], atol=1e-6)


def test_the_plan_replaces_the_flown_field_and_actions_run(env) -> None:  # type: ignore[no-untyped-def]
    ex = PlanningExpert(env, ExpertConfig(), plan_fields=_fields(2), local_wind="drift")
    with pytest.raises(RuntimeError, match="drift_ms"):
        ex.actions()
    ex.drift_ms = np.zeros((2, 2))
    a = ex.actions()
    assert a.shape == (2, 3) and np.all(np.abs(a) <= 1.0)
    assert ex._scenes[0].wind_ux_ms is not None and ex._scenes[0].wind_ux_ms.shape == (4, 4)   # still air flown
    env.step(torch.as_tensor(a))


def test_bad_map_planner_settings_are_refused(env) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="local_wind"):
        PlanningExpert(env, ExpertConfig(), local_wind="plan")          # no plan fields
    with pytest.raises(ValueError, match="local_wind"):
        PlanningExpert(env, ExpertConfig(), local_wind="sensor")
    with pytest.raises(ValueError, match="one plan field per env"):
        PlanningExpert(env, ExpertConfig(), plan_fields=_fields(1))
