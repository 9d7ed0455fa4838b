"""The planning expert and the DAgger warm start: hand-computed ground speeds and GAE returns, the outcome mask,
the expert flying real episodes, and a tiny DAgger -> PPO run that resumes across the hand-over."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from trainer.expert import ExpertConfig, PlanningExpert, ground_speed
from trainer.imitation import gae_returns, unroll
from trainer.outcomes import OutcomeCounter
from trainer.train import main as train_main


def test_ground_speed_hand_computed() -> None:
    u = (1.0, 0.0)
    w = np.array([[0.0, 0.0], [5.0, 0.0], [-5.0, 0.0], [0.0, 6.0], [-12.0, 0.0], [0.0, 11.0]])
    v = ground_speed(u[0], u[1], w[:, 0], w[:, 1], 10.0)
    # still air 10; tailwind 5 -> 15; headwind 5 -> 5; crosswind 6 -> sqrt(100 - 36) = 8; headwind 12 -> 0;
    # crosswind 11 > top speed -> 0 (cannot hold the track)
    assert v == pytest.approx([10.0, 15.0, 5.0, 8.0, 0.0, 0.0])


def test_gae_returns_hand_computed() -> None:
    # one env, T = 2, gamma 0.5, lambda 1: returns are discounted sums bootstrapped from last_values
    r = torch.tensor([[1.0], [2.0]])
    v = torch.tensor([[0.0], [0.0]])
    last = torch.tensor([4.0])
    no_done = torch.zeros(2, 1)
    assert gae_returns(r, v, no_done, last, 0.5, 1.0).reshape(-1).tolist() == pytest.approx([1 + 0.5 * (2 + 0.5 * 4),
                                                                                             2 + 0.5 * 4])
    done0 = torch.tensor([[1.0], [0.0]])          # the episode ends after step 0: no bootstrap across it
    assert gae_returns(r, v, done0, last, 0.5, 1.0).reshape(-1).tolist() == pytest.approx([1.0, 4.0])


def test_outcome_mask_keeps_selected_episodes() -> None:
    c = OutcomeCounter()
    log = {"Metrics/success_rate": torch.tensor([1.0, 0.0, 1.0]), "Metrics/collision_rate": torch.tensor([0.0, 1.0, 0.0]),
           "Metrics/timeout_rate": torch.zeros(3), "Metrics/out_of_bounds_rate": torch.zeros(3)}
    c.add(torch.ones(3), {"log": log}, mask=torch.tensor([True, True, False]))
    assert c.episodes == 2 and c.success == 1 and c.counts["collision"] == 1
    with pytest.raises(ValueError, match="mask has 1 entries for 3"):
        c.add(torch.ones(3), {"log": log}, mask=torch.tensor([True]))


def test_unroll_matches_rollout_mode() -> None:
    """The supervised update's unrolled LSTM equals the step-by-step rollout with resets after dones."""
    from tensordict import TensorDict

    from trainer.config import TrainConfig
    from trainer.model import PaperLSTMPolicy

    rsl = TrainConfig().to_rsl()
    cfg = {k: v for k, v in rsl["actor"].items() if k != "class_name"}
    torch.manual_seed(0)
    obs = torch.randn(5, 3, 87)
    m = PaperLSTMPolicy(TensorDict({"policy": obs[0]}, batch_size=[3]), rsl["obs_groups"], "actor", 3, **cfg)
    dones = torch.zeros(5, 3)
    dones[1, 0] = 1.0
    dones[3, 2] = 1.0
    step_out = []
    with torch.no_grad():
        for t in range(5):
            step_out.append(m(TensorDict({"policy": obs[t]}, batch_size=[3])))
            m.reset(dones[t])
        h = (torch.zeros(1, 3, m.rnn.rnn.hidden_size), torch.zeros(1, 3, m.rnn.rnn.hidden_size))
        un = unroll(m, obs, dones, h)
    assert torch.allclose(torch.stack(step_out), un, atol=1e-5)


@pytest.mark.parametrize("workers", [1, 2])
def test_expert_flies_still_air_episodes(workers: int) -> None:
    """The planner reads the privileged view, the same in-process and across 2 worker processes."""
    import dataclasses

    from sim_server.tasks import eval_task
    from trainer.envs import make_env, make_sim_config

    cfg = make_sim_config(4, 3, eval_task("none"), "none",
                          layout_seed0=10 ** 9, n_layouts=4)
    env = make_env(dataclasses.replace(cfg, workers=workers))
    assert (env.core is None) == (workers > 1)
    ex = PlanningExpert(env, ExpertConfig())
    outcome = [None] * 4
    for _ in range(900):
        _, _, dones, extras = env.step(torch.as_tensor(ex.actions()))
        d = np.nonzero(dones.numpy() > 0)[0]
        for j, i in enumerate(d):
            if outcome[i] is None:
                outcome[i] = "success" if extras["log"]["Metrics/success_rate"][j] > 0.5 else "failure"
        if all(o is not None for o in outcome):
            break
    env.close()
    assert outcome.count("success") >= 3, outcome


def test_expert_needs_the_privileged_view() -> None:
    with pytest.raises(TypeError, match="privileged"):
        PlanningExpert(object())


def test_dagger_then_ppo_resumes(tmp_path: Path) -> None:
    run = tmp_path / "dagger"
    args = ["--quick", "--num-envs", "4", "--steps-per-env", "8", "--no-progress", "--run-dir", str(run)]
    assert train_main(args + ["--imitation-iterations", "2", "--iterations", "2"]) == 0
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1]
    meta = json.loads((run / "latest.json").read_text())
    assert meta["train_config"]["imitation"]["iterations"] == 2
    assert train_main(args + ["--iterations", "2", "--resume"]) == 0      # iterations 2, 3 are PPO
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3]
    ck = torch.load(run / "latest.pt", weights_only=False)
    assert ck["iter"] == 4
    std = ck["actor_state_dict"]["distribution.std_param"]
    assert all(math.isfinite(float(s)) for s in std)


def test_configs_written_before_the_new_features_load_without_them() -> None:
    from trainer.config import TrainConfig

    d = TrainConfig().to_json_dict()
    del d["imitation"], d["model"]["box_features"], d["model"]["edge_features"]
    old = TrainConfig.from_json_dict(d)
    assert old.imitation.iterations == 0
    assert not old.model.box_features and not old.model.edge_features
    assert TrainConfig.from_json_dict(TrainConfig().to_json_dict()) == TrainConfig()
