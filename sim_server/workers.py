"""Worker processes for DistrictVecEnv (``SimConfig.workers > 1``): each runs a DistrictCore (its own PyBullet
world) for a contiguous slice of the envs; one batched pipe message per step and worker.

pybullet holds the GIL, so threads do not help; processes do (measured in benchmarks/sim_speed.py). Each worker
auto-resets its finished envs itself and returns the new first observations. Only local wind sources can be used
(NoWind, UniformWind, FieldFileWind are rebuilt in the worker); the protocol source needs ``workers=1``.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import replace
from typing import Any

import numpy as np

from sim_server.config import SimConfig, TaskConfig
from sim_server.privileged import PrivilegedState, Scene, scene_of, state_of
from sim_server.wind import FieldFileWind, NoWind, UniformWind, WindSource


def _worker(conn: Any, cfg: SimConfig, source: WindSource | None) -> None:
    from sim_server.core import DistrictCore

    core = DistrictCore(cfg, source)
    try:
        core.reset(np.arange(core.n))
        conn.send(("obs", core.observe(), core.steps.copy(), core.max_steps.copy(), state_of(core)))
        while True:
            msg = conn.recv()
            kind = msg[0]
            if kind == "step":
                rew, term, trunc, info = core.step(msg[1])
                done = term | trunc
                ids = np.nonzero(done)[0]
                summ = core.episode_summary(ids, info) if ids.size else None
                if ids.size:
                    core.reset(ids, allow_retry=True, timed_out=trunc)
                conn.send((core.observe(), rew, done, trunc, core.steps.copy(), summ, state_of(core)))
            elif kind == "set_task":
                core.set_task(msg[1])
                conn.send(("ok",))
            elif kind == "warm":
                conn.send(("ok", core.provider.warm()))
            elif kind == "set_steps":
                core.steps[:] = np.minimum(msg[1], core.max_steps - 1)
                conn.send(("ok",))
            elif kind == "scenes":
                conn.send(("ok", [scene_of(core, int(i)) for i in msg[1]]))
            elif kind == "close":
                break
            else:
                raise ValueError(f"worker: unknown message {kind!r}")
    finally:
        core.close()
        conn.close()


def _local_copy(source: WindSource | None) -> WindSource | None:
    if source is None or isinstance(source, (NoWind, UniformWind, FieldFileWind)):
        return source
    raise ValueError(f"SimConfig.workers > 1 supports only local wind sources (none, uniform, field); got "
                     f"{type(source).__name__}: use workers=1 with the protocol wind source")


class WorkerPool:
    """``n_workers`` processes over ``cfg.num_envs`` envs (slices as equal as possible)."""

    def __init__(self, cfg: SimConfig, source: WindSource | None, n_workers: int) -> None:
        src = _local_copy(source)
        n = cfg.num_envs
        n_workers = max(1, min(int(n_workers), n))
        bounds = np.linspace(0, n, n_workers + 1).round().astype(int)
        self.slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        ctx = mp.get_context("fork")
        self.conns, self.procs = [], []
        for k, sl in enumerate(self.slices):
            parent, child = ctx.Pipe()
            wcfg = replace(cfg, num_envs=sl.stop - sl.start, seed=cfg.seed + 7919 * k, workers=1)
            proc = ctx.Process(target=_worker, args=(child, wcfg, src), daemon=True, name=f"windsar-sim-{k}")
            proc.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(proc)
        first = [self._recv(c) for c in self.conns]
        self.obs = np.concatenate([f[1] for f in first])
        self.steps = np.concatenate([f[2] for f in first])
        self.max_steps = np.concatenate([f[3] for f in first])
        self.state = PrivilegedState.concat([f[4] for f in first])

    def _recv(self, conn: Any) -> Any:
        try:
            return conn.recv()
        except EOFError:
            raise RuntimeError("a simulator worker process died; see its traceback above") from None

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict | None]:
        for c, sl in zip(self.conns, self.slices):
            c.send(("step", actions[sl]))
        outs = [self._recv(c) for c in self.conns]
        obs = np.concatenate([o[0] for o in outs])
        rew = np.concatenate([o[1] for o in outs])
        done = np.concatenate([o[2] for o in outs])
        trunc = np.concatenate([o[3] for o in outs])
        self.steps = np.concatenate([o[4] for o in outs])
        summs = [o[5] for o in outs if o[5] is not None]
        summ = {k: np.concatenate([s[k] for s in summs]) for k in summs[0]} if summs else None
        self.state = PrivilegedState.concat([o[6] for o in outs])
        return obs, rew, done, trunc, summ

    def scenes(self, env_ids: np.ndarray) -> list[Scene]:
        """The scenes of global ``env_ids`` (asked from the workers that own them), in the order given."""
        ids = np.asarray(env_ids, np.int64)
        owner = [next(k for k, sl in enumerate(self.slices) if sl.start <= i < sl.stop) for i in ids.tolist()]
        got: dict[int, Scene] = {}
        for k, (c, sl) in enumerate(zip(self.conns, self.slices)):
            mine = [int(i) for i, o in zip(ids.tolist(), owner) if o == k]
            if mine:
                c.send(("scenes", [i - sl.start for i in mine]))
                got.update(zip(mine, self._recv(c)[1]))
        return [got[int(i)] for i in ids.tolist()]

    def set_task(self, task: TaskConfig) -> None:
        for c in self.conns:
            c.send(("set_task", task))
        for c in self.conns:
            self._recv(c)

    def warm_layouts(self) -> None:
        for c in self.conns:
            c.send(("warm",))
        for c in self.conns:
            self._recv(c)

    def set_steps(self, steps: np.ndarray) -> None:
        for c, sl in zip(self.conns, self.slices):
            c.send(("set_steps", steps[sl]))
        for c in self.conns:
            self._recv(c)
        self.steps = np.minimum(steps, self.max_steps - 1)

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(("close",))
            except (BrokenPipeError, OSError):
                pass
        for proc in self.procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
        self.conns, self.procs = [], []
