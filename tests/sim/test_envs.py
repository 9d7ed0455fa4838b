"""gymnasium check_env, the rsl-rl VecEnv contract, auto-reset, time-outs, curriculum tasks and a 2-iteration
OnPolicyRunner run."""

import math

import gymnasium as gym
import numpy as np
import torch
from gymnasium.utils.env_checker import check_env

import sim_server  # noqa: F401  (registers WindSAR-District-v0)
from sim_server.config import SimConfig, TaskConfig
from sim_server.vec_env import DistrictVecEnv


def test_gymnasium_check_env():
    env = gym.make("WindSAR-District-v0")
    try:
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=3)
        assert obs.shape == (87,) and obs.dtype == np.float32
    finally:
        env.close()


def test_vecenv_contract_and_fresh_tensors():
    env = DistrictVecEnv(SimConfig(num_envs=4, seed=1))
    try:
        assert env.num_envs == 4 and env.num_actions == 3 and isinstance(env.max_episode_length, int)
        o0 = env.get_observations()
        assert o0["policy"].shape == (4, 87) and o0["policy"].dtype == torch.float32
        obs, rew, dones, extras = env.step(torch.randn(4, 3) * 5.0)     # unclipped actions are fine
        assert rew.shape == (4,) and dones.shape == (4,) and extras["time_outs"].shape == (4,)
        assert obs["policy"].data_ptr() != o0["policy"].data_ptr()
        obs2, *_ = env.step(torch.zeros(4, 3))
        assert obs2["policy"].data_ptr() != obs["policy"].data_ptr()
        assert env.episode_length_buf.dtype == torch.long and int(env.episode_length_buf.max()) >= 1
    finally:
        env.close()


def test_timeout_autoreset_and_logs():
    cfg = SimConfig(num_envs=3, seed=2, wind_source="none", task=TaskConfig(wind_mode="none", max_episode_s=2.0))
    env = DistrictVecEnv(cfg)
    try:
        assert env.max_episode_length == 10
        for _ in range(10):
            obs, rew, dones, extras = env.step(torch.zeros(3, 3))      # hover
        assert bool(dones.all()) and bool(extras["time_outs"].all())
        log = extras["log"]
        assert log["Metrics/timeout_rate"].tolist() == [1.0, 1.0, 1.0]
        np.testing.assert_allclose(log["Episode_Reward/timeout"].numpy(), -10.0)
        np.testing.assert_allclose(log["Episode_Reward/time"].numpy(), -0.01, atol=1e-6)
        # auto-reset: the returned obs is the new episode's first one, counters restarted
        assert int(env.episode_length_buf.max()) == 0
        np.testing.assert_allclose(obs["policy"][:, 75:78].numpy(), 0.0)  # still, at the new start
    finally:
        env.close()


def test_retry_on_timeout_keeps_state():
    task = TaskConfig(wind_mode="random", speed_range_ms=(5.0, 5.0), max_episode_s=1.0, retry_on_timeout=True)
    env = DistrictVecEnv(SimConfig(num_envs=2, seed=4, task=task))
    try:
        layouts = list(env.core.layouts)
        winds = list(env.core.winds)
        targets = env.core.target.copy()
        for _ in range(5):
            env.step(torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
        pos_before = env.core.pos.copy()
        assert int(env.episode_length_buf.max()) == 0                      # a new episode (the retry) began
        assert env.core.layouts == layouts and env.core.winds == winds
        np.testing.assert_allclose(env.core.target, targets)
        np.testing.assert_allclose(env.core.pos, pos_before)
        assert not np.allclose(env.core.pos, env.core.start)             # state retained, not respawned
        assert env.core.retries.tolist() == [1, 1]
    finally:
        env.close()


def test_set_task_headwind_blows_from_target_to_start():
    env = DistrictVecEnv(SimConfig(num_envs=4, seed=5, task=TaskConfig(wind_mode="none", max_episode_s=0.4)))
    try:
        assert all(w.speed_ms == 0.0 for w in env.core.winds)
        env.set_task(TaskConfig(wind_mode="headwind", speed_range_ms=(8.0, 12.0), headwind_jitter_deg=0.0,
                                max_episode_s=0.4))
        env.step(torch.zeros(4, 3))
        env.step(torch.zeros(4, 3))                                       # every env reset once
        c = env.core
        for i in range(4):
            w = c.winds[i]
            assert 8.0 <= w.speed_ms <= 12.0
            d = c.start[i, :2] - c.target[i, :2]
            assert math.isclose(w.angle_deg % 360, math.degrees(math.atan2(d[1], d[0])) % 360, abs_tol=1e-6)
        assert env.max_episode_length == 2
    finally:
        env.close()


def test_onpolicy_runner_two_iterations(tmp_path):
    from rsl_rl.runners import OnPolicyRunner

    torch.manual_seed(0)
    env = DistrictVecEnv(SimConfig(num_envs=4, seed=0))
    train_cfg = {
        "num_steps_per_env": 8, "save_interval": 1, "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 2, "schedule": "fixed"},
        "actor": {"class_name": "RNNModel", "hidden_dims": [16], "rnn_type": "lstm", "rnn_hidden_dim": 16,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.5}},
        "critic": {"class_name": "MLPModel", "hidden_dims": [16]},
    }
    try:
        runner = OnPolicyRunner(env, train_cfg, log_dir=str(tmp_path), device="cpu")
        runner.learn(num_learning_iterations=2)
        assert (tmp_path / "model_1.pt").exists()
    finally:
        env.close()


def test_two_worker_processes():
    env = DistrictVecEnv(SimConfig(num_envs=6, seed=3, workers=2,
                                   task=TaskConfig(wind_mode="random", max_episode_s=1.0)))
    try:
        assert env.core is None and env.get_observations()["policy"].shape == (6, 87)
        logs = 0
        for _ in range(6):
            obs, rew, dones, extras = env.step(torch.randn(6, 3))
            assert obs["policy"].shape == (6, 87) and rew.shape == (6,)
            logs += int("log" in extras)
        assert logs >= 1 and int(env.episode_length_buf.max()) <= 5
        env.set_task(TaskConfig(wind_mode="none"))
        env.step(torch.zeros(6, 3))
    finally:
        env.close()
