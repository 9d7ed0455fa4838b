"""Gymnasium env ``WindSAR-District-v0``: one drone in one district (its own PyBullet DIRECT client).

The same dynamics, perception, observation and reward as the vectorised env (it wraps a one-env
:class:`sim_server.core.DistrictCore`); no auto-reset (gymnasium semantics): ``terminated`` on success, collision or
leaving the district, ``truncated`` at the time limit. ``reset(seed=s)`` reseeds the layout/spawn/wind draws.
Observation: Box(-10, 10, (87,), float32) laid out as in sim_server/observation.py; action: Box(-1, 1, (3,)),
the desired direction of movement (x, y, z).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from sim_server.config import SimConfig, TaskConfig
from sim_server.core import DistrictCore
from sim_server.observation import OBS_CLIP, OBS_DIM
from sim_server.wind import WindSource


class DistrictEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, cfg: SimConfig | None = None, wind: WindSource | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        self.cfg = replace(cfg or SimConfig(num_envs=1), num_envs=1)
        self.observation_space = gym.spaces.Box(-OBS_CLIP, OBS_CLIP, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.render_mode = render_mode
        self.core = DistrictCore(self.cfg, wind, num_envs=1)

    def set_task(self, task: TaskConfig) -> None:
        self.core.set_task(task)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.core.rng = np.random.default_rng(seed)
            for q in self.core._plans:
                q.clear()
        self.core.reset(np.array([0]))
        return self.core.observe()[0], self._info()

    def _info(self) -> dict[str, Any]:
        c = self.core
        return {"pos_m": c.pos[0].copy(), "target_m": c.target[0].copy(), "wind": c.winds[0]}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64).reshape(1, 3)
        rew, term, trunc, info = self.core.step(a)
        obs = self.core.observe()[0]
        out = self._info()
        out.update({k: (bool(v[0]) if v.dtype == bool else float(v[0])) for k, v in info.items()})
        return obs, float(rew[0]), bool(term[0]), bool(trunc[0]), out

    def close(self) -> None:
        self.core.close()
