"""DAgger from the planning expert: the warm start that replaces PPO's first iterations (``ImitationConfig``).

Why: PPO from scratch on this task (cross a 914 m district of 49 buildings; a straight line collides in 98 % of
episodes) plateaued at 0 % success after 3.3 M samples on this CPU (docs/TRAINING.md); the paper needed ~80 k
episodes. Imitating a privileged planner (trainer/expert.py: global layout + wind) with DAgger gives the same
LSTM policy, seeing only its 87 observations, a working behaviour in a few hundred thousand samples; PPO then
fine-tunes it on the paper's reward (trainer/runner.py switches at ``ImitationConfig.iterations``).

One iteration (``DaggerLearner.iteration``), shapes (T = num_steps_per_env, N = num_envs):
1. Rollout: each env's episode is flown by the expert (probability beta, drawn at the env's reset) or by the
   student (action mean + Gaussian noise); the expert's action labels every step; the critic's values, the
   rewards, dones and time-outs are stored as (T, N) tensors; the LSTM states at the rollout's start are kept.
2. Update: ``num_learning_epochs`` passes, each over ``num_mini_batches`` random groups of envs (whole
   T-step trajectories), of truncated BPTT from those states (hidden state zeroed after a done, as in the
   rollout): loss = MSE(actor mean, expert action)
   + value_loss_coef * MSE(critic, GAE(gamma, lam) returns)
   [+ aux_wind_weight * MSE(the actor's auxiliary probe, the true wind at the drone in its target frame / top
   airspeed)]; the action error is weighted by
   1 + near_weight * exp(-d / 15 m) (d: the expert's distance to the nearest wall), because the few steps
   next to a wall decide a collision and are a small share of the data.
The teacher (``ImitationConfig.teacher``): the privileged planner ("truth", the default) or, for a forecast
student, the planner in the forecast that student reads, correcting for the true local wind ("forecast").
Only student-flown episodes are reported to the curriculum (the success the curriculum sees is the student's).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn as nn
from tensordict import TensorDict

from sim_server.forecast import to_target_frame
from trainer.config import TrainConfig
from trainer.expert import ExpertConfig, PlanningExpert
from trainer.outcomes import OutcomeCounter

if TYPE_CHECKING:   # the model (and rsl-rl) load with the runner
    from trainer.model import PaperLSTMPolicy


def unroll(model: PaperLSTMPolicy, obs: torch.Tensor, dones: torch.Tensor, h0: tuple[torch.Tensor, torch.Tensor],
           latent_out: list[torch.Tensor] | None = None) -> torch.Tensor:
    """Raw outputs (T, N, out) of a :class:`trainer.model.PaperLSTMPolicy` over a rollout ``obs`` (T, N, D),
    starting from LSTM state ``h0`` ((1, N, H) each); the state is zeroed after ``dones[t]`` (T, N). The LSTM's
    outputs (T, N, H) are appended to ``latent_out`` when it is given (the auxiliary probe's input)."""
    t_len, n, d = obs.shape
    raw = obs.reshape(t_len * n, d)
    x = model.trunk(model.obs_normalizer(raw), raw).reshape(t_len, n, -1)
    h, c = h0
    outs = []
    for t in range(t_len):
        y, (h, c) = model.rnn.rnn(x[t:t + 1], (h, c))
        outs.append(y[0])
        keep = (1.0 - dones[t]).view(1, n, 1)
        h, c = h * keep, c * keep
    latent = torch.stack(outs)
    if latent_out is not None:
        latent_out.append(latent)
    out = model.mlp(latent)
    base = model.base_action(obs)
    return out if base is None else out + base


def _state(model: PaperLSTMPolicy, n: int, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    hs = model.get_hidden_state()
    if hs is None:
        size = model.rnn.rnn.hidden_size
        return torch.zeros(1, n, size, device=device), torch.zeros(1, n, size, device=device)
    return hs[0].detach().clone(), hs[1].detach().clone()


def gae_returns(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor,
                gamma: float, lam: float) -> torch.Tensor:
    """(T, N) GAE(lambda) returns; ``dones`` ends the bootstrap (time-outs are folded into ``rewards``)."""
    t_len = rewards.shape[0]
    adv = torch.zeros_like(last_values)
    out = torch.zeros_like(rewards)
    for t in reversed(range(t_len)):
        nxt = last_values if t == t_len - 1 else values[t + 1]
        not_done = 1.0 - dones[t]
        delta = rewards[t] + gamma * nxt * not_done - values[t]
        adv = delta + gamma * lam * not_done * adv
        out[t] = adv + values[t]
    return out


class DaggerLearner:
    """Rollouts with expert labels and the supervised update of rsl-rl PPO's ``actor`` and ``critic``.

    Devices: the networks and the update run on the learner's device (``alg.device``); the simulator, the
    expert's labels and the per-env flags stay on the CPU, and cross to the device at the step boundary (the
    observations, rewards and dones the env returns; the action sent back). On the CPU every move is a no-op.
    Under torchrun (``alg.is_multi_gpu``) the gradients are averaged over the ranks as PPO's are."""

    def __init__(self, env: Any, alg: Any, cfg: TrainConfig, seed: int = 0) -> None:
        self.env, self.alg, self.cfg = env, alg, cfg
        self.device = torch.device(getattr(alg, "device", "cpu"))
        self.icfg = cfg.imitation
        forecast_teacher = self.icfg.teacher == "forecast"
        self.expert = PlanningExpert(env, ExpertConfig(cell_m=self.icfg.expert_cell_m), local_wind="truth",
                                     plan_forecast=forecast_teacher)
        self.n = env.num_envs
        self.rng = np.random.default_rng(seed)
        params = list(alg.actor.parameters()) + list(alg.critic.parameters())
        self.optimizer = torch.optim.Adam(params, lr=self.icfg.learning_rate)
        self.expert_flown = torch.zeros(self.n, dtype=torch.bool)
        self._fresh = True

    def beta(self, iteration: int) -> float:
        c = self.icfg
        frac = min(1.0, iteration / max(1, c.beta_decay_iterations))
        return c.beta_start + (c.beta_end - c.beta_start) * frac

    def _draw(self, ids: torch.Tensor, beta: float) -> None:
        if ids.numel():
            self.expert_flown[ids] = torch.as_tensor(self.rng.random(int(ids.numel())) < beta)

    def iteration(self, obs: TensorDict, it: int, outcomes: OutcomeCounter, logger: Any,
                  ) -> tuple[TensorDict, float, float, dict[str, float]]:
        """One DAgger iteration; returns (obs, collect_s, learn_s, losses)."""
        actor, critic = self.alg.actor, self.alg.critic
        gamma, lam = self.cfg.ppo.gamma, self.cfg.ppo.lam
        t_len = self.cfg.num_steps_per_env
        beta = self.beta(it)
        if self._fresh:
            self._draw(torch.arange(self.n), beta)
            self._fresh = False
        t0 = time.time()
        dev, env_dev = self.device, getattr(self.env, "device", "cpu")
        h0_a, h0_c = _state(actor, self.n, dev), _state(critic, self.n, dev)
        obs = obs.to(dev)
        buf: dict[str, list[torch.Tensor]] = {k: [] for k in ("obs", "obs_critic", "label", "done", "reward", "value",
                                                               "weight", "wind")}
        with torch.inference_mode():
            for _ in range(t_len):
                label = torch.as_tensor(self.expert.actions()).to(dev)
                mean = actor(obs)
                value = critic(obs).reshape(-1)
                noisy = mean + self.icfg.action_noise * torch.randn_like(mean)
                act = torch.where(self.expert_flown.to(dev)[:, None], label, noisy)
                buf["obs"].append(torch.cat([obs[g] for g in actor.obs_groups], dim=-1))    # its groups, flat
                buf["obs_critic"].append(torch.cat([obs[g] for g in critic.obs_groups], dim=-1))
                buf["label"].append(label)
                if self.icfg.aux_wind_weight > 0:
                    buf["wind"].append(torch.as_tensor(self._wind_label(), dtype=torch.float32, device=dev))
                buf["weight"].append(torch.as_tensor(
                    1.0 + self.icfg.near_weight * np.exp(-self.expert.wall_dist_m / 15.0), dtype=torch.float32,
                    device=dev))
                buf["value"].append(value)
                obs, rew, dones_env, extras = self.env.step(act.to(env_dev))
                obs, rew, dones = obs.to(dev), rew.to(dev).clone(), dones_env.to(dev)
                if "time_outs" in extras:
                    rew += gamma * value * extras["time_outs"].to(dev).float()
                actor.update_normalization(obs)
                critic.update_normalization(obs)
                d = dones_env > 0      # on the CPU, like the per-env flags and the outcomes in ``extras``
                outcomes.add(dones_env, extras, mask=~self.expert_flown[d])
                logger.process_env_step(rew, dones, extras, None)
                actor.reset(dones)
                critic.reset(dones)
                self._draw(torch.nonzero(d).reshape(-1), beta)
                buf["done"].append(d.to(dev).float())
                buf["reward"].append(rew)
            last_v = critic(obs).reshape(-1)
        collect_s = time.time() - t0
        t1 = time.time()
        st = {k: torch.stack(v) for k, v in buf.items() if v}
        returns = gae_returns(st["reward"], st["value"], st["done"], last_v, gamma, lam)
        act_loss = val_loss = aux_loss = 0.0
        n_mb = max(1, min(self.icfg.num_mini_batches, self.n))
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        multi_gpu = bool(getattr(self.alg, "is_multi_gpu", False))
        for _ in range(self.icfg.num_learning_epochs):
            for idx in torch.randperm(self.n).chunk(n_mb):       # mini-batches of whole env trajectories
                idx = idx.to(dev)
                h_a = (h0_a[0][:, idx], h0_a[1][:, idx])
                h_c = (h0_c[0][:, idx], h0_c[1][:, idx])
                obs_mb, done_mb = st["obs"][:, idx], st["done"][:, idx]
                latents: list[torch.Tensor] = []
                mean = unroll(actor, obs_mb, done_mb, h_a, latents)
                value = unroll(critic, st["obs_critic"][:, idx], done_mb, h_c).squeeze(-1)
                la = torch.mean(st["weight"][:, idx].unsqueeze(-1) * (mean - st["label"][:, idx]) ** 2)
                lv = torch.mean((value - returns[:, idx]) ** 2)
                loss = la + self.icfg.value_loss_coef * lv
                aux = getattr(actor, "aux_head", None)
                if aux is not None and self.icfg.aux_wind_weight > 0:
                    lw = torch.mean((aux(latents[0]) - st["wind"][:, idx]) ** 2)
                    loss = loss + self.icfg.aux_wind_weight * lw
                    aux_loss = float(lw.detach())
                self.optimizer.zero_grad()
                loss.backward()
                if multi_gpu:            # average the gradients over the ranks, as PPO.update does
                    self.alg.reduce_parameters()
                nn.utils.clip_grad_norm_(params, self.cfg.ppo.max_grad_norm)
                self.optimizer.step()
                act_loss, val_loss = float(la.detach()), float(lv.detach())
        if getattr(actor, "distribution", None) is not None:
            actor.distribution.update(mean.detach().reshape(-1, mean.shape[-1]))   # for the logger's std
        learn_s = time.time() - t1
        return obs, collect_s, learn_s, {"imitation": act_loss, "value": val_loss, "aux_wind": aux_loss, "beta": beta,
                                         "expert_frac": float(self.expert_flown.float().mean())}

    def _wind_label(self) -> np.ndarray:
        """(N, 2) the true wind at each drone in its target frame (x' towards the target), / top airspeed: the
        auxiliary probe's label (privileged, like the teacher's action; the pilot never reads it)."""
        st = self.expert.state
        d = st.target_w_m[:, :2] - st.pos_w_m[:, :2]
        u, v = to_target_frame(st.wind_at_drone_ms[:, 0], st.wind_at_drone_ms[:, 1], np.arctan2(d[:, 1], d[:, 0]))
        return np.stack([u, v], axis=1) / self.expert.top_ms

    @staticmethod
    def hand_over_std(alg: Any, std: float) -> None:
        """Set the policy's Gaussian std to ``std`` before PPO takes over (imitation does not train it)."""
        dist = getattr(alg.actor, "distribution", None)
        if dist is not None and hasattr(dist, "std_param"):
            with torch.no_grad():
                dist.std_param.fill_(std)
