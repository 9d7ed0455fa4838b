"""``CurriculumRunner``: rsl-rl's ``OnPolicyRunner`` with the curriculum, atomic checkpoints, resume, Ctrl-C,
wind-wait logging and a tqdm progress bar.

The iteration body is the upstream ``OnPolicyRunner.learn`` (rollout under ``inference_mode`` -> returns ->
``alg.update()`` -> ``logger.log``) with, around it: the phase's task and learning rate set before the rollout,
episode outcomes counted from ``extras``, ``transfer.wait_s_total`` deltas, extra TensorBoard scalars
(``Curriculum/*``, ``Wind/wait_s``, ``Metrics/*_rate``), the curriculum advanced after the update.
rsl-rl's own console block goes to ``<run_dir>/train_log.txt`` (the console shows the tqdm bar instead).

Iteration numbering: ``current_learning_iteration`` is the NEXT iteration to run; a checkpoint written after
iteration ``i`` stores ``iter = i + 1``, so ``--resume`` continues at ``i + 1`` (no off-by-one re-run).

Devices: the learner (rsl-rl's PPO, the DAgger update, the policy acting in the rollout) runs on ``device``
(``cpu`` or ``cuda:N``); the simulator's tensors stay on the CPU and cross at ``env.step``. Under torchrun
(rsl-rl's multi-GPU mode, trainer/distributed.py) rank 0 broadcasts its weights at the start of ``train``, the
curriculum advances on the episodes of all ranks, a stop on one rank stops all after the same iteration, and
rank 0 alone saves; the overlapped update is single-process only (its update thread's all-reduces would
interleave with the main thread's).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import check_nan
from tqdm import tqdm

from sim_server.config import TaskConfig
from trainer.checkpoint import read_checkpoint
from trainer.checkpoint_peek import LATEST
from trainer.config import TrainConfig, save_json_atomic
from trainer.curriculum import Curriculum
from trainer.outcomes import OutcomeCounter


def snapshot_name(iteration: int) -> str:
    """File name of the checkpoint kept after ``iteration`` (``TrainConfig.snapshot_iterations``)."""
    return f"it{iteration:04d}.pt"


class StopRequested:
    """SIGINT / SIGTERM latch: the first Ctrl-C (or a SIGTERM, e.g. ``docker stop`` or ``scripts/up.sh`` passing on
    a Ctrl-C) asks the loop to stop after the current iteration and save a checkpoint; a second one raises."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.flag = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> "StopRequested":
        def handler(signum: int, frame: Any) -> None:
            if self.flag:
                raise KeyboardInterrupt
            self.flag = True
            name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
            tqdm.write(f"{name}: finishing this iteration, saving a checkpoint, then stopping "
                       "(Ctrl-C again to stop at once).")
        for sig in self.SIGNALS:
            try:
                self._old[sig] = signal.signal(sig, handler)
            except ValueError:  # not in the main thread (e.g. under some test runners): no latch
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


class CurriculumRunner(OnPolicyRunner):
    """OnPolicyRunner + curriculum. ``set_task(TaskConfig)`` is forwarded to the env by ``apply_task``."""

    current_learning_iteration: int     # set by OnPolicyRunner (untyped); the NEXT iteration to run

    def __init__(self, env: Any, cfg: TrainConfig, run_dir: str | os.PathLike, device: str = "cpu",
                 apply_task: Callable[[TaskConfig], None] | None = None,
                 wind_wait_s: Callable[[], float] | None = None, extra_json: dict[str, Any] | None = None) -> None:
        self.train_config = cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with open(self.run_dir / "train_log.txt", "a", encoding="utf-8") as f, contextlib.redirect_stdout(f):
            super().__init__(env, cfg.to_rsl(), log_dir=str(self.run_dir), device=device)   # prints the networks
        from trainer.distributed import RankInfo, RankSync

        self.rank = RankInfo(self.gpu_world_size, self.gpu_global_rank, self.gpu_local_rank)
        self.sync = RankSync(self.rank, device)
        if self.rank.distributed and cfg.overlap_update:
            raise ValueError(f"overlap_update under torchrun (WORLD_SIZE={self.rank.world_size}): the update "
                             "thread's all-reduces would interleave with the main thread's; pass --no-overlap-update")
        self._broadcast_done = False
        self.curriculum = Curriculum(cfg.curriculum)
        self.apply_task = apply_task
        self.wind_wait_s = wind_wait_s or (lambda: 0.0)
        self.extra_json = extra_json or {}
        self.outcomes = OutcomeCounter()
        self.last_metrics: dict[str, float] = {}
        self._writer_ready = False
        self.dagger: Any = None
        self._handed_over = False
        self.overlap: Any = None          # trainer.overlap.OverlappedUpdate once an overlapped iteration ran
        self._lr = float(cfg.ppo.learning_rate)

    # ---- checkpoints -----------------------------------------------------------------------------------------
    def checkpoint_infos(self) -> dict[str, Any]:
        return {"curriculum": self.curriculum.state_dict(), "train_config": self.train_config.to_json_dict(),
                "metrics": {k: (None if isinstance(v, float) and math.isnan(v) else v)
                            for k, v in self.last_metrics.items()}, **self.extra_json}

    def save(self, path: str, infos: dict | None = None) -> None:
        """Atomic save (tmp + os.replace) of the model + ``<path>.json`` (config, curriculum, last metrics)."""
        self.finish_update()
        infos = self.checkpoint_infos() if infos is None else infos
        path = str(path)
        tmp = path + ".tmp"
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = infos
        with open(tmp, "wb") as f:       # one file holds everything a resume needs; never half-written
            torch.save(saved, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        save_json_atomic(Path(path).with_suffix(".json"), {"iteration": self.current_learning_iteration, **infos})

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict:
        """rsl-rl's ``OnPolicyRunner.load`` with ``torch.load(weights_only=True)`` (trainer/checkpoint.py)."""
        self.finish_update()
        loaded = read_checkpoint(path, map_location or self.device)   # a GPU run's checkpoint loads anywhere
        if self.alg.load(loaded, load_cfg, strict):
            self.current_learning_iteration = int(loaded["iter"])
        infos = loaded.get("infos") or {}
        if infos and "curriculum" in infos:
            self.curriculum.load_state_dict(infos["curriculum"])
        return infos

    # ---- one iteration: DAgger (the first ``imitation.iterations``) or PPO ------------------------------------
    def _iterate(self, obs: Any, it: int) -> tuple[Any, float, float, dict[str, float]]:
        """Rollout + update of iteration ``it``; returns (obs, collect_s, learn_s, loss dict)."""
        cfg = self.train_config
        if it < cfg.imitation.iterations:
            if self.dagger is None:
                from trainer.imitation import DaggerLearner

                self.dagger = DaggerLearner(self.env, self.alg, cfg, seed=cfg.seed + it)
            return self.dagger.iteration(obs, it, self.outcomes, self.logger)
        if it == cfg.imitation.iterations and cfg.imitation.iterations > 0 and not self._handed_over:
            from trainer.imitation import DaggerLearner

            DaggerLearner.hand_over_std(self.alg, cfg.imitation.std_after)
            self._handed_over = True
        if cfg.overlap_update:
            return self._iterate_overlapped(obs)
        t0 = time.time()
        obs = self._rollout(self.alg, obs)
        collect_s = time.time() - t0
        t1 = time.time()
        loss = self.alg.update()
        return obs, collect_s, time.time() - t1, loss

    def _rollout(self, alg: Any, obs: Any) -> Any:
        """``num_steps_per_env`` steps acted and recorded by ``alg`` (the learner, or the overlap's behaviour
        copy), then its returns; outcomes and rsl-rl's episode statistics are counted."""
        with torch.inference_mode():
            for _ in range(self.train_config.num_steps_per_env):
                actions = alg.act(obs)
                obs, rewards, dones, extras = self.env.step(actions.to(self.env.device))
                check_nan(obs, rewards, dones)
                obs, rewards, dones = obs.to(self.device), rewards.to(self.device), dones.to(self.device)
                alg.process_env_step(obs, rewards, dones, extras)
                self.logger.process_env_step(rewards, dones, extras, None)
                self.outcomes.add(dones, extras)
            alg.compute_returns(obs)
        return obs

    def _iterate_overlapped(self, obs: Any) -> tuple[Any, float, float, dict[str, float]]:
        """trainer/overlap.py: roll out with the behaviour copy while the previous update runs, then start this
        rollout's update. ``learn_s`` is the wait for the previous update; the loss is that update's."""
        if self.overlap is None:
            from trainer.overlap import OverlappedUpdate

            def build() -> Any:
                rsl = self.train_config.to_rsl()
                rsl["multi_gpu"] = self.cfg.get("multi_gpu")
                # its random initial weights are overwritten by sync(); forking keeps the global RNG stream (action
                # samples, mini-batch order) the same as without the overlap
                with open(self.run_dir / "train_log.txt", "a", encoding="utf-8") as f, \
                        contextlib.redirect_stdout(f), torch.random.fork_rng():
                    return type(self.alg).construct_algorithm(obs, self.env, rsl, self.device)   # prints the nets

            self.overlap = OverlappedUpdate(self.alg, build)
        ov = self.overlap
        if not ov.pending:
            ov.sync()          # first iteration of a train() call, or after a checkpoint: the newest weights
        t0 = time.time()
        obs = self._rollout(ov.behaviour, obs)
        collect_s = time.time() - t0
        t1 = time.time()
        ov.finish()
        ov.start(self._lr)
        return obs, collect_s, time.time() - t1, ov.pop_loss()

    def _acting_alg(self) -> Any:
        """The PPO whose policy flies the rollouts: the overlap's behaviour copy while an update runs."""
        return self.overlap.behaviour if self.overlap is not None and self.overlap.pending else self.alg

    def finish_update(self) -> None:
        """Wait for an overlapped update in flight (no-op otherwise): the learner's weights are then final."""
        if self.overlap is not None:
            self.overlap.finish()

    # ---- the loop --------------------------------------------------------------------------------------------
    def train(self, num_iterations: int, stop: StopRequested | None = None, progress: bool = True,
              should_stop: Callable[[], bool] | None = None) -> int:
        """Run up to ``num_iterations`` iterations (fewer on Ctrl-C or when ``should_stop()`` turns True after an
        iteration); saves every ``save_every`` and at the end. Returns the number of iterations run."""
        cfg = self.train_config
        stop = stop or StopRequested()
        if not self._writer_ready:
            with open(self.run_dir / "train_log.txt", "a", encoding="utf-8") as f, contextlib.redirect_stdout(f):
                self.logger.init_logging_writer()    # rsl-rl's "Storing git diff ..." goes to the log
            self._writer_ready = True
        writer = self.logger.writer
        obs = self.env.get_observations().to(self.device)
        self.alg.train_mode()
        if self.is_distributed and not self._broadcast_done:    # as OnPolicyRunner.learn: rank 0's weights
            self.alg.broadcast_parameters()
            self._broadcast_done = True
        start_it = self.current_learning_iteration
        total_it = start_it + num_iterations
        log_path = self.run_dir / "train_log.txt"
        bar = tqdm(total=num_iterations, desc="train", unit="it", disable=not progress, dynamic_ncols=True)
        done = 0
        try:
            for it in range(start_it, total_it):
                task = self.curriculum.task()
                if self.apply_task is not None:
                    self.apply_task(task)
                lr = self.curriculum.learning_rate()
                self._lr = lr
                if self.overlap is None or not self.overlap.pending:   # else set when this iteration's update starts
                    self.alg.learning_rate = lr
                    for group in self.alg.optimizer.param_groups:
                        group["lr"] = lr
                wait0 = self.wind_wait_s()
                self.outcomes.reset()
                obs, collect_s, learn_s, loss = self._iterate(obs, it)
                wait_s = self.wind_wait_s() - wait0
                self.current_learning_iteration = it + 1
                phase = self.curriculum.phase
                with open(log_path, "a", encoding="utf-8") as f, contextlib.redirect_stdout(f):
                    print(f"[phase {phase} task {task.wind_mode} lr {lr:.2e} wind_wait_s {wait_s:.3f}]")
                    self.logger.log(it=it, start_it=start_it, total_it=total_it, collect_time=collect_s,
                                    learn_time=learn_s, loss_dict=loss, learning_rate=lr,
                                    action_std=self._acting_alg().get_policy().output_std, rnd_weight=None)
                o = self.outcomes
                advanced = self.curriculum.end_iteration(it, *self.sync.sum_ints(o.success, o.episodes))
                m = {"iteration": it, "phase": phase, "lr": lr, "wind_wait_s": wait_s, "collect_s": collect_s,
                     "learn_s": learn_s, "episodes": o.episodes, **o.rates(),
                     "window_success_rate": self.curriculum.success_rate,
                     "mean_reward": _mean(self.logger.rewbuffer), "samples_per_s":
                         cfg.num_envs * cfg.num_steps_per_env / max(collect_s + learn_s, 1e-9),
                     "shield": bool(cfg.shield.enabled)}
                self.last_metrics = m
                if writer is not None:
                    writer.add_scalar("Curriculum/phase", phase, it)
                    writer.add_scalar("Curriculum/window_success_rate", _nan0(m["window_success_rate"]), it)
                    writer.add_scalar("Wind/wait_s", wait_s, it)
                    writer.add_scalar("Wind/wait_frac", wait_s / max(collect_s, 1e-9), it)
                with open(self.run_dir / "metrics.jsonl", "a", encoding="utf-8") as f:
                    f.write(_json_line(m) + "\n")
                if advanced:
                    h = self.curriculum.history[-1]
                    tqdm.write(f"curriculum: phase {h['from_phase']} -> {h['to_phase']} at iteration {it} "
                               f"(success {h['success_rate']:.2f} >= {h['threshold']:.2f})")
                    with open(log_path, "a", encoding="utf-8") as f:
                        f.write(f"CURRICULUM ADVANCE {h}\n")
                done += 1
                bar.update(1)
                bar.set_postfix_str(
                    f"{_stage(it, cfg, loss)} phase={phase} "
                    f"reward={_nan0(m['mean_reward']):.1f} success={_nan0(m['success_rate']):.2f} "
                    f"window={_nan0(m['window_success_rate']):.2f} wind_wait={wait_s:.2f}s "
                    f"samples/s={m['samples_per_s']:.0f}")
                if (it + 1) % cfg.save_every == 0 and self.rank.main:
                    self.save(str(self.run_dir / LATEST))
                if it + 1 in cfg.snapshot_iterations and self.rank.main:
                    self.save(str(self.run_dir / snapshot_name(it + 1)))
                if self.sync.any(stop.flag or (should_stop is not None and should_stop())):
                    break
        finally:
            bar.close()
            self.finish_update()
            if done and self.rank.main:
                self.save(str(self.run_dir / LATEST))
            if writer is not None:
                writer.flush()
        self.sync.barrier()      # (not after an error) the other ranks load this checkpoint next: a phase change
        return done


def _stage(it: int, cfg: TrainConfig, loss: dict[str, float]) -> str:
    """The bar's stage field: ``ppo``, or ``dagger(planner=B)`` with B the share of episodes the planner flies."""
    if it >= cfg.imitation.iterations:
        return "ppo"
    return f"dagger(planner={float(loss.get('beta', 0.0)):.2f})"


def _mean(xs: Any) -> float:
    xs = list(xs)
    return sum(xs) / len(xs) if xs else float("nan")


def _nan0(x: float) -> float:
    return 0.0 if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _json_line(d: dict[str, Any]) -> str:
    import json
    return json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()})
