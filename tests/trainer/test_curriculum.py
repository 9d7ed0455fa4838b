"""Curriculum advance logic and LR schedule, against hand-computed values; config JSON round trip."""

from __future__ import annotations

import json
import math

import pytest

from trainer.config import CurriculumConfig, PPOConfig, TrainConfig, quick_config
from trainer.curriculum import Curriculum, learning_rate_for, task_for_phase


def _cfg(**kw) -> CurriculumConfig:
    base = dict(advance_success=(0.8, 0.7, 0.6), window_episodes=10, min_iterations_per_phase=2)
    base.update(kw)
    return CurriculumConfig(**base)


def test_advance_needs_window_min_iterations_and_threshold() -> None:
    c = Curriculum(_cfg())
    assert not c.end_iteration(0, 9, 9)          # 9/9 but the window (10) is not full yet
    assert c.phase == 1
    assert not c.end_iteration(1, 2, 5)          # seq 1x11 0x3 -> last 10 = 7 ones: 0.7 < 0.8
    assert c.success_rate == pytest.approx(0.7)
    assert not c.end_iteration(2, 4, 4)          # last 10 = 1,1,1,0,0,0,1,1,1,1 -> 0.7
    assert c.success_rate == pytest.approx(0.7)
    assert not c.end_iteration(3, 1, 1)          # 1,1,0,0,0,1,1,1,1,1 -> 0.7
    assert not c.end_iteration(4, 2, 2)          # 0,0,0,1x7 -> 0.7
    assert c.end_iteration(5, 1, 1)              # 0,0,1x8 -> 0.8 >= 0.8: advance
    assert c.phase == 2
    assert c.history[0]["iteration"] == 5 and c.history[0]["episodes_in_phase"] == 22


def test_advance_exact_threshold_and_reset() -> None:
    c = Curriculum(_cfg())
    assert not c.end_iteration(0, 8, 10)   # 0.8 >= 0.8 but only 1 iteration in phase (< 2)
    assert c.end_iteration(1, 8, 10)       # window = last 10 = 8/10 = 0.8 -> advance to 2
    assert c.phase == 2 and c.iterations_in_phase == 0 and len(c.window) == 0
    assert c.history[-1] == {"iteration": 1, "from_phase": 1, "to_phase": 2, "success_rate": 0.8,
                             "threshold": 0.8, "episodes_in_phase": 20}
    assert not c.end_iteration(2, 6, 10)   # phase 2 needs 0.7; 1 iteration only
    assert not c.end_iteration(3, 6, 10)   # 0.6 < 0.7
    assert c.end_iteration(4, 10, 10)      # last 10 = 10/10
    assert c.phase == 3
    c.end_iteration(5, 6, 10)
    assert c.end_iteration(6, 6, 10)       # 0.6 >= 0.6 -> phase 4
    assert c.phase == 4
    for it in range(7, 20):
        assert not c.end_iteration(it, 10, 10)   # phase 4 is the last
    assert c.phase == 4


def test_state_round_trip() -> None:
    c = Curriculum(_cfg())
    c.end_iteration(0, 3, 7)
    c.end_iteration(1, 5, 10)
    assert c.phase == 1
    d = json.loads(json.dumps(c.state_dict()))
    c2 = Curriculum(_cfg())
    c2.load_state_dict(d)
    assert c2.state_dict() == c.state_dict()
    assert c2.success_rate == c.success_rate


def test_tasks_per_phase() -> None:
    cfg = _cfg()
    assert task_for_phase(1, 0, cfg).wind_mode == "none"
    t2 = task_for_phase(2, 3, cfg)
    assert (t2.wind_mode, t2.retry_on_timeout, t2.stuck_penalty) == ("random", False, False)
    t3 = task_for_phase(3, 0, cfg)
    assert (t3.wind_mode, t3.retry_on_timeout, t3.stuck_penalty) == ("headwind", True, True)
    modes = [task_for_phase(4, i, cfg).wind_mode for i in range(5)]
    assert sorted(modes) == ["headwind", "headwind", "none", "random", "random"]
    assert t2.speed_range_ms == (1.3, 20.0)
    with pytest.raises(ValueError):
        task_for_phase(5, 0, cfg)


def test_phase4_cosine_lr() -> None:
    cfg = _cfg(lr_max=1e-3, lr_min=1e-4, lr_cycle_iterations=10)
    assert learning_rate_for(1, 5, cfg) == 1e-3
    assert learning_rate_for(4, 0, cfg) == pytest.approx(1e-3)
    assert learning_rate_for(4, 5, cfg) == pytest.approx(1e-4 + 0.5 * 9e-4 * (1 + math.cos(math.pi / 2)))
    assert learning_rate_for(4, 5, cfg) == pytest.approx(5.5e-4)
    assert learning_rate_for(4, 10, cfg) == pytest.approx(1e-3)   # warm restart


def test_config_json_round_trip() -> None:
    for cfg in (TrainConfig(), quick_config()):
        d = json.loads(json.dumps(cfg.to_json_dict()))
        assert TrainConfig.from_json_dict(d) == cfg
    rsl = TrainConfig().to_rsl()
    assert rsl["actor"]["class_name"] == "trainer.model:PaperLSTMPolicy"
    assert rsl["algorithm"]["schedule"] == "fixed"
    assert "distribution_cfg" not in rsl["critic"]


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="num_mini_batches"):
        TrainConfig(num_envs=10, ppo=PPOConfig(num_mini_batches=4))
    with pytest.raises(ValueError, match="unknown key"):
        TrainConfig.from_json_dict({"num_envz": 3})


def test_fixed_schedule_ignores_thresholds() -> None:
    from trainer.config import CurriculumConfig
    from trainer.curriculum import Curriculum

    c = Curriculum(CurriculumConfig(fixed_phase_iterations=(2, 3, 1), start_phase=2))
    advanced = [c.end_iteration(i, 0, 4) for i in range(5)]   # never a success: thresholds would hold phase 2
    assert advanced == [False, False, True, True, False] and c.phase == 4
    with pytest.raises(ValueError, match="fixed_phase_iterations"):
        Curriculum(CurriculumConfig(fixed_phase_iterations=(2, 3)))
