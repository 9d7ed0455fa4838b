"""Training on several GPUs with rsl-rl's own ``torch.distributed`` mode, launched by ``torchrun``.

    torchrun --standalone --nproc_per_node=4 -m trainer.train --device cuda --run-dir runs/train4

rsl-rl 5.5's ``OnPolicyRunner`` reads ``WORLD_SIZE`` (> 1 switches the mode on), ``LOCAL_RANK`` and ``RANK`` from the
environment (torchrun sets them, with ``MASTER_ADDR`` / ``MASTER_PORT``), calls
``torch.distributed.init_process_group(backend="nccl")`` (hard-coded: there is no CPU multi-process mode) and
refuses any device but ``cuda:<LOCAL_RANK>``. Rank 0 broadcasts its weights at the start, gradients and the
observation normaliser's statistics are all-reduced, and rank 0 alone logs and saves.

What this module adds for the curriculum runner (``trainer.runner``): each rank's device (``rank_device``),
seed (``rank_seed``: rank 0 keeps the run's seed, so a one-process run is unchanged), wind-server endpoint
(``rank_endpoint``: one server per rank, port + LOCAL_RANK) and log folder (``rank_run_dir``), and ``RankSync``,
the collectives that keep the ranks in step: the curriculum advances on the episodes of all ranks (summed), and
a stop (Ctrl-C, ``--max-minutes``, a phase change) on any rank stops every rank after the same iteration.
Nothing here imports torch at module level.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol.device import DeviceError, device_problem, resolve_device

RANK_SEED_STRIDE = 1_000_000
"""Rank r trains on seed + r x this: beyond the iterations a run adds to its seed (the env of a resumed run is
seeded ``seed + iteration``), so no two ranks draw the same layouts."""
_PORT = re.compile(r"^(?P<head>[a-z]+/.+):(?P<port>\d+)(?P<tail>[?#].*)?$")


@dataclass(frozen=True)
class RankInfo:
    """This process's place in a torchrun job: ``world_size`` processes, global ``rank``, ``local_rank`` on its
    machine. One process (no torchrun): 1, 0, 0."""

    world_size: int = 1
    rank: int = 0
    local_rank: int = 0

    def __post_init__(self) -> None:
        if self.world_size < 1 or not 0 <= self.rank < self.world_size or not 0 <= self.local_rank < self.world_size:
            raise ValueError(f"RankInfo: need WORLD_SIZE >= 1 and 0 <= RANK, LOCAL_RANK < WORLD_SIZE; got "
                             f"WORLD_SIZE={self.world_size}, RANK={self.rank}, LOCAL_RANK={self.local_rank} (set by "
                             "torchrun; unset them for a one-process run)")

    @staticmethod
    def from_env(env: Mapping[str, str] | None = None) -> "RankInfo":
        """The variables rsl-rl reads (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``); defaults 1, 0, 0."""
        env = os.environ if env is None else env
        values = {}
        for name, default in (("WORLD_SIZE", 1), ("RANK", 0), ("LOCAL_RANK", 0)):
            text = env.get(name, "").strip()
            if text and not text.isdigit():
                raise ValueError(f"environment variable {name}={text!r}: expected an integer >= 0 (torchrun sets "
                                 "it); unset it for a one-process run")
            values[name] = int(text) if text else default
        return RankInfo(values["WORLD_SIZE"], values["RANK"], values["LOCAL_RANK"])

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        """Rank 0: the one that logs and saves."""
        return self.rank == 0


def rank_device(spec: str, info: RankInfo, flag: str = "--device", gpus: int | Callable[[], int] | None = None
                ) -> str:
    """The learner's device for ``--device spec`` on this rank: ``resolve_device(spec)`` in one process; under
    torchrun always ``cuda:<LOCAL_RANK>`` (what rsl-rl demands), so ``auto`` / ``cuda`` map there and ``cpu`` or
    another index is refused with one line."""
    if not info.distributed:
        return resolve_device(spec, flag, gpus)
    problem = device_problem(spec)
    if problem is not None:
        raise DeviceError(f"{flag} {spec!r}: expected {problem}")
    own = f"cuda:{info.local_rank}"
    spec = spec.strip().lower()
    if spec == "cpu":
        raise DeviceError(f"{flag} cpu: WORLD_SIZE={info.world_size} (torchrun): rsl-rl trains one GPU per rank over "
                          "NCCL and has no CPU multi-process mode; use --device cuda, or run without torchrun")
    if spec.startswith("cuda:") and spec != own:
        raise DeviceError(f"{flag} {spec}: under torchrun rank {info.rank} trains on {own} (LOCAL_RANK="
                          f"{info.local_rank}), as rsl-rl requires; use --device cuda (each rank its own GPU)")
    return resolve_device(own, flag, gpus)


def rank_seed(seed: int, info: RankInfo) -> int:
    """The seed rank ``info.rank`` trains with (rank 0: ``seed`` itself), within [0, 2**32)."""
    return (int(seed) + RANK_SEED_STRIDE * info.rank) % 2**32


def rank_endpoint(endpoint: str, info: RankInfo) -> str:
    """The wind-server endpoint of this rank: each rank starts (or finds) its own server, at port + LOCAL_RANK
    (``tcp/127.0.0.1:7447`` -> ``:7448`` on local rank 1), a socket path with ``.rankN`` appended. Unchanged in
    one process."""
    if not info.distributed or info.local_rank == 0:
        return endpoint
    m = _PORT.match(endpoint.strip())
    if m:
        port = int(m["port"]) + info.local_rank
        if port > 65535:
            raise ValueError(f"--wind-endpoint {endpoint}: port + LOCAL_RANK {info.local_rank} passes 65535; choose "
                             "a lower port")
        return f"{m['head']}:{port}{m['tail'] or ''}"
    return f"{endpoint.strip()}.rank{info.local_rank}"


def rank_run_dir(run_dir: str | os.PathLike, info: RankInfo) -> Path:
    """Where this rank writes its own logs: the run directory on rank 0 (which also saves the checkpoints),
    ``RUN/ranks/rankN`` on the others (they load rank 0's checkpoints and never write one)."""
    return Path(run_dir) if info.main else Path(run_dir) / "ranks" / f"rank{info.rank}"


class RankSync:
    """The collectives the curriculum runner needs, over the default process group (rsl-rl's NCCL group, or any
    group a test set up); every method is a plain pass-through in one process."""

    def __init__(self, info: RankInfo, device: str = "cpu") -> None:
        self.info = info
        self.device = device

    @property
    def active(self) -> bool:
        if not self.info.distributed:
            return False
        import torch.distributed as dist

        return bool(dist.is_available() and dist.is_initialized())

    def sum_ints(self, *values: int) -> tuple[int, ...]:
        """The sums over all ranks of each value (e.g. successes and episodes of an iteration)."""
        if not self.active:
            return tuple(int(v) for v in values)
        import torch
        import torch.distributed as dist

        t = torch.tensor([int(v) for v in values], dtype=torch.int64, device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        return tuple(int(v) for v in t.tolist())

    def any(self, flag: bool) -> bool:
        """True on every rank when ``flag`` is True on at least one (a stop that all ranks take together)."""
        return bool(self.sum_ints(1 if flag else 0)[0] > 0)

    def barrier(self) -> None:
        """Wait for every rank (e.g. until rank 0 has written the checkpoint the others load next)."""
        if self.active:
            import torch.distributed as dist

            dist.barrier()


def describe(info: RankInfo, device: str) -> dict[str, Any]:
    """What the run's header and JSON record about this process's place."""
    return {"world_size": info.world_size, "rank": info.rank, "local_rank": info.local_rank, "device": device}
