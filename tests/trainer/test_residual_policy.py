"""The residual forecast pilot (ModelConfig.residual_command): action = the route block's command + the head.

Hand-checked: with the head's weights and bias zero, the action mean IS the command read from the observation
(the last 3 values of the forecast group), in the rollout, the padded recurrent update, DAgger's unroll and the
TorchScript export alike."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict

from sim_server.forecast import FORECAST_KEY, ForecastConfig
from trainer.config import ModelConfig, PPOConfig, TrainConfig
from trainer.imitation import unroll
from trainer.model import OBS_DIM, PaperLSTMPolicy

torch.set_num_threads(1)
FC = ForecastConfig(enabled=True)


def _cfg(residual: bool = True) -> TrainConfig:
    return TrainConfig(num_envs=4, ppo=PPOConfig(num_mini_batches=2), forecast=FC,
                       model=ModelConfig(residual_command=residual))


def _obs(lead: tuple[int, ...], seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"policy": torch.randn(*lead, OBS_DIM, generator=g),
                       FORECAST_KEY: torch.randn(*lead, FC.dim, generator=g)}, batch_size=list(lead))


def _actor(cfg: TrainConfig, n: int = 4, zero_head: bool = False) -> PaperLSTMPolicy:
    rsl = cfg.to_rsl()
    kw = {k: v for k, v in rsl["actor"].items() if k != "class_name"}
    torch.manual_seed(0)
    m = PaperLSTMPolicy(_obs((n,)), rsl["obs_groups"], "actor", 3, **kw)
    m.update_normalization(_obs((64,), seed=5))
    if zero_head:
        with torch.no_grad():
            m.mlp[0].weight.zero_()
            m.mlp[0].bias.zero_()
    return m.eval()


def test_residual_start_is_the_route_command() -> None:
    cfg = _cfg()
    assert cfg.residual_start == OBS_DIM + FC.dim - 3 == 87 + 508 - 3
    assert _cfg(residual=False).residual_start == -1
    assert cfg.to_rsl()["actor"]["residual_start"] == cfg.residual_start
    assert "residual_start" not in cfg.to_rsl()["critic"]


def test_residual_needs_the_route_block() -> None:
    with pytest.raises(ValueError, match="needs the forecast observation"):
        TrainConfig(model=ModelConfig(residual_command=True))
    with pytest.raises(ValueError, match="route block"):
        TrainConfig(model=ModelConfig(residual_command=True), forecast=dataclasses.replace(FC, route=False))


def test_zero_head_flies_the_command() -> None:
    m = _actor(_cfg(), zero_head=True)
    obs = _obs((4,), seed=2)
    with torch.inference_mode():
        torch.testing.assert_close(m(obs), obs[FORECAST_KEY][:, -3:])


def test_old_configs_load_without_the_residual() -> None:
    d = _cfg(residual=False).to_json_dict()
    del d["model"]["residual_command"]
    assert TrainConfig.from_json_dict(d).model.residual_command is False
    assert TrainConfig.from_json_dict(_cfg().to_json_dict()).model.residual_command is True


def test_update_unroll_and_jit_match_the_rollout() -> None:
    """The padded recurrent update (PPO), DAgger's unroll and the TorchScript export add the same base as the
    step-by-step rollout (no done inside the window: one trajectory per env)."""
    from rsl_rl.utils import split_and_pad_trajectories

    T, n = 5, 4
    m = _actor(_cfg(), n)
    seq = _obs((T, n), seed=3)
    m.reset()
    with torch.inference_mode():
        roll = torch.stack([m(seq[t]) for t in range(T)])
    dones = torch.zeros(T, n)
    padded, masks = split_and_pad_trajectories(seq, dones.unsqueeze(-1))
    h0 = (torch.zeros(1, n, m.rnn.rnn.hidden_size), torch.zeros(1, n, m.rnn.rnn.hidden_size))
    with torch.inference_mode():
        upd = m(padded, masks=masks, hidden_state=h0)
        flat = torch.cat([seq["policy"], seq[FORECAST_KEY]], dim=-1)
        dagger = m.distribution.deterministic_output(unroll(m, flat, dones, h0))
    torch.testing.assert_close(upd, roll, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(dagger, roll, atol=1e-5, rtol=1e-5)
    jit = torch.jit.script(m.as_jit())
    jit.reset()
    with torch.inference_mode():
        for t in range(T):
            torch.testing.assert_close(jit(flat[t, :1]), roll[t, :1], atol=1e-5, rtol=1e-5)
    assert (roll - seq[FORECAST_KEY][..., -3:]).abs().max() > 0      # the head does add its correction
