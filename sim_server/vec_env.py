"""rsl-rl VecEnv of N drones in N districts: ``DistrictVecEnv(cfg, wind=None)``.

Usage (trainer)::

    from sim_server.config import SimConfig, TaskConfig, PerceptionConfig
    from sim_server.vec_env import DistrictVecEnv
    from sim_server.wind import NoWind, UniformWind, FieldFileWind, ProtocolWind

    cfg = SimConfig(num_envs=64, seed=0)                  # oracle perception, 5 Hz control, 40 Hz physics
    env = DistrictVecEnv(cfg)                             # wind=None -> cfg.wind_source ("uniform" by default)
    env = DistrictVecEnv(cfg, wind=FieldFileWind("case.npz"))               # fixed field (with cfg.layout_file)
    env = DistrictVecEnv(cfg, wind=ProtocolWind(client, TransferConfig(...), prefetch=True))  # wind server
    env.set_task(TaskConfig(wind_mode="none"))            # phase 1; applies at each env's next reset
    env.set_task(TaskConfig(wind_mode="random"))  # phase 2 / 4 (inlet speeds INLET_SPEED_RANGE_MS)
    env.set_task(TaskConfig(wind_mode="headwind", retry_on_timeout=True, stuck_penalty=True))  # phase 3
    obs = env.get_observations()      # TensorDict {"policy": (N, 87) float32, "district_m": (N, 1) side in m}
    obs, rew, dones, extras = env.step(actions)           # actions (N, 3) any real values; clipped to [-1, 1] here

* ``ProtocolWind(client, transfer_cfg, prefetch)``: ``client`` a ``protocol.client.WindClient``; the env builds the
  ``PrefetchTransfer``/``SequentialTransfer`` itself, passing its own ``draw(env_id) -> (Layout, WindCondition)``
  (layout + inlet wind following the current TaskConfig); ``env.wind_wait_s`` is the time spent waiting for wind.
* ``step`` auto-resets finished envs inside the call: the returned obs of a done env is the first obs of its new
  episode. ``dones`` = terminated | truncated (float), ``extras["time_outs"]`` (N,) bool marks the truncations
  (time limit), ``extras["log"]`` holds per-episode values (1-D tensors, one entry per episode finished at this
  step; only present on such steps): ``Episode_Reward/<term>`` for distance, target, wind, collision, stuck,
  timeout, time and ``Metrics/success_rate``, ``collision_rate``, ``out_of_bounds_rate``, ``timeout_rate``,
  ``episode_time_s``, ``path_m``, ``entered_strong_wind``. A timeout with ``retry_on_timeout`` keeps layout, wind,
  target and the drone's state for the next episode (at most ``max_retries`` in a row).
* Attributes: ``num_envs``, ``num_actions`` (3), ``num_obs`` (87), ``device``, ``cfg`` (the SimConfig),
  ``max_episode_length`` (steps, of the current task), ``episode_length_buf`` (long tensor), ``step_dt`` (s).
* Layouts: random districts from a pool of ``SimConfig.n_layouts`` (default 1024) seeds, generated on first use
  (~3 ms each; ``env.warm_layouts()`` does all now), or ``SimConfig.layout_file`` for every env, or
  ``DistrictVecEnv(cfg, layouts=[...])``: env i flies ``layouts[i % len]`` (a batch of fixed cases). The pool is
  finite because pybullet cannot free collision shapes (~32 KB kept per distinct district). With a prefetching
  wind source, ``set_task`` reaches an env one episode later (its next layout and wind were already drawn).
* Observation layout: sim_server/observation.py. Reward: sim_server/reward.py. Dynamics: sim_server/dynamics.py.
* Speed: one PyBullet DIRECT world per process holds all envs (districts at offsets, one triangle-mesh body per
  district). ``SimConfig(workers=2)`` splits the envs over 2 worker processes (local wind sources only; then
  ``env.core`` is None); see benchmarks/sim_speed.py for 1 vs 2 workers.
* Privileged ground truth (planner, evaluation; never the policy): ``env.privileged()`` and
  ``env.scenes(env_ids)`` (sim_server/privileged.py), the same with and without workers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from protocol.layout import Layout
from sim_server.config import SimConfig, TaskConfig
from sim_server.core import DistrictCore
from sim_server.forecast import FORECAST_KEY, PRIVILEGED_KEY, Forecaster
from sim_server.observation import DISTRICT_KEY, OBS_DIM
from sim_server.privileged import PrivilegedState, Scene, scene_of, state_of
from sim_server.wind import WindSource
from sim_server.workers import WorkerPool


class DistrictVecEnv(VecEnv):
    def __init__(self, cfg: SimConfig, wind: WindSource | None = None,
                 layouts: Sequence[Layout] | None = None, forecaster: Forecaster | None = None) -> None:
        """``layouts``: env i flies ``layouts[i % len]`` (``protocol.layout.Layout`` objects, in-process only).
        ``forecaster``: the forecast observation's source (``cfg.forecast.enabled``; group ``FORECAST_KEY``)."""
        self.cfg = cfg
        self.num_envs = cfg.num_envs
        self.num_actions = 3
        self.num_obs = OBS_DIM
        self.device = torch.device(cfg.device)
        self.step_dt = cfg.dt_control_s
        self.max_episode_length = cfg.max_episode_steps(cfg.task)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self.pool: WorkerPool | None = None
        self.core: DistrictCore | None = None
        if cfg.workers > 1:
            if layouts is not None:
                raise ValueError("DistrictVecEnv: layouts are assigned by global env id; use workers=1 with them")
            self.pool = WorkerPool(cfg, wind, cfg.workers)
            self._obs = self.pool.obs
        else:
            self.core = DistrictCore(cfg, wind, layouts=layouts, forecaster=forecaster)
            self.core.reset(np.arange(self.num_envs))
            self._obs = self.core.observe()

    @property
    def unwrapped(self) -> "DistrictVecEnv":
        return self

    def _local(self) -> DistrictCore:
        """The in-process core (``workers=1``); exactly one of ``core`` and ``pool`` is set."""
        if self.core is None:
            raise RuntimeError("DistrictVecEnv: no in-process core with SimConfig.workers > 1")
        return self.core

    @property
    def wind_wait_s(self) -> float:
        return 0.0 if self.core is None else float(self.core.source.wait_s_total)

    def set_task(self, task: TaskConfig) -> None:
        """Switch the curriculum phase: every env uses ``task`` from its next reset on."""
        if self.pool is not None:
            self.pool.set_task(task)
        else:
            self._local().set_task(task)
        self.max_episode_length = self.cfg.max_episode_steps(task)

    def warm_layouts(self) -> None:
        """Generate the whole random-layout pool now (~3 ms per layout) instead of on first use."""
        if self.pool is not None:
            self.pool.warm_layouts()
        else:
            self._local().provider.warm()

    def get_observations(self) -> TensorDict:
        return self._pack(self._obs)

    def privileged(self) -> PrivilegedState:
        """Ground truth after the last step (auto-resets included), for the planner and evaluation only."""
        return self.pool.state if self.pool is not None else state_of(self._local())

    def scenes(self, env_ids: np.ndarray | list[int]) -> list[Scene]:
        """The current :class:`Scene` (layout, inlet, wind field) of each of ``env_ids``."""
        ids = np.asarray(env_ids, np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_envs):
            raise IndexError(f"scenes: env ids must be in [0, {self.num_envs}), got {ids.tolist()}")
        if self.pool is not None:
            return self.pool.scenes(ids)
        return [scene_of(self._local(), int(i)) for i in ids.tolist()]

    def place(self, env_ids: np.ndarray | list[int], pos_w_m: np.ndarray, target_w_m: np.ndarray | None = None,
              ) -> TensorDict:
        """Scenario set-up (replays, tests): drones of ``env_ids`` at ``pos_w_m`` (M, 3) at rest, with new targets
        ``target_w_m`` (M, 3) when given; their episodes restart there. Returns the new observations.
        In-process simulator only (``workers=1``)."""
        core = self._local()
        ids = np.asarray(env_ids, np.int64)
        core.place(ids, pos_w_m, target_m=target_w_m)
        self._obs = core.observe()
        self.episode_length_buf[torch.from_numpy(ids)] = 0
        return self._pack(self._obs)

    def _pack(self, obs: np.ndarray) -> TensorDict:
        size = self.pool.state.district_size_m if self.pool is not None else self._local().size_m
        side = size.astype(np.float32).reshape(-1, 1)
        groups = {"policy": torch.from_numpy(obs[:, :OBS_DIM].copy()).to(self.device),
                  DISTRICT_KEY: torch.from_numpy(side).to(self.device)}
        if obs.shape[1] > OBS_DIM:                   # the forecast observation (sim_server/forecast.py)
            end = OBS_DIM + self.cfg.forecast.dim
            groups[FORECAST_KEY] = torch.from_numpy(obs[:, OBS_DIM:end].copy()).to(self.device)
            if obs.shape[1] > end:                   # the critic's privileged patch (ForecastConfig.true_patch)
                groups[PRIVILEGED_KEY] = torch.from_numpy(obs[:, end:].copy()).to(self.device)
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    def _sync_runner_lengths(self) -> None:
        # the runner may overwrite episode_length_buf (init_at_random_ep_len): honour it as elapsed steps
        buf = self.episode_length_buf.detach().cpu().numpy().astype(np.int64)
        if self.pool is not None:
            if not np.array_equal(buf, self.pool.steps):
                self.pool.set_steps(buf)
        else:
            core = self._local()
            if not np.array_equal(buf, core.steps):
                core.steps[:] = np.minimum(buf, core.max_steps - 1)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        self._sync_runner_lengths()
        a = actions.detach().to("cpu", torch.float64).numpy()
        if a.shape != (self.num_envs, 3):
            raise ValueError(f"DistrictVecEnv.step: actions must have shape ({self.num_envs}, 3), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("DistrictVecEnv.step: actions contain NaN or inf; check the policy output")
        if self.pool is not None:
            self._obs, rew, done, trunc, summ = self.pool.step(a)
            steps = self.pool.steps
        else:
            core = self._local()
            rew, term, trunc, info = core.step(a)
            done = term | trunc
            ids = np.nonzero(done)[0]
            summ = core.episode_summary(ids, info) if ids.size else None
            if ids.size:
                core.reset(ids, allow_retry=True, timed_out=trunc)
            self._obs = core.observe()
            steps = core.steps
        extras: dict = {"time_outs": torch.from_numpy(trunc.copy()).to(self.device)}
        if summ is not None:
            extras["log"] = {k: torch.as_tensor(v, dtype=torch.float32, device=self.device) for k, v in summ.items()}
        self.episode_length_buf[:] = torch.from_numpy(steps.copy()).to(self.device)
        return (self._pack(self._obs), torch.from_numpy(rew.astype(np.float32)).to(self.device),
                torch.from_numpy(done.astype(np.float32)).to(self.device), extras)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
        if self.core is not None:
            self.core.close()
