"""The wind service: one replica answering ``SolveRequest`` / ``PrefetchRequest`` / ``HealthRequest`` over zenoh.

Threads: a ``QueryableServer`` thread serves ``windsar/wind/solve/<id>`` and never runs the model: it answers
from memory or hands the case to the compute worker (a ``Deferred`` reply); ONE compute worker thread runs every
backend call (the model never runs twice at once); another ``QueryableServer`` serves ``windsar/wind/health/<id>``
(answers while a batch computes).

Batching: the worker takes every queued case at once (urgent ones first, then background prefetches; at most
``max_batch``), after waiting ``batch_window_ms`` from the first arrival for the rest of a burst (N envs send their
requests within a fraction of a millisecond). Cases are grouped by (grid n, include_p), ONE backend call per group.

Memory slot (paper Fig. 2b, the "Python memory space"): one slot per ``(client_id, env_slot)`` holding the last
prefetched layout and, once computed, its field. A ``PrefetchRequest(epoch=k+1, collect_epoch=k)``:
1. replies at once with the slot's field for epoch k; if it is still computing, the reply follows as soon as it is
   done (the simulator waits, and its transfer counts the wait); ``ErrorReply(no_slot)`` if the slot holds no
   epoch k (restart, eviction, never primed): the client then does a blocking solve;
2. stores epoch k+1 in the slot and queues it for background compute, while the simulator flies epoch k.
At most ``max_slots`` slots are kept (least recently used evicted, which the client sees as ``no_slot``).
"""
from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import zenoh

from protocol import keys
from protocol.layout import Layout, WindCondition
from protocol.schemas import (
    ErrorCode,
    ErrorReply,
    HealthReply,
    HealthRequest,
    PrefetchAck,
    PrefetchRequest,
    SolveRequest,
    WindField,
    WindFieldReply,
)
from protocol.server import Deferred, QueryableServer
from wind_server.backends import Backend

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ServiceConfig:
    """replica_id: key chunk of this replica; max_batch: cases per backend call; max_slots: prefetch slots kept;
    max_bytes: largest request payload decoded (bytes); batch_window_ms: wait after a first urgent case for a
    burst; background_settle_ms: quiet time before a background (prefetch) batch starts (at most 5x);
    max_batch_ms: time budget of one backend call while several clients have work queued: a batch then holds at
    most this many ms of cases at the measured cost per case, so that a request arriving behind another client's
    burst waits about one budget, not a whole 64-case batch (a single client keeps whole batches; 0 = off).
    Batches are filled round-robin over the clients that queued work (``_fair_pick``)."""

    replica_id: str = "wind0"
    max_batch: int = 64
    max_slots: int = 512
    max_bytes: int = 1 << 20
    batch_window_ms: float = 2.0
    background_settle_ms: float = 2.0
    max_batch_ms: float = 250.0
    max_queue: int = 4096               # cases waiting; a SolveRequest beyond it is answered "busy"
    expire_s: float = 60.0              # a solve waiting longer is dropped (its querier has given up: clients
                                        # time out after 10-30 s) and answered "busy"


@dataclass(eq=False)
class _Job:
    """One case to compute; ``waiters`` are (Deferred, request, epoch) answered with the result."""

    layout: Layout
    wind: WindCondition
    n: int
    include_p: bool
    client_id: str = ""
    t_urgent: float = 0.0               # time.monotonic() when a querier started waiting for it
    result: WindField | None = None
    error: str = ""
    done: bool = False
    cancelled: bool = False
    waiters: list = field(default_factory=list)


@dataclass(eq=False)
class _Slot:
    epoch: int
    job: _Job


class WindService:
    """Serve ``backend`` on ``session`` as replica ``cfg.replica_id``; ``close()`` undeclares everything."""

    def __init__(self, session: zenoh.Session, backend: Backend, cfg: ServiceConfig | None = None) -> None:
        self.session, self.backend, self.cfg = session, backend, cfg or ServiceConfig()
        rid = keys.validate_replica_id(self.cfg.replica_id)
        self._slots: OrderedDict[tuple[str, int], _Slot] = OrderedDict()
        self._urgent: deque[_Job] = deque()
        self._background: deque[_Job] = deque()
        self._cv = threading.Condition()
        self._stopping = False
        self._t0 = time.monotonic()
        self.compute_batches = 0
        self._last_batch_ms = 20.0 * self.cfg.batch_window_ms  # until measured: the full window
        self._ms_per_case = 0.0                                  # measured cost of one case in a backend call
        self._worker = threading.Thread(target=self._work, name=f"wind-compute-{rid}", daemon=True)
        self._worker.start()
        self.solver = QueryableServer(session, keys.solve_key(rid), self._handle, accept=(SolveRequest,
                                      PrefetchRequest), max_batch=1024, max_bytes=self.cfg.max_bytes,
                                      replica_id=rid, name=f"wind-solve-{rid}")
        self.health = QueryableServer(session, keys.health_key(rid), self._health, accept=(HealthRequest,),
                                      max_bytes=4096, replica_id=rid, name=f"wind-health-{rid}")
        self._token = session.liveliness().declare_token(keys.replica_key(rid))

    # ------------------------------------------------------------------ compute worker
    def _take(self) -> list[_Job] | None:
        """Block until cases are queued (then wait the batch window), return up to max_batch; None on stop."""
        with self._cv:
            while not (self._urgent or self._background or self._stopping):
                self._cv.wait()
            if self._stopping:
                return None
            # Batch window: urgent cases wait for more at most min(batch_window_ms, 5 % of the last backend
            # call): merging is worth it for a 100 ms model, not for a 0.3 ms one. Background prefetches (never
            # urgent: the simulator is flying) wait until no case arrived for background_settle_ms (capped at
            # 5x), so that a burst of N env exchanges becomes one backend call even on a loaded machine.
            urgent_window_s = min(self.cfg.batch_window_ms, 0.05 * self._last_batch_ms) / 1e3
            t_start = time.monotonic()
            while len(self._urgent) + len(self._background) < self.cfg.max_batch and not self._stopping:
                seen = len(self._urgent) + len(self._background)
                if self._urgent:
                    left = t_start + urgent_window_s - time.monotonic()
                else:
                    left = min(self.cfg.background_settle_ms / 1e3,
                               t_start + 5 * self.cfg.background_settle_ms / 1e3 - time.monotonic())
                if left <= 0:
                    break
                self._cv.wait(left)
                if not self._urgent and len(self._urgent) + len(self._background) == seen:
                    break  # quiet for a whole settle interval
            cap = self.cfg.max_batch
            if self._ms_per_case > 0 and self.cfg.max_batch_ms > 0 and self._contended():
                cap = max(1, min(cap, int(self.cfg.max_batch_ms / self._ms_per_case)))
            jobs = self._fair_pick(self._urgent, cap)
            jobs += self._fair_pick(self._background, cap - len(jobs))
            return jobs

    def _contended(self) -> bool:
        """More than one client has work queued (caller holds self._cv): only then are batches cut to the time
        budget; a single client (a training run) keeps whole batches."""
        first: str | None = None
        for q in (self._urgent, self._background):
            for j in q:
                if first is None:
                    first = j.client_id
                elif j.client_id != first:
                    return True
        return False

    @staticmethod
    def _fair_pick(q: deque[_Job], k: int) -> list[_Job]:
        """Up to ``k`` live jobs of ``q``, taken round-robin over the clients that queued them (oldest first within
        a client), so that one client's burst cannot push another client's request to the back of the queue;
        the rest stay queued in their order. Dead jobs (done, or cancelled with nobody waiting) are dropped."""
        if k <= 0 or not q:
            return []
        per: OrderedDict[str, deque[_Job]] = OrderedDict()
        for j in q:
            if not j.done and not (j.cancelled and not j.waiters):
                per.setdefault(j.client_id, deque()).append(j)
        picked: list[_Job] = []
        while len(picked) < k and per:
            for cid in list(per):
                picked.append(per[cid].popleft())
                if not per[cid]:
                    del per[cid]
                if len(picked) == k:
                    break
        chosen = set(map(id, picked))
        rest = [j for j in q if id(j) not in chosen and not j.done and not (j.cancelled and not j.waiters)]
        q.clear()
        q.extend(rest)
        return picked

    def _expire(self) -> None:
        """Drop urgent jobs whose queriers have waited longer than ``expire_s`` (they are gone: a client gives up
        after its timeout) and answer them "busy", instead of computing for nobody."""
        now = time.monotonic()
        gone: list[_Job] = []
        with self._cv:
            if self._urgent and now - self._urgent[0].t_urgent > self.cfg.expire_s:
                keep: deque[_Job] = deque()
                for j in self._urgent:
                    (gone if not j.done and now - j.t_urgent > self.cfg.expire_s else keep).append(j)
                self._urgent = keep
                for j in gone:
                    j.done, j.error = True, "expired"
        for j in gone:
            waiters, j.waiters = j.waiters, []
            for d, req, _ in waiters:
                d.resolve(ErrorReply(ErrorCode.BUSY, f"the case waited more than {self.cfg.expire_s:g} s in the "
                                     "queue and was dropped; retry", req.request_id, self.cfg.replica_id))

    def _work(self) -> None:
        while True:
            self._expire()
            jobs = self._take()
            if jobs is None:
                return
            if jobs:
                self._run_jobs(jobs)

    def _run_jobs(self, jobs: Sequence[_Job]) -> None:
        groups: dict[tuple[int, bool], list[_Job]] = {}
        for j in jobs:
            groups.setdefault((j.n, j.include_p), []).append(j)
        for (n, include_p), group in groups.items():
            t0 = time.perf_counter()
            try:
                fields = self.backend.compute([j.layout for j in group], [j.wind for j in group], n, include_p)
                if len(fields) != len(group):
                    raise RuntimeError(f"backend returned {len(fields)} fields for {len(group)} cases")
                for fld in fields:        # the server checks its own output before anyone sees it
                    if fld.ux.shape != (n, n) or fld.uy.shape != (n, n):
                        raise RuntimeError(f"backend returned a {fld.ux.shape} field for a {n} x {n} request")
                    if not (np.isfinite(fld.ux).all() and np.isfinite(fld.uy).all()):
                        raise RuntimeError("backend returned NaN or infinite velocities (extreme input?)")
                results: list[tuple[WindField | None, str]] = [(f, "") for f in fields]
            except Exception as e:  # noqa: BLE001 - a model failure is answered as model_error; we stay up
                log.exception("backend %s failed on a batch of %d", self.backend.name, len(group))
                results = [(None, f"{self.backend.name} failed: {type(e).__name__}: {e}")] * len(group)
            self.compute_batches += 1
            self._last_batch_ms = 1e3 * (time.perf_counter() - t0)
            if len(group) >= 4:      # a singleton's cost per case overstates a batch's
                self._ms_per_case = self._last_batch_ms / len(group)
            for j, (f, err) in zip(group, results):
                with self._cv:
                    j.result, j.error, j.done = f, err, True
                    waiters, j.waiters = j.waiters, []
                for d, req, epoch in waiters:
                    d.resolve(self._answer(req, epoch, j))

    # ------------------------------------------------------------------ requests (solve thread)
    def _answer(self, req: SolveRequest | PrefetchRequest, epoch: int, job: _Job) -> WindFieldReply | ErrorReply:
        if job.result is None:
            code = ErrorCode.BUSY if job.error == "expired" else ErrorCode.MODEL_ERROR
            return ErrorReply(code, job.error, req.request_id, self.cfg.replica_id)
        f = job.result
        return WindFieldReply(req.request_id, req.env_slot, epoch, f.n, f.dx_m, f.ux, f.uy,
                              f.p if req.include_p else None, f.model, f.compute_ms, self.cfg.replica_id)

    def _check(self, req: SolveRequest | PrefetchRequest) -> ErrorReply | None:
        rid = self.cfg.replica_id
        if req.model not in (self.backend.name, "any"):
            return ErrorReply(ErrorCode.UNKNOWN_MODEL, f"this replica serves model {self.backend.name!r}, not "
                              f"{req.model!r}; ask for {self.backend.name!r} or 'any', or start a replica with "
                              f"--model {req.model}", req.request_id, rid)
        if not self.backend.supports_n(req.n):
            return ErrorReply(ErrorCode.BAD_REQUEST, f"model {self.backend.name!r} does not compute a grid of "
                              f"n={req.n}; use n=128", req.request_id, rid)
        return None

    def _wait_for(self, job: _Job, req: SolveRequest | PrefetchRequest, epoch: int) -> Deferred | WindFieldReply | ErrorReply:
        """Reply now if ``job`` is done, else a Deferred resolved by the worker (caller holds self._cv)."""
        if job.done:
            return self._answer(req, epoch, job)
        d = Deferred()
        job.waiters.append((d, req, epoch))
        return d

    def _handle(self, reqs: list) -> list:
        rid = self.cfg.replica_id
        replies: list = []
        with self._cv:
            for req in reqs:
                err = self._check(req)
                if err is not None:
                    replies.append(err)
                    continue
                if isinstance(req, SolveRequest):
                    queued = len(self._urgent) + len(self._background)
                    if queued >= self.cfg.max_queue:
                        replies.append(ErrorReply(ErrorCode.BUSY, f"{queued} cases queued (max_queue "
                                                  f"{self.cfg.max_queue}); retry later or on another replica",
                                                  req.request_id, rid))
                        continue
                    job = _Job(req.layout, req.wind, req.n, req.include_p, req.client_id,
                               t_urgent=time.monotonic())
                    self._urgent.append(job)
                    replies.append(self._wait_for(job, req, req.epoch))
                    continue
                key = (req.client_id, req.env_slot)
                slot = self._slots.pop(key, None)
                if req.collect_epoch < 0:
                    replies.append(PrefetchAck(req.request_id, req.env_slot, req.epoch, rid))
                elif slot is None or slot.epoch != req.collect_epoch:
                    held = "nothing" if slot is None else f"epoch {slot.epoch}"
                    replies.append(ErrorReply(ErrorCode.NO_SLOT, f"slot ({req.client_id}, env {req.env_slot}) holds "
                                              f"{held}, not epoch {req.collect_epoch} (replica restarted or slot "
                                              "evicted); solve it with a SolveRequest", req.request_id, rid))
                else:
                    if not slot.job.done and slot.job in self._background:
                        self._background.remove(slot.job)  # promote: the simulator is waiting for it
                        slot.job.t_urgent = time.monotonic()
                        self._urgent.append(slot.job)
                    replies.append(self._wait_for(slot.job, req, req.collect_epoch))
                if slot is not None and not slot.job.waiters:
                    slot.job.cancelled = True
                job = _Job(req.layout, req.wind, req.n, req.include_p, req.client_id)
                self._slots[key] = _Slot(req.epoch, job)
                self._background.append(job)
                while len(self._slots) > self.cfg.max_slots:
                    self._evict_one()
            self._cv.notify_all()
        return replies

    def _evict_one(self) -> None:
        """Drop the oldest slot of the client holding the most slots (caller holds self._cv): a client that
        floods prefetches evicts its own slots, never another client's while it holds more than them."""
        counts: dict[str, int] = {}
        for cid, _ in self._slots:
            counts[cid] = counts.get(cid, 0) + 1
        top = max(counts, key=lambda c: counts[c])
        key = next(k for k in self._slots if k[0] == top)
        self._slots.pop(key).job.cancelled = True

    def _health(self, reqs: list) -> list:
        st = self.solver.stats
        return [HealthReply(self.cfg.replica_id, self.backend.name, time.monotonic() - self._t0, st.requests,
                            st.errors, self.compute_batches, st.max_batch, len(self._slots), r.request_id)
                for r in reqs]

    @property
    def slots(self) -> int:
        return len(self._slots)

    def close(self) -> None:
        """Undeclare the liveliness token first (clients stop sending), stop the queryables, then the worker."""
        try:
            self._token.undeclare()
        except (zenoh.ZError, RuntimeError):
            pass  # session already closed
        self.solver.stop()
        self.health.stop()
        with self._cv:
            self._stopping = True
            self._cv.notify_all()
        self._worker.join(10.0)
        with self._cv:  # queries still waiting for a field end without a reply: their clients retry elsewhere
            jobs = list(self._urgent) + list(self._background) + [s.job for s in self._slots.values()]
            for j in jobs:
                for d, _, _ in j.waiters:
                    d.cancel()
                j.waiters = []

    def __enter__(self) -> "WindService":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
