"""Flight dynamics in PyBullet: still-air top speed, tailwind, headwind push-back, geofence, collisions."""

import numpy as np
import pytest

from protocol.layout import WindCondition
from protocol.schemas import WindField
from sim_server.config import SimConfig, TaskConfig
from sim_server.core import DistrictCore


def _core(layout_file: str) -> DistrictCore:
    cfg = SimConfig(num_envs=1, layout_file=layout_file, wind_source="none", task=TaskConfig(wind_mode="none"))
    core = DistrictCore(cfg)
    core.reset([0])
    return core


def _fly_east(core: DistrictCore, field: WindField | None, seconds: float = 20.0) -> np.ndarray:
    core.place([0], [[400.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]], field=field)
    vel = []
    for _ in range(int(seconds * core.cfg.control_hz)):
        core.step(np.array([[1.0, 0.0, 0.0]]))
        vel.append(core.vel[0].copy())
    return np.array(vel)


def test_still_air_top_speed(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        v = _fly_east(core, None, 15.0)
        top = v[-10:, 0].mean()
        assert top == pytest.approx(13.4, rel=0.05)
        assert abs(v[-1, 1]) < 0.05 and abs(v[-1, 2]) < 0.2
        # the physics moved it (no teleport): it first has to accelerate
        assert v[0, 0] < 0.5 * top
    finally:
        core.close()


def test_tailwind_raises_ground_speed(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        v = _fly_east(core, WindField.uniform(WindCondition(0.0, 5.0)), 12.0)
        assert v[-10:, 0].mean() == pytest.approx(13.4 + 5.0, rel=0.05)
    finally:
        core.close()


def test_headwind_stronger_than_top_speed_pushes_back(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        x0 = 400.0
        v = _fly_east(core, WindField.uniform(WindCondition(180.0, 18.0)), 6.0)
        assert v[-10:, 0].mean() < -3.0          # ground velocity against the command
        assert core.pos[0, 0] < x0
        # a headwind below top speed only slows it down
        v = _fly_east(core, WindField.uniform(WindCondition(180.0, 8.0)), 12.0)
        assert v[-10:, 0].mean() == pytest.approx(13.4 - 8.0, rel=0.08)
    finally:
        core.close()


def test_drift_observation_equals_wind_in_steady_flight(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        _fly_east(core, WindField.uniform(WindCondition(90.0, 6.0)), 12.0)   # crosswind from the south
        obs = core.observe()[0]
        np.testing.assert_allclose(obs[81:84] * 13.4, [0.0, 6.0, 0.0], atol=0.3)
    finally:
        core.close()


def test_ceiling_geofence(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        core.place([0], [[400.0, 450.0, 50.0]], target_m=[[900.0, 450.0, 30.0]], field=None)
        for _ in range(60):
            core.step(np.array([[0.0, 0.0, 1.0]]))
        assert 58.0 < core.pos[0, 2] <= 61.0 + 0.2
    finally:
        core.close()


def test_collision_with_building_ends_episode(hand_layout_file):
    core = _core(hand_layout_file)
    try:
        core.place([0], [[100.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]], field=None)
        hit = False
        for _ in range(40):
            _, term, _, info = core.step(np.array([[1.0, 0.0, 0.0]]))
            if term[0]:
                hit = bool(info["collided"][0])
                break
        assert hit, "the drone flying east into building A must collide"
        assert 145.0 < core.pos[0, 0] < 151.0
    finally:
        core.close()


def test_numpy_prediction_matches_pybullet(empty_layout_file):
    """The per-substep velocity/position prediction equals what PyBullet integrates (read back per action)."""
    core = _core(empty_layout_file)
    try:
        core.place([0], [[400.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]],
                   field=WindField.uniform(WindCondition(45.0, 9.0)))
        w = core.world
        for _ in range(5):
            pred_v = None
            a = np.array([[0.3, -1.0, 0.5]])
            v_des = core.fm.desired(np.clip(a, -1, 1) / np.array([[1.044, 1.044, 1.0]]), core.pos)
            for _ in range(core.cfg.substeps):
                wx, wy = core.grid.sample(w.pos_w_m[:, 0] - w.offsets_m[:, 0], w.pos_w_m[:, 1] - w.offsets_m[:, 1])
                w.substep(core.fm.force(v_des, w.vel_w_ms, np.stack([wx, wy], 1)))
            pred_p, pred_v = w.pos_w_m.copy(), w.vel_w_ms.copy()
            true_p, true_v = w.read_state()
            np.testing.assert_allclose(pred_v, true_v, atol=1e-9)
            np.testing.assert_allclose(pred_p, true_p, atol=1e-9)
            core.pos = true_p - w.offsets_m
    finally:
        core.close()


def test_fast_drone_cannot_tunnel_through_a_wall(hand_layout_file):
    """33 m/s ground speed (tailwind 20 m/s) into building A: a collision, never a pass through."""
    core = _core(hand_layout_file)
    try:
        core.place([0], [[60.0, 450.0, 30.0]], vel_ms=[[33.0, 0.0, 0.0]], target_m=[[900.0, 450.0, 30.0]],
                   field=WindField.uniform(WindCondition(0.0, 20.0)))
        for _ in range(20):
            _, term, _, info = core.step(np.array([[1.0, 0.0, 0.0]]))
            if term[0]:
                break
        assert info["collided"][0]
        assert core.pos[0, 0] < 200.0
    finally:
        core.close()
