"""The asymmetric actor-critic (ForecastConfig.true_patch, --privileged-critic): the critic's privileged group is
the field FLOWN on the forecast's patch; the pilot's groups never hold it. Hand-computed on uniform fields."""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict

from protocol.schemas import WindField
from sim_server.config import SimConfig, TaskConfig
from sim_server.forecast import FORECAST_KEY, PRIVILEGED_KEY, ForecastConfig
from sim_server.observation import OBS_DIM
from sim_server.vec_env import DistrictVecEnv
from trainer.config import ModelConfig, PPOConfig, TrainConfig
from trainer.model import PaperLSTMPolicy

TOP = 13.4
FC = ForecastConfig(enabled=True, true_patch=True, error_deg=10.0, error_pct=15.0)


def _uniform(layout, wind):
    return WindField.uniform(wind, n=32, district_size_m=layout.district_size_m)


def test_the_privileged_patch_is_the_field_flown_in_the_target_frame() -> None:
    cfg = SimConfig(num_envs=3, seed=4, wind_source="uniform", task=TaskConfig(wind_mode="random"), forecast=FC)
    env = DistrictVecEnv(cfg, forecaster=_uniform)
    try:
        obs = env.get_observations()
        assert obs[FORECAST_KEY].shape == (3, FC.dim) and obs[PRIVILEGED_KEY].shape == (3, 242)
        core = env.core
        assert core is not None
        p2 = 121
        for i in range(3):
            w = core.winds[i]
            assert w is not None and w.speed_ms > 0
            d = core.target[i, :2] - core.pos[i, :2]
            rel = math.radians(w.angle_deg) - math.atan2(d[1], d[0])
            priv = obs[PRIVILEGED_KEY][i].numpy()
            np.testing.assert_allclose(priv[:p2], w.speed_ms * math.cos(rel) / TOP, atol=1e-5)
            np.testing.assert_allclose(priv[p2:], w.speed_ms * math.sin(rel) / TOP, atol=1e-5)
            assert not np.allclose(priv[:p2], obs[FORECAST_KEY][i, :p2].numpy())   # the forecast read differs
    finally:
        env.close()


def test_only_the_critic_reads_it() -> None:
    cfg = TrainConfig(num_envs=4, ppo=PPOConfig(num_mini_batches=2), forecast=FC,
                      model=ModelConfig(residual_command=True))
    assert cfg.obs_groups() == ["policy", FORECAST_KEY]
    assert cfg.critic_obs_groups() == ["policy", FORECAST_KEY, PRIVILEGED_KEY]
    rsl = cfg.to_rsl()
    obs = TensorDict({"policy": torch.zeros(4, OBS_DIM), FORECAST_KEY: torch.zeros(4, FC.dim),
                      PRIVILEGED_KEY: torch.zeros(4, FC.privileged_dim)}, batch_size=[4])
    kw = {k: v for k, v in rsl["critic"].items() if k != "class_name"}
    critic = PaperLSTMPolicy(obs, rsl["obs_groups"], "critic", 1, **kw)
    kw = {k: v for k, v in rsl["actor"].items() if k != "class_name"}
    actor = PaperLSTMPolicy(obs, rsl["obs_groups"], "actor", 3, **kw)
    assert critic.obs_dim == OBS_DIM + FC.dim + 242 and actor.obs_dim == OBS_DIM + FC.dim
    assert TrainConfig(forecast=ForecastConfig(enabled=True)).critic_obs_groups() == ["policy", FORECAST_KEY]
