"""DistrictCore: N drones, each in its own district and wind, batched in numpy around one PyBullet world.

No auto-reset here: ``step`` returns terminations and the caller resets by index (``reset(env_ids)``). The
rsl-rl VecEnv (vec_env.py) and the gymnasium env (gym_env.py) wrap it. Positions are in each env's district frame.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from protocol.layout import DISTRICT_SIZE_M, Layout, WindCondition
from protocol.schemas import WindField
from sim_server.cfd_pool import CfdPool, CfdPoolWind, headwind_pair
from sim_server.config import SimConfig, TaskConfig
from sim_server.district import LayoutProvider, heights_of, sample_start_target
from sim_server.dynamics import ForceModel, clip_actions
from sim_server.forecast import Forecaster, ForecastState
from sim_server.observation import build_observation
from sim_server.outcomes import Outcome
from sim_server.perception import OraclePerception, boxes_of
from sim_server.reward import TERMS, reward_terms
from sim_server.wind import SplitWind, WindGrid, WindSource, make_wind_source, sample_field
from sim_server.world import PyBulletWorld

# the step's per-env flags (``step``'s info) behind each outcome
OUTCOME_FLAGS = {Outcome.SUCCESS: "reached", Outcome.COLLISION: "collided", Outcome.OUT_OF_BOUNDS: "out_of_bounds",
                 Outcome.TIMEOUT: "timeout"}


class DistrictCore:
    def __init__(self, cfg: SimConfig, wind: WindSource | None = None, num_envs: int | None = None,
                 layouts: Sequence[Layout] | None = None, forecaster: Forecaster | None = None) -> None:
        """``layouts``: env i flies ``layouts[i % len]`` (``Layout`` objects; instead of ``cfg.env_layout_files``).
        ``forecaster``: where the forecast observation's field comes from (``cfg.forecast.enabled``; never the
        flown field: ``sim_server/forecast.py``)."""
        self.cfg = cfg
        n = self.n = int(num_envs or cfg.num_envs)
        self.forecast: ForecastState | None = None
        if cfg.forecast.enabled:
            if forecaster is None:
                raise ValueError("SimConfig.forecast.enabled: pass forecaster= (the wind server's surrogate for the "
                                 "reported inlet: sim_server.forecast.ServedForecaster(WindClient(...)))")
            self.forecast = ForecastState(cfg.forecast, n, forecaster, cfg.seed, cfg.wind_grid_n,
                                          cfg.drone.top_airspeed_ms, cfg.drone.max_climb_ms)
        self.rng = np.random.default_rng(cfg.seed)
        self.fm = ForceModel(cfg.drone)
        self.pool: CfdPool | None = CfdPool(cfg.cfd_pool_file, cfg.cfd_pool_symmetries) if cfg.cfd_pool_file else None
        k_pool = cfg.pool_envs(n)
        self.provider = LayoutProvider(cfg.layout_file, cfg.layout_seed0, cfg.n_layouts, cfg.layout_cache,
                                       cfg.env_layout_files, pool=self.pool, pool_envs=k_pool if k_pool < n else None,
                                       env_layouts=layouts)
        self.camera_mode = cfg.perception.mode == "camera"
        self.world = PyBulletWorld(n, cfg.drone, cfg.dt_physics_s)
        self.offsets = self.world.offsets_m
        self.grid = WindGrid(n, cfg.wind_grid_n)
        self.oracle = OraclePerception(cfg.perception)
        self.camera: Any = None
        if self.camera_mode:
            from sim_server.camera import CameraPerception

            self.camera = CameraPerception(cfg.perception, n)
        if cfg.wind_source == "cfd_pool":
            assert self.pool is not None      # SimConfig refuses cfd_pool without cfd_pool_file
            if k_pool < n:                    # the pool's envs in OpenFOAM wind, the rest in the given source
                if wind is None:
                    raise ValueError(f"DistrictCore: cfd_pool_env_fraction {cfg.cfd_pool_env_fraction} puts "
                                     f"{n - k_pool} of {n} envs off the pool; pass their wind source (wind=...)")
                wind = SplitWind(CfdPoolWind(self.pool), wind, k_pool)
            elif cfg.cfd_pool_env_fraction < 1.0:   # one env: nothing to split, and the given source would go unused
                raise ValueError(f"DistrictCore: cfd_pool_env_fraction {cfg.cfd_pool_env_fraction} needs at least 2 "
                                 f"envs to split, got {n}; use fraction 1 for a single env")
            elif wind is None:
                wind = CfdPoolWind(self.pool)
        self.source = wind if wind is not None else make_wind_source(cfg.wind_source, cfg.wind_grid_n,
                                                                     cfg.wind_field_file)
        self.source.bind(n, self._draw)
        self._plans: list[deque] = [deque() for _ in range(n)]
        self.task_of: list[TaskConfig] = [cfg.task] * n
        self.pending_task: TaskConfig | None = None
        self.b_max = 49
        self.rects = np.tile(np.array([-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3]), (n, self.b_max, 1))
        self.valid = np.zeros((n, self.b_max), bool)
        self.heights = np.zeros((n, self.b_max))
        self.size_m = np.full(n, DISTRICT_SIZE_M)
        self.layouts: list[Layout | None] = [None] * n
        self.winds: list[WindCondition | None] = [None] * n
        self.fields: list[WindField | None] = [None] * n
        z3 = lambda: np.zeros((n, 3))  # noqa: E731
        self.pos, self.vel, self.start, self.target, self.drift, self.strong_pos = z3(), z3(), z3(), z3(), z3(), z3()
        self.yaw = np.zeros(n)
        self.dis0, self.dis_prev, self.dis_wind, self.path_m = np.ones(n), np.ones(n), np.zeros(n), np.zeros(n)
        self.steps = np.zeros(n, np.int64)
        self.scene_serial = np.zeros(n, np.int64)     # +1 per new layout / wind field (sim_server/privileged.py)
        self.max_steps = np.full(n, cfg.max_episode_steps(cfg.task), np.int64)
        self.stuck_on = np.zeros(n, bool)
        self.has_strong = np.zeros(n, bool)
        self.entered_strong = np.zeros(n, bool)
        self.route_strong = np.zeros(n, bool)
        self.retries = np.zeros(n, np.int64)
        self.ep_terms = {k: np.zeros(n) for k in TERMS}
        self.strong_thr = cfg.reward.strong_wind_frac * cfg.drone.top_airspeed_ms
        self.last_boxes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ episodes
    def set_task(self, task: TaskConfig) -> None:
        """Use ``task`` from each env's next reset on (a retry keeps the episode's task)."""
        if not isinstance(task, TaskConfig):
            raise TypeError(f"set_task: expected a TaskConfig, got {type(task).__name__}")
        self.pending_task = task

    def _task_for_new(self) -> TaskConfig:
        return self.pending_task or self.cfg.task

    def _draw(self, env_id: int) -> tuple[Layout, WindCondition]:
        """The env's draw of its next episode (called by the wind source, possibly one episode ahead)."""
        task = self._task_for_new()
        layout = self.provider.draw(self.rng, env_id)
        c = self.cfg
        def sample() -> tuple[np.ndarray, np.ndarray]:
            return sample_start_target(self.rng, layout, c.spawn_margin_m, c.spawn_clearance_m,
                                       c.spawn_alt_range_m, min_clearance_m=c.spawn_min_clearance_m)

        start, target = sample()
        pool_angle = self.pool.angle_of(layout) if self.pool is not None else None
        if task.wind_mode == "none":
            wind = WindCondition(0.0, 0.0)
        elif pool_angle is not None:     # a CFD case blows from its own direction: face it in a headwind task
            speed = float(self.rng.uniform(*task.speed_range_ms))
            if task.wind_mode == "headwind":
                start, target = headwind_pair(sample, pool_angle, task.headwind_jitter_deg)
            wind = WindCondition(pool_angle % 360.0, speed)
        else:
            speed = float(self.rng.uniform(*task.speed_range_ms))
            if task.wind_mode == "random":
                ang = float(self.rng.uniform(0.0, 360.0))
            else:  # headwind: blowing from the target towards the start
                d = start[:2] - target[:2]
                ang = math.degrees(math.atan2(d[1], d[0])) + float(
                    self.rng.uniform(-task.headwind_jitter_deg, task.headwind_jitter_deg))
            wind = WindCondition(ang % 360.0, speed)
        self._plans[env_id].append((layout, wind, start, target, task))
        return layout, wind

    def _pop_plan(self, env_id: int, layout: Layout) -> tuple:
        q = self._plans[env_id]
        for k, plan in enumerate(q):
            if plan[0] is layout:
                del q[k]
                return plan
        raise RuntimeError(f"env {env_id}: the wind source returned a layout that this env did not draw; a "
                           "WindSource must return the (layout, wind) drawn by the env's draw callback")

    def reset(self, env_ids: np.ndarray | list[int], allow_retry: bool = False,
              timed_out: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes for ``env_ids``; with ``allow_retry`` the timed-out ones whose task asks for it are
        retried in place (state retained). Returns the ids that got a retry."""
        ids = np.asarray(env_ids, np.int64)
        if ids.size == 0:
            return ids
        retry = np.zeros(ids.size, bool)
        if allow_retry and timed_out is not None:
            for j, i in enumerate(ids.tolist()):
                t = self.task_of[i]
                retry[j] = bool(timed_out[i]) and t.retry_on_timeout and self.retries[i] < t.max_retries
        r_ids, f_ids = ids[retry], ids[~retry]
        if r_ids.size:
            self.retries[r_ids] += 1
            self._begin(r_ids)
        if f_ids.size:
            self.retries[f_ids] = 0
            episodes = self.source.next_episodes(f_ids.tolist())
            for i, (layout, wind, field) in zip(f_ids.tolist(), episodes):
                _, _, start, target, task = self._pop_plan(i, layout)
                self._install(i, layout, wind, field, start, target, task)
            self.pos[f_ids] = self.start[f_ids]
            self.vel[f_ids] = 0.0
            self.world.reset_drones(f_ids, self.pos[f_ids], self.vel[f_ids])
            self.has_strong[f_ids] = False
            self.entered_strong[f_ids] = False
            self.dis_wind[f_ids] = 0.0
            self.drift[f_ids] = 0.0
            d = self.target[f_ids, :2] - self.start[f_ids, :2]
            self.yaw[f_ids] = np.arctan2(d[:, 1], d[:, 0])
            self._begin(f_ids)
        return r_ids

    def _begin(self, ids: np.ndarray) -> None:
        self.steps[ids] = 0
        self.path_m[ids] = 0.0
        d = np.linalg.norm(self.target[ids] - self.pos[ids], axis=1)
        self.dis0[ids] = np.maximum(d, 1.0)
        self.dis_prev[ids] = d
        for k in TERMS:
            self.ep_terms[k][ids] = 0.0

    def _install(self, i: int, layout: Layout, wind: WindCondition, field: WindField | None,
                 start: np.ndarray, target: np.ndarray, task: TaskConfig) -> None:
        nb = layout.n_buildings
        if nb > self.b_max:
            grow = nb - self.b_max
            pad = np.tile(self.rects[:, :1] * 0 + np.array([-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3]), (1, grow, 1))
            self.rects = np.concatenate([self.rects, pad], axis=1)
            self.valid = np.concatenate([self.valid, np.zeros((self.n, grow), bool)], axis=1)
            self.heights = np.concatenate([self.heights, np.zeros((self.n, grow))], axis=1)
            self.b_max = nb
        h = heights_of(layout, self.cfg.default_height_m)
        self.rects[i] = np.array([-1e7, -1e7, -1e7 + 1e-3, -1e7 + 1e-3])
        self.rects[i, :nb] = layout.buildings_m
        self.valid[i] = False
        self.valid[i, :nb] = True
        self.heights[i] = 0.0
        self.heights[i, :nb] = h
        self.size_m[i] = layout.district_size_m
        if self.layouts[i] is not layout:
            self.world.set_buildings(i, layout.buildings_m, h)
            if self.camera is not None:
                self.camera.set_buildings(i, layout.buildings_m, h, layout.district_size_m)
        self.layouts[i], self.winds[i], self.fields[i] = layout, wind, field
        if self.forecast is not None:
            self.forecast.install(i, layout, wind)
        self.scene_serial[i] += 1
        self.grid.set_field(i, field, layout.district_size_m)
        self.start[i], self.target[i] = start, target
        self.task_of[i] = task
        self.max_steps[i] = self.cfg.max_episode_steps(task)
        self.stuck_on[i] = task.stuck_penalty
        self.route_strong[i] = False
        if field is not None:
            t = np.linspace(0.0, 1.0, 64)
            pts = start[None, :2] + t[:, None] * (target - start)[None, :2]
            ux, uy = sample_field(field, pts[:, 0], pts[:, 1])
            self.route_strong[i] = bool((np.hypot(ux, uy) >= self.strong_thr).any())

    def place(self, env_ids: np.ndarray | list[int], pos_m: np.ndarray, vel_ms: np.ndarray | None = None,
              target_m: np.ndarray | None = None, field: WindField | None | str = "keep") -> None:
        """Put drones at ``pos_m`` (M, 3) (district frame) with ``vel_ms`` and optionally a new target and wind
        field, and restart their episode counters there (scenario set-up for tests, evaluation and pictures)."""
        ids = np.asarray(env_ids, np.int64)
        pos = np.asarray(pos_m, np.float64).reshape(ids.size, 3)
        vel = np.zeros_like(pos) if vel_ms is None else np.asarray(vel_ms, np.float64).reshape(ids.size, 3)
        self.pos[ids], self.vel[ids] = pos, vel
        if target_m is not None:
            self.target[ids] = np.asarray(target_m, np.float64).reshape(ids.size, 3)
        if not isinstance(field, str):
            for i in ids.tolist():
                self.fields[i] = field
                self.grid.set_field(i, field, self.size_m[i])
                self.scene_serial[i] += 1
        self.world.reset_drones(ids, pos, vel)
        self._begin(ids)

    # ------------------------------------------------------------------ stepping
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Advance every env by one action. Returns (reward, terminated, truncated, info) as (N,) arrays;
        info holds the per-term rewards and the outcome flags."""
        cfg = self.cfg
        a = clip_actions(actions)
        off = self.offsets
        v_des = self.fm.desired(a, self.pos)
        hit = np.zeros(self.n, bool)
        world = self.world
        pos_before = self.pos.copy()
        for _ in range(cfg.substeps):
            pw = world.pos_w_m
            wx, wy = self.grid.sample(pw[:, 0] - off[:, 0], pw[:, 1] - off[:, 1])
            f = self.fm.force(v_des, world.vel_w_ms, np.stack([wx, wy], 1))
            hit |= world.substep(f)
        pw, vw = world.read_state()
        self.pos = pw - off
        self.vel = vw.copy()
        # the district meshes are hollow: a fast drone could pass a wall between two substeps without a contact,
        # so a drone whose centre is inside a building footprint (below its roof) has collided too
        px, py, pz = self.pos[:, 0:1], self.pos[:, 1:2], self.pos[:, 2:3]
        r = self.rects
        inside = (px >= r[:, :, 0]) & (px <= r[:, :, 2]) & (py >= r[:, :, 1]) & (py <= r[:, :, 3])
        hit |= (inside & (pz <= self.heights) & self.valid).any(axis=1)
        self.steps += 1
        step_len = np.linalg.norm(self.pos - pos_before, axis=1)
        self.path_m += step_len
        self.drift = (self.pos - pos_before) / cfg.dt_control_s - v_des
        if self.forecast is not None:
            self.forecast.push(self.drift)
        wx, wy = self.grid.sample(self.pos[:, 0], self.pos[:, 1])
        in_strong = np.hypot(wx, wy) >= self.strong_thr
        self.dis_wind = np.where(in_strong, self.dis_wind + step_len, 0.0)
        self.strong_pos[in_strong] = self.pos[in_strong]
        self.has_strong |= in_strong
        self.entered_strong |= in_strong
        sp = np.hypot(self.vel[:, 0], self.vel[:, 1])
        moving = sp > cfg.perception.yaw_min_speed_ms
        self.yaw = np.where(moving, np.arctan2(self.vel[:, 1], self.vel[:, 0]), self.yaw)
        dis = np.linalg.norm(self.target - self.pos, axis=1)
        x, y, z = self.pos[:, 0], self.pos[:, 1], self.pos[:, 2]
        oob = (x < 0) | (y < 0) | (x > self.size_m) | (y > self.size_m) | (z > cfg.drone.ceiling_m + 5.0) | (z < 0)
        collided = hit & ~oob
        reached = (dis < cfg.reward.target_radius_m) & ~hit & ~oob
        crashed = (hit | oob) & ~reached
        timeout = (self.steps >= self.max_steps) & ~reached & ~crashed
        terms = reward_terms(cfg.reward, dis_prev=self.dis_prev, dis_now=dis, dis0=self.dis0, reached=reached,
                             crashed=crashed, timeout=timeout, in_strong=in_strong, dis_wind_m=self.dis_wind,
                             stuck_on=self.stuck_on, wind_bonus_ok=self.route_strong & ~self.entered_strong)
        self.dis_prev = dis
        rew = np.zeros(self.n)
        for k, v in terms.items():
            rew += v
            self.ep_terms[k] += v
        info = {"reached": reached, "collided": collided, "out_of_bounds": oob & ~reached, "timeout": timeout,
                "in_strong": in_strong, **{f"r_{k}": v for k, v in terms.items()}}
        return rew, reached | crashed, timeout, info

    # ------------------------------------------------------------------ perception / observation
    def perceive(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) building ids, (N, 3, 8, 3) vertices (district frame), (N, 3) valid; oracle or camera."""
        if self.camera_mode:
            ids, verts, ok = self.camera.perceive(self.pos, self.yaw, self.rects, self.heights, self.valid)
        else:
            ids = self.oracle.visible_nearest(self.pos, self.yaw, self.rects, self.valid)
            verts, ok = boxes_of(ids, self.rects, self.heights)
        self.last_boxes = (ids, verts, ok)
        return ids, verts, ok

    def observe(self) -> np.ndarray:
        _, verts, ok = self.perceive()
        c = self.cfg
        obs = build_observation(box_vertices_m=verts, box_ok=ok, pos_m=self.pos, vel_ms=self.vel,
                                target_m=self.target, drift_ms=self.drift, strong_pos_m=self.strong_pos,
                                has_strong=self.has_strong, district_size_m=self.size_m,
                                top_speed_ms=c.drone.top_airspeed_ms, ceiling_m=c.drone.ceiling_m)
        if self.forecast is None:
            return obs
        block = self.forecast.observe(self.pos, self.target, self.rects, self.valid, self.size_m,
                                      c.drone.top_airspeed_ms, flown=self.grid)
        return np.concatenate([obs, block], axis=1)  # (N, 87 + forecast.dim + privileged_dim): split by the vec env

    def episode_summary(self, ids: np.ndarray, info: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Per-episode values for the finished envs ``ids`` (before they are reset)."""
        out = {f"Episode_Reward/{k}": self.ep_terms[k][ids].copy() for k in TERMS}
        for outcome, flag in OUTCOME_FLAGS.items():
            out[outcome.metric_key] = info[flag][ids].astype(np.float64)
        out["Metrics/episode_time_s"] = self.steps[ids] * self.cfg.dt_control_s
        out["Metrics/path_m"] = self.path_m[ids].copy()
        out["Metrics/entered_strong_wind"] = self.entered_strong[ids].astype(np.float64)
        return out

    def close(self) -> None:
        try:
            self.source.close()
        finally:
            self.world.close()
            if self.camera is not None:
                self.camera.close()
