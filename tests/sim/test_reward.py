"""Reward terms (Eq. 4-11) against hand-computed values, and in flight: target, collision, stuck, wind bonus."""

import numpy as np
import pytest

from protocol.layout import WindCondition
from protocol.schemas import WindField
from sim_server.config import RewardConfig, SimConfig, TaskConfig
from sim_server.core import DistrictCore
from sim_server.reward import reward_terms

DEFAULT_REWARD = RewardConfig()


def _terms(cfg=DEFAULT_REWARD, **kw):
    n = 1
    base = dict(dis_prev=np.array([500.0]), dis_now=np.array([497.0]), dis0=np.array([800.0]),
                reached=np.zeros(n, bool), crashed=np.zeros(n, bool), timeout=np.zeros(n, bool),
                in_strong=np.zeros(n, bool), dis_wind_m=np.zeros(n), stuck_on=np.ones(n, bool),
                wind_bonus_ok=np.zeros(n, bool))
    base.update(kw)
    return reward_terms(cfg, **base)


def test_distance_and_time_terms():
    t = _terms()
    assert t["distance"][0] == pytest.approx(3.0 / 800.0 * 100.0)       # approaching is positive
    assert t["time"][0] == pytest.approx(-0.001)
    t = _terms(dis_prev=np.array([497.0]), dis_now=np.array([500.0]))
    assert t["distance"][0] == pytest.approx(-0.375)
    assert sum(v[0] for k, v in t.items() if k not in ("distance", "time")) == 0.0


def test_event_terms():
    t = _terms(reached=np.array([True]), wind_bonus_ok=np.array([True]))
    assert (t["target"][0], t["wind"][0]) == (10.0, 10.0)
    assert _terms(reached=np.array([True]))["wind"][0] == 0.0               # nothing to avoid -> no bonus
    assert _terms(crashed=np.array([True]))["collision"][0] == -10.0
    assert _terms(timeout=np.array([True]))["timeout"][0] == -10.0


def test_stuck_term_eq9():
    t = _terms(in_strong=np.array([True]), dis_wind_m=np.array([10.0]))
    assert t["stuck"][0] == pytest.approx(-0.1 * 10.0 / 20.0)
    t = _terms(in_strong=np.array([True]), dis_wind_m=np.array([55.0]))
    assert t["stuck"][0] == pytest.approx(-0.1)                               # capped at 20 m
    assert _terms(in_strong=np.array([True]), dis_wind_m=np.array([10.0]),
                  stuck_on=np.array([False]))["stuck"][0] == 0.0


def test_weights_and_scale():
    cfg = RewardConfig(w_distance=2.0, w_time=0.0, scale=0.5)
    t = _terms(cfg)
    assert t["distance"][0] == pytest.approx(0.5 * 2.0 * 0.375)
    assert t["time"][0] == 0.0


def _core(layout_file, **task_kw):
    task = TaskConfig(wind_mode="none", **task_kw)
    core = DistrictCore(SimConfig(num_envs=1, layout_file=layout_file, wind_source="none", task=task))
    core.reset([0])
    return core


def test_reaching_the_target_in_flight(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        core.place([0], [[100.0, 450.0, 30.0]], target_m=[[160.0, 450.0, 30.0]], field=None)
        total = 0.0
        for _ in range(50):
            rew, term, _, info = core.step(np.array([[1.0, 0.0, 0.0]]))
            total += rew[0]
            if term[0]:
                break
        assert info["reached"][0]
        assert core.ep_terms["target"][0] == 10.0
        # Eq. 5 telescopes: 100 * (dis_0 - dis_T) / dis_0
        d_t = np.linalg.norm(core.target[0] - core.pos[0])
        assert core.ep_terms["distance"][0] == pytest.approx(100.0 * (60.0 - d_t) / 60.0, rel=1e-9)
        assert total == pytest.approx(sum(v[0] for v in core.ep_terms.values()))
    finally:
        core.close()


def test_stuck_penalty_in_strong_headwind_and_wind_memory(empty_layout_file):
    core = _core(empty_layout_file, stuck_penalty=True)
    try:
        field = WindField.uniform(WindCondition(180.0, 16.0))                 # strong (>= 10.05 m/s) everywhere
        core.place([0], [[400.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]], field=field)
        core.stuck_on[0] = True
        rews = []
        for _ in range(10):
            _, _, _, info = core.step(np.array([[1.0, 0.0, 0.0]]))
            rews.append(info["r_stuck"][0])
        assert info["in_strong"][0]
        assert rews[-1] < rews[0] <= 0.0 and rews[-1] >= -0.1
        # dis_wind = path flown in the zone: Eq. 9 by hand
        assert rews[-1] == pytest.approx(-0.1 * min(core.dis_wind[0], 20.0) / 20.0)
        obs = core.observe()[0]
        np.testing.assert_allclose(obs[84:87], 0.0, atol=1e-6)           # the drone is in the zone now
        assert core.has_strong[0]
    finally:
        core.close()


def test_leaving_the_district_is_a_crash(empty_layout_file):
    core = _core(empty_layout_file)
    try:
        core.place([0], [[5.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]], field=None)
        for _ in range(20):
            _, term, _, info = core.step(np.array([[-1.0, 0.0, 0.0]]))
            if term[0]:
                break
        assert info["out_of_bounds"][0] and not info["collided"][0]
        assert core.ep_terms["collision"][0] == -10.0
    finally:
        core.close()
