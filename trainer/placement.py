"""How many simulator worker processes a training run uses (``--sim-workers auto|N``, ``SimConfig.workers``).

The rule of ``auto`` (``auto_sim_workers``)::

    workers = max(1, min(cores - learner_threads - 1, num_envs // 16))

``cores``: the cores this process may run on (``os.sched_getaffinity``); ``learner_threads``: the torch threads of
the learner (``TrainConfig.torch_threads``); the ``- 1`` is the main process's own work beside them (the rollout
loop, the safety filter, the pipes to the workers); at least 16 envs per worker, because a step's pipe round
trip costs about as much as stepping a few envs. ``1`` means no worker process: the simulator runs in the
trainer's process.

Why: on the 2-core development machine the rule gives 1, which is what was measured best there
(``benchmarks.sim_speed``, results/sim_speed.json: 64 oracle envs step at 11.9 k/s with 2 workers against 17.3 k/s
in-process, 0.69x; 16 camera envs 1.09x, without a learner beside them; in training the learner takes one of the
two cores). More cores were not available to measure: on a larger machine the rule's count is what the formula
gives, untested (the GPU check, scripts/gpu_check.sh, measures training throughput with ``--sim-workers 1``
and ``auto`` side by side).

The wind service: ``SimConfig.workers > 1`` supports only local wind sources (still air, uniform, a field file:
sim_server/workers.py); the zenoh client of the wind service and the CFD pool live in the trainer's process, as
``trainer.evaluate`` refuses ``--workers > 1`` with the surrogate server. So the phases flown with wind (2-4, the
wind service or a CFD pool) always run one simulator process, whatever ``--sim-workers`` says; ``auto`` and
``N`` apply to the still-air phase 1. Nothing here imports torch.
"""

from __future__ import annotations

import argparse
import os

SIM_WORKERS_EXPECTED = "auto or an integer >= 1 (simulator processes)"
MIN_ENVS_PER_WORKER = 16


def sim_workers_problem(value: object) -> str | None:
    """None for ``auto`` or an integer >= 1 (as text or int), else what is expected."""
    if isinstance(value, bool):
        return SIM_WORKERS_EXPECTED
    if isinstance(value, int):
        return None if value >= 1 else SIM_WORKERS_EXPECTED
    text = str(value).strip().lower()
    if text == "auto" or (text.isdigit() and int(text) >= 1):
        return None
    return SIM_WORKERS_EXPECTED


def parse_sim_workers(text: str) -> str:
    """``argparse`` ``type=`` of ``--sim-workers``: ``"auto"`` or the count as text (``"2"``)."""
    if sim_workers_problem(text) is not None:
        raise argparse.ArgumentTypeError(f"expected {SIM_WORKERS_EXPECTED}, got {text!r}")
    return str(text).strip().lower()


def cores_available() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()`` where affinity is unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def auto_sim_workers(cores: int, learner_threads: int, num_envs: int) -> int:
    """The ``auto`` rule (module docstring): ``max(1, min(cores - learner_threads - 1, num_envs // 16))``."""
    spare = int(cores) - int(learner_threads) - 1
    return max(1, min(spare, int(num_envs) // MIN_ENVS_PER_WORKER))


def sim_workers_for(spec: str | int, *, num_envs: int, learner_threads: int, wind: bool,
                    cores: int | None = None) -> int:
    """The simulator processes of one env build: 1 when the phase flies wind (``wind``: the wind service or a CFD
    pool, which reach one process only), else ``auto``'s rule or ``N`` (at most one per env)."""
    problem = sim_workers_problem(spec)
    if problem is not None:
        raise ValueError(f"--sim-workers {spec!r}: expected {problem}")
    if wind:
        return 1
    if str(spec).strip().lower() == "auto":
        return auto_sim_workers(cores_available() if cores is None else cores, learner_threads, num_envs)
    return max(1, min(int(spec), int(num_envs)))


def describe_sim_workers(spec: str | int, num_envs: int, learner_threads: int, cores: int | None = None) -> str:
    """One line for the run's header: what phase 1 and the wind phases run on."""
    n = sim_workers_for(spec, num_envs=num_envs, learner_threads=learner_threads, wind=False, cores=cores)
    where = "in the trainer's process" if n == 1 else f"over {n} worker processes"
    c = cores_available() if cores is None else cores
    return (f"simulator: phase 1 {where} (--sim-workers {spec}; {c} cores, {learner_threads} learner thread(s)); "
            "the wind phases in the trainer's process (the wind service reaches one process)")
