"""Running many OpenFOAM cases: on this machine (a process pool) or as cluster jobs (submitit: a Slurm array).

    python -m wind_server.cfd generate --out D --seeds 2000:2400 --workers 2                 # this machine
    python -m wind_server.cfd generate --out D --seeds 2000:2400 --executor slurm \\
        --slurm-partition cpu --slurm-time-min 30 --slurm-parallelism 64                     # a Slurm cluster

Every executor runs the same function per case (``generate.generate_one``), so the data are the same whichever
ran them. Resumable: a case whose npz exists is skipped (the npz is written atomically, so a case killed mid-run
leaves none and runs again). A case that fails is recorded and the sweep goes on: ``<out>/sweep_log.jsonl``
gets one line per case and attempt (``seed``, ``status`` done | failed, ``wall_s``, ``error``, ``executor``,
``time``), whichever executor ran it.

``slurm`` submits one array job through submitit (``AutoExecutor(cluster="slurm")``: one task a case, one core
each, at most ``--slurm-parallelism`` at once; logs under ``<out>/submitit``) and waits for it; the login node
needs the project's venv on a shared filesystem, as submitit pickles the call. ``submitit-local`` runs the very
same path with submitit's local executor (each case its own process, all at once): for a dry run of the cluster
path on one machine and for the tests; use ``local`` to generate on one machine.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import CfdConfig
from .generate import generate_one
from .runner import CfdError, OpenFoamMissingError

EXECUTORS = ("local", "slurm", "submitit-local")
SWEEP_LOG = "sweep_log.jsonl"
CASE_ERRORS = (CfdError, RuntimeError, ValueError)


@dataclass(frozen=True)
class SweepConfig:
    """How the cases run. ``workers``: parallel cases of the ``local`` executor (one core each)."""

    executor: str = "local"
    workers: int = 1
    slurm_partition: str = ""            # "" = the cluster's default partition
    slurm_time_min: int = 60             # per case (a 128-cell URANS case: ~4 min a core on the development CPU)
    slurm_parallelism: int = 64          # array tasks running at once
    log_dir: str = ""                    # submitit's logs and pickles (default <out>/submitit)

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise ValueError(f"--executor {self.executor!r}: expected one of {EXECUTORS}")
        if self.workers < 1 or self.slurm_time_min < 1 or self.slurm_parallelism < 1:
            raise ValueError(f"SweepConfig: workers, slurm_time_min and slurm_parallelism must be >= 1; got {self}")


@dataclass(frozen=True)
class CaseJob:
    """The arguments of one ``generate_one`` call but the seed."""

    out: Path
    cfg: CfdConfig
    work: Path
    tag: str
    keep_case: bool = False
    kind: str = "random"

    def run(self, seed: int) -> dict[str, Any]:
        return generate_one(seed, self.out, self.cfg, self.work, self.tag, self.keep_case, self.kind)


def record(out: Path, entry: dict[str, Any]) -> None:
    """Append one case's outcome to ``<out>/sweep_log.jsonl`` (one line; appends of one line do not interleave)."""
    line = json.dumps({**entry, "time": time.strftime("%Y-%m-%dT%H:%M:%S")}) + "\n"
    with open(out / SWEEP_LOG, "a", encoding="utf-8") as f:
        f.write(line)


def run_sweep(seeds: Sequence[int], job: CaseJob, sweep: SweepConfig,
              on_done: Callable[[dict[str, Any]], None], on_fail: Callable[[int, Exception], None]) -> None:
    """Run ``job`` for every seed on ``sweep``'s executor; ``on_done(result)`` / ``on_fail(seed, error)`` for each
    case as it ends (both also go to the sweep log). A missing OpenFOAM install stops the sweep
    (``OpenFoamMissingError``); SIGTERM / Ctrl-C stop the running cases with their OpenFOAM tools."""

    def done(r: dict[str, Any]) -> None:
        record(job.out, {"seed": r["seed"], "status": r["status"], "wall_s": round(float(r["wall_s"]), 1),
                         "executor": sweep.executor})
        on_done(r)

    def failed(seed: int, e: Exception) -> None:
        record(job.out, {"seed": seed, "status": "failed", "error": str(e).splitlines()[0] if str(e) else repr(e),
                         "executor": sweep.executor})
        on_fail(seed, e)

    if sweep.executor == "local" and sweep.workers <= 1:
        for s in seeds:
            try:
                done(job.run(s))
            except OpenFoamMissingError:
                raise
            except CASE_ERRORS as e:
                failed(s, e)
    elif sweep.executor == "local":
        _run_pool(seeds, job, sweep.workers, done, failed)
    else:
        _run_submitit(seeds, job, sweep, done, failed)


def _run_pool(seeds: Sequence[int], job: CaseJob, workers: int, done: Callable[[dict[str, Any]], None],
              failed: Callable[[int, Exception], None]) -> None:
    # each worker leads its own process group (its OpenFOAM tools join it), so stopping is one killpg each
    pool = ProcessPoolExecutor(max_workers=workers, initializer=os.setpgrp)
    try:
        futs = {pool.submit(job.run, s): s for s in seeds}
        for f in as_completed(futs):
            try:
                done(f.result())
            except OpenFoamMissingError:
                raise
            except CASE_ERRORS as e:
                failed(futs[f], e)
    except BaseException:
        # SIGTERM / Ctrl-C / a missing install: drop the queued cases and stop the running ones with their
        # OpenFOAM tools, instead of working through the queue; an unfinished case leaves no npz (atomic writes)
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in multiprocessing.active_children():
            if proc.pid is None:
                continue
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
        raise
    pool.shutdown()


def _run_submitit(seeds: Sequence[int], job: CaseJob, sweep: SweepConfig, done: Callable[[dict[str, Any]], None],
                  failed: Callable[[int, Exception], None]) -> None:
    import submitit

    folder = Path(sweep.log_dir) if sweep.log_dir else job.out / "submitit"
    cluster = "slurm" if sweep.executor == "slurm" else "local"
    ex = submitit.AutoExecutor(folder=folder / "%j", cluster=cluster)
    params: dict[str, Any] = {"timeout_min": sweep.slurm_time_min, "cpus_per_task": 1, "name": "windsar-cfd",
                              "slurm_array_parallelism": sweep.slurm_parallelism}
    if sweep.slurm_partition:
        params["slurm_partition"] = sweep.slurm_partition
    ex.update_parameters(**params)
    jobs = ex.map_array(job.run, list(seeds))
    try:
        for seed, j in zip(seeds, jobs):
            try:
                done(j.result())
            except submitit.core.utils.FailedJobError as e:      # the case raised, or its job died / timed out
                if "OpenFoamMissingError" in str(e):
                    raise OpenFoamMissingError(str(e).splitlines()[-1]) from None
                failed(seed, RuntimeError(_last_line(str(e))))
            except CASE_ERRORS as e:
                failed(seed, e)
    except BaseException:
        for j in jobs:                       # stop what is still queued or running (scancel on Slurm)
            with contextlib.suppress(Exception):
                j.cancel(check=False)
        raise


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "Error" in ln]
    return (errors[-1] if errors else lines[-1] if lines else "the job failed")[:300]
