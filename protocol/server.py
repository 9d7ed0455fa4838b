"""A zenoh queryable served from a FIFO channel in its own thread: decode -> validate -> handle -> reply.

``QueryableServer(session, key, batch_handler, ...)`` declares ``key`` (``complete=True``) with a FIFO channel
(never a slow callback: a callback runs on zenoh's own threads and blocks its network I/O) and starts one thread that

1. blocks on the channel,
2. drains every query that has already arrived (up to ``max_batch``): the batching hook,
3. decodes each payload with ``protocol.codec.decode``; undecodable or unexpected messages get an ``ErrorReply``
   at once (the server stays up),
4. hands the valid requests to ``batch_handler(list[request]) -> list[reply message]`` (same order) and replies,
5. drops every ``Query`` right after replying (the querier's ``get`` ends only when every replier has dropped its
   query: a kept query keeps it waiting until its timeout).

A handler may return a ``Deferred`` instead of a reply for requests answered later from another thread (the
wind service's compute worker): the query is kept and ``Deferred.resolve(msg)`` replies and drops it, exactly once.
An exception of the handler becomes an ``ErrorReply(internal)`` for each query of that batch. ``stop()`` wakes the
thread with a local query (``undeclare`` while ``recv`` blocks would fail) and joins it; closing the
session also ends the thread.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import zenoh

from protocol.codec import CodecError, decode, encode
from protocol.schemas import ErrorCode, ErrorReply, Message

ENCODING = "application/msgpack;windsar/v1"
_WAKE = "windsar_wake"
log = logging.getLogger(__name__)

BatchHandler = Callable[[list], list]


@dataclass
class ServerStats:
    """Counters of one queryable (read by health)."""

    requests: int = 0
    errors: int = 0
    batches: int = 0
    max_batch: int = 0
    lost_replies: int = 0


class Deferred:
    """A reply promised for later: ``resolve(msg)`` (any thread, once) replies and drops the query."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._target: tuple["QueryableServer", zenoh.Query] | None = None
        self._early: Message | None = None
        self.done = False

    def _bind(self, server: "QueryableServer", q: zenoh.Query) -> None:
        with self._lock:
            if self._early is None:
                self._target = (server, q)
                return
            msg, self._early = self._early, None
        server._finish(q, msg)

    def resolve(self, msg: Message) -> None:
        with self._lock:
            if self.done:
                raise RuntimeError("Deferred.resolve called twice")
            self.done = True
            if self._target is None:
                self._early = msg
                return
            server, q = self._target
            self._target = None
        server._finish(q, msg)

    def cancel(self) -> None:
        """Drop the query without a reply (the caller's get ends empty, so its client retries elsewhere)."""
        with self._lock:
            if self.done:
                return
            self.done = True
            target, self._target = self._target, None
        if target is not None:
            target[1].drop()


def _request_id(req: object) -> str:
    return getattr(req, "request_id", "") or ""


class QueryableServer:
    """Serve ``key`` in a thread; see the module docstring.

    ``accept``: message types the handler takes (others get ``ErrorReply(bad_message)``). ``max_bytes``: largest
    payload decoded (larger -> ``too_large``). ``channel_size``: FIFO capacity (queries beyond it stall the link,
    so keep it above the number of envs). ``replica_id`` is echoed in error replies.
    """

    def __init__(self, session: zenoh.Session, key: str, batch_handler: BatchHandler,
                 accept: Sequence[type] = (), max_batch: int = 64,
                 max_bytes: int | None = None, channel_size: int = 1024, replica_id: str = "",
                 name: str = "windsar-queryable") -> None:
        self.session, self.key, self.replica_id = session, key, replica_id
        self._handler, self._accept = batch_handler, tuple(accept)
        self._max_batch, self._max_bytes = max(1, int(max_batch)), max_bytes
        self.stats = ServerStats()
        self._stop = threading.Event()
        self._queryable = session.declare_queryable(key, handler=zenoh.handlers.FifoChannel(channel_size),
                                                    complete=True)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        qbl = self._queryable
        while not self._stop.is_set():
            try:
                first = qbl.recv()
                batch = [first]
                while len(batch) < self._max_batch:
                    q = qbl.try_recv()
                    if q is None:
                        break
                    batch.append(q)
            except (zenoh.ZError, RuntimeError):  # session closed: the replica is going away
                return
            if self._stop.is_set():
                for q in batch:
                    q.drop()
                return
            self._serve(batch)

    def _reply(self, q: zenoh.Query, msg: Message) -> None:
        try:
            q.reply(self.key, encode(msg), encoding=ENCODING)
        except zenoh.ZError as e:  # the querier went away or timed out: nothing to answer to
            self.stats.lost_replies += 1
            log.debug("reply on %s lost: %s", self.key, e)

    def _finish(self, q: zenoh.Query, msg: Message) -> None:
        if isinstance(msg, ErrorReply):
            self.stats.errors += 1
        self._reply(q, msg)
        q.drop()

    def _serve(self, batch: list[zenoh.Query]) -> None:
        t0 = time.perf_counter()
        pending: list[tuple[zenoh.Query, object]] = []
        for q in batch:
            if _WAKE in str(q.parameters):
                q.drop()
                continue
            self.stats.requests += 1
            try:
                req = decode(q.payload.to_bytes() if q.payload is not None else None, max_bytes=self._max_bytes)
                if self._accept and not isinstance(req, self._accept):
                    raise CodecError(ErrorCode.BAD_MESSAGE, f"{type(req).__name__} is not served on {self.key}; "
                                     f"send one of {[t.__name__ for t in self._accept]}", _request_id(req))
            except CodecError as e:
                self.stats.errors += 1
                self._reply(q, ErrorReply(e.code, e.message, e.request_id, self.replica_id))
                q.drop()
                continue
            pending.append((q, req))
        if not pending:
            return
        self.stats.batches += 1
        self.stats.max_batch = max(self.stats.max_batch, len(pending))
        try:
            replies = self._handler([r for _, r in pending])
            if len(replies) != len(pending):
                raise RuntimeError(f"batch handler returned {len(replies)} replies for {len(pending)} requests")
        except Exception as e:  # noqa: BLE001 - the server must stay up; every caller gets a typed error
            log.exception("batch handler failed on %s", self.key)
            replies = [ErrorReply(ErrorCode.INTERNAL, f"server error: {type(e).__name__}: {e}", _request_id(r),
                                  self.replica_id) for _, r in pending]
        for (q, _), rep in zip(pending, replies):
            if isinstance(rep, Deferred):
                rep._bind(self, q)
            else:
                self._finish(q, rep)
        log.debug("served %d queries in %.2f ms", len(pending), 1e3 * (time.perf_counter() - t0))

    # ------------------------------------------------------------------ lifecycle
    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the thread (wake it with a local query), join it, undeclare the queryable. Idempotent."""
        if self._stop.is_set() and not self._thread.is_alive():
            return
        self._stop.set()
        if self._thread.is_alive():
            try:
                for _ in self.session.get(f"{self.key}?{_WAKE}", timeout=0.5):
                    pass
            except zenoh.ZError:
                pass  # session already closed: the thread has ended by itself
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise RuntimeError(f"queryable thread of {self.key} did not stop within {timeout_s} s")
        try:
            self._queryable.undeclare()
        except (zenoh.ZError, RuntimeError):
            pass  # already undeclared with its session

    def __enter__(self) -> "QueryableServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
