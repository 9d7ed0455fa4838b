"""``WindClient``: the simulator side of the wind service, with client-side balancing over replicas.

zenoh does not balance queryables (a ``get`` goes to every matching replica, or to one chosen by locality), so
the client:

- tracks live replicas with a liveliness subscriber on ``windsar/wind/replica/*`` (``history=True``), drained from
  a FIFO channel at every call (no callback thread);
- sends each request to ONE replica, round-robin, with ``get(..., consolidation=NONE, timeout=timeout_s)``;
- on no reply (the replica died: the get ends empty) or a zenoh ``Timeout`` it retries on the next live replica,
  up to ``ClientConfig.max_attempts`` replicas, then raises ``WindUnavailableError`` (never a silent hang: every
  wait is bounded by ``timeout_s`` per attempt and ``discovery_timeout_s`` to find a replica);
- an ``ErrorReply`` from a server is raised as ``WindServerError`` (``SlotLostError`` for ``no_slot``) and is NOT
  retried: the model rejected the input or failed, and another replica would do the same.

Async form: ``submit(request)`` sends now and returns a ``PendingReply``; ``.result()`` waits for it later. Requests
pinned to a replica (``PrefetchRequest``: the memory slot lives on one replica) are never retried elsewhere; losing
the replica raises ``WindUnavailableError`` and the transfer layer falls back to a blocking solve.
"""
from __future__ import annotations

import itertools
import math
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import zenoh

from protocol import keys
from protocol.codec import CodecError, decode, encode
from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition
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

ENCODING = "application/msgpack;windsar/v1"


class WindError(RuntimeError):
    """Base of the wind client's errors."""


class WindServerError(WindError):
    """A server answered with ``ErrorReply``: ``code`` (ErrorCode), ``message``, ``replica_id``, ``request_id``."""

    def __init__(self, reply: ErrorReply, replica_id: str = "") -> None:
        self.code, self.message = ErrorCode(reply.code), reply.message
        self.request_id, self.replica_id = reply.request_id, reply.replica_id or replica_id
        super().__init__(f"wind replica {self.replica_id!r} refused request {self.request_id!r}: "
                         f"{self.code.value}: {self.message}")


class SlotLostError(WindServerError):
    """``no_slot``: the replica does not hold the prefetched field (restart/eviction); do a blocking solve."""


class WindUnavailableError(WindError):
    """No replica answered within the timeout after the allowed attempts (or none is alive)."""


class InvalidReplyError(WindError):
    """A replica's field failed the client's checks (grid size, finite values, speed bound); never used."""


MAX_SPEED_OVER_INLET = 4.0
"""A field's largest |U| may not exceed this x the inlet speed (+ 1 m/s); OpenFOAM's jets reach ~1.9 x."""


def check_field_reply(reply: WindFieldReply, request: SolveRequest | PrefetchRequest) -> str | None:
    """Why ``reply`` cannot be the answer to ``request``, or None when it passes: the grid the request asked for,
    finite velocities, and (for a blocking solve, whose inlet is the request's) |U| <= 4 x inlet + 1 m/s."""
    n = request.n
    if reply.n != n or reply.ux.shape != (n, n) or reply.uy.shape != (n, n):
        return f"a {reply.ux.shape} grid (n={reply.n}) for a request of {n} x {n}"
    if not (math.isfinite(reply.dx_m) and reply.dx_m > 0):
        return f"cell size dx_m={reply.dx_m}"
    if not (np.isfinite(reply.ux).all() and np.isfinite(reply.uy).all()):
        return "NaN or infinite velocities"
    if isinstance(request, SolveRequest):
        top = float(np.sqrt(np.max(reply.ux.astype(np.float64) ** 2 + reply.uy.astype(np.float64) ** 2)))
        bound = MAX_SPEED_OVER_INLET * request.wind.speed_ms + 1.0
        if top > bound:
            return f"|U| up to {top:.3g} m/s for a {request.wind.speed_ms} m/s inlet (bound {bound:.3g})"
    return None


@dataclass(frozen=True)
class ClientConfig:
    """timeout_s: per attempt (s); max_attempts: replicas tried for an unpinned request;
    discovery_timeout_s: wait for a first live replica; client_id: names this client's prefetch slots
    (random when empty)."""

    timeout_s: float = 10.0
    max_attempts: int = 3
    discovery_timeout_s: float = 5.0
    client_id: str = ""


class PendingReply:
    """A request in flight; ``result()`` blocks until its reply (bounded by the get timeout)."""

    def __init__(self, client: "WindClient", request: SolveRequest | PrefetchRequest, replica_id: str | None,
                 timeout_s: float, pinned: bool) -> None:
        self.client, self.request, self.timeout_s, self.pinned = client, request, timeout_s, pinned
        self._payload = encode(request)
        self.tried: list[str] = []
        self.busy = False                 # a replica answered "busy" (its queue was full)
        self.t_sent = time.perf_counter()
        self._send(replica_id)

    def _send(self, replica_id: str | None) -> None:
        if replica_id is None:
            replica_id = self.client._pick(exclude=self.tried)
        self.replica_id = replica_id
        self.tried.append(replica_id)
        self._replies = self.client.session.get(keys.solve_key(replica_id), payload=self._payload,
                                                encoding=ENCODING, timeout=self.timeout_s,
                                                consolidation=zenoh.ConsolidationMode.NONE)

    def _one(self) -> WindFieldReply | PrefetchAck | None:
        """The first decoded reply of the current attempt, or None when it ended without one / timed out."""
        for r in self._replies:
            if r.ok is None:
                continue  # zenoh-level error: "Timeout" (or the replica vanished); try another replica
            try:
                msg = decode(r.ok.payload.to_bytes())
            except CodecError as e:
                raise WindError(f"replica {self.replica_id!r} sent an undecodable reply ({e}); "
                                "check both sides run the same WindSAR version") from None
            if isinstance(msg, ErrorReply):
                if msg.code == ErrorCode.BUSY:      # a full queue: like no reply (another replica, then wait)
                    self.busy = True
                    return None
                err = SlotLostError if msg.code == ErrorCode.NO_SLOT else WindServerError
                raise err(msg, self.replica_id)
            if isinstance(msg, WindFieldReply):
                why = check_field_reply(msg, self.request)
                if why is not None:
                    raise InvalidReplyError(f"replica {self.replica_id!r} answered {type(self.request).__name__} "
                                            f"{self.request.request_id!r} with {why}; the field was not used")
                return msg
            if isinstance(msg, PrefetchAck):
                return msg
            raise WindError(f"replica {self.replica_id!r} answered {type(msg).__name__} to a solve request")
        return None

    def result(self) -> WindFieldReply | PrefetchAck:
        """Wait for the reply; retries unpinned requests on other replicas; raises WindError subclasses."""
        while True:
            try:
                msg = self._one()
            except InvalidReplyError:
                # a replica that answers wrongly (an impostor on the key, a broken model) is not trusted again
                # within this request: another replica is asked when the request is not pinned to this one
                if self.pinned or len(self.tried) >= self.client.cfg.max_attempts:
                    raise
                self._send(None)     # WindUnavailableError when no other replica is alive
                continue
            if msg is not None:
                return msg
            # Not dropped from the live set: a slow replica is still alive, and a dead one leaves through its
            # liveliness DELETE (~10 ms); within this request `tried` keeps the retry off the same replica.
            busy = " (busy: its queue was full)" if self.busy else ""
            why = (f"no reply to {type(self.request).__name__} {self.request.request_id!r} from replica(s) "
                   f"{self.tried} within {self.timeout_s} s each{busy}")
            if self.pinned or len(self.tried) >= self.client.cfg.max_attempts:
                raise WindUnavailableError(f"{why}; is `python -m wind_server serve` running and reachable "
                                           "(see WINDSAR_ZENOH_CONNECT)?")
            try:
                self._send(None)
            except WindUnavailableError as e:
                raise WindUnavailableError(f"{why}, and no other replica to retry on ({e})") from None


class WindClient:
    """Client of the wind service over an open zenoh ``session`` (the caller owns and closes the session)."""

    def __init__(self, session: zenoh.Session, cfg: ClientConfig | None = None) -> None:
        self.session, self.cfg = session, cfg or ClientConfig()
        self.client_id = self.cfg.client_id or uuid.uuid4().hex[:12]
        self._ids = itertools.count()
        self._rr = itertools.count()
        self._lock = threading.Lock()
        self._live: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(keys.REPLICA_ALL, history=True,
                                                            handler=zenoh.handlers.FifoChannel(1024))

    # ------------------------------------------------------------------ replicas
    def _drain(self) -> None:
        while True:
            s = self._sub.try_recv()
            if s is None:
                return
            rid = keys.replica_of(str(s.key_expr))
            with self._lock:
                if s.kind == zenoh.SampleKind.PUT:
                    self._live.add(rid)
                else:
                    self._live.discard(rid)

    def replicas(self) -> list[str]:
        """Live replica ids (sorted)."""
        self._drain()
        with self._lock:
            return sorted(self._live)

    def wait_for_replicas(self, count: int = 1, timeout_s: float | None = None) -> list[str]:
        """Block until ``count`` replicas are live; raises WindUnavailableError after ``timeout_s``."""
        timeout_s = self.cfg.discovery_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        while True:
            live = self.replicas()
            if len(live) >= count:
                return live
            if time.monotonic() >= deadline:
                raise WindUnavailableError(
                    f"{len(live)} wind replica(s) alive after {timeout_s} s, need {count}; start one with "
                    "`python -m wind_server serve` and check the zenoh endpoints (WINDSAR_ZENOH_CONNECT)")
            time.sleep(0.01)

    def pick_replica(self, exclude: Sequence[str] = (), hint: int | None = None) -> str:
        """A live replica: round-robin, or ``live[hint % len(live)]`` to spread envs evenly (waits for one up to
        ``discovery_timeout_s``; raises WindUnavailableError)."""
        live = [r for r in self.replicas() if r not in exclude]
        if not live:
            live = [r for r in self.wait_for_replicas(1) if r not in exclude]
            if not live:
                raise WindUnavailableError(f"no wind replica other than {list(exclude)} is alive")
        return live[(next(self._rr) if hint is None else hint) % len(live)]

    _pick = pick_replica

    # ------------------------------------------------------------------ requests
    def new_request_id(self) -> str:
        return f"{self.client_id}-{next(self._ids)}"

    def submit(self, request: SolveRequest | PrefetchRequest, replica_id: str | None = None,
               timeout_s: float | None = None) -> PendingReply:
        """Send now, collect later with ``.result()``. ``replica_id`` pins the request (no retry elsewhere);
        PrefetchRequests must be pinned (their slot lives on one replica)."""
        pinned = replica_id is not None
        if isinstance(request, PrefetchRequest) and not pinned:
            raise ValueError("a PrefetchRequest must name its replica (the memory slot lives there)")
        return PendingReply(self, request, replica_id, self.cfg.timeout_s if timeout_s is None else timeout_s,
                            pinned)

    def solve_request(self, layout: Layout, wind: WindCondition, model: str = "surrogate", include_p: bool = False,
                      n: int = DEFAULT_GRID_N, env_slot: int = 0, epoch: int = 0) -> SolveRequest:
        return SolveRequest(request_id=self.new_request_id(), client_id=self.client_id, env_slot=env_slot,
                            epoch=epoch, layout=layout, wind=wind, model=model, include_p=include_p, n=n)

    def solve(self, layout: Layout, wind: WindCondition, model: str = "surrogate", timeout_s: float | None = None,
              include_p: bool = False, n: int = DEFAULT_GRID_N, env_slot: int = 0, epoch: int = 0) -> WindField:
        """Blocking solve of one layout (round-robin replica, retried elsewhere on no reply)."""
        req = self.solve_request(layout, wind, model, include_p, n, env_slot, epoch)
        rep = self.submit(req, timeout_s=timeout_s).result()
        return rep.to_field(wind)  # type: ignore[union-attr]

    def solve_many(self, items: Sequence[tuple[Layout, WindCondition]], model: str = "surrogate",
                   timeout_s: float | None = None, include_p: bool = False,
                   n: int = DEFAULT_GRID_N) -> list[WindField]:
        """Send every (layout, wind) at once (spread round-robin; a replica batches those it gets), then wait."""
        pend = [self.submit(self.solve_request(lay, w, model, include_p, n, env_slot=i), timeout_s=timeout_s)
                for i, (lay, w) in enumerate(items)]
        return [p.result().to_field(w) for p, (_, w) in zip(pend, items)]  # type: ignore[union-attr]

    def prefetch(self, replica_id: str, *, env_slot: int, epoch: int, collect_epoch: int, layout: Layout,
                 wind: WindCondition, model: str = "surrogate", include_p: bool = False, n: int = DEFAULT_GRID_N,
                 timeout_s: float | None = None) -> PendingReply:
        """Send the parallel exchange (store ``epoch``'s layout, hand back ``collect_epoch``'s field, -1 for none)
        to one replica."""
        req = PrefetchRequest(request_id=self.new_request_id(), client_id=self.client_id, env_slot=env_slot,
                              epoch=epoch, collect_epoch=collect_epoch, layout=layout, wind=wind, model=model,
                              include_p=include_p, n=n)
        return self.submit(req, replica_id=replica_id, timeout_s=timeout_s)

    def health(self, timeout_s: float = 2.0) -> list[HealthReply]:
        """HealthReply of every replica that answers within ``timeout_s``."""
        out = []
        for r in self.session.get(keys.HEALTH_ALL, payload=encode(HealthRequest(self.new_request_id())),
                                  encoding=ENCODING, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE):
            if r.ok is None:
                continue
            try:
                msg = decode(r.ok.payload.to_bytes())
            except CodecError:
                continue  # not ours to judge here; health lists only well-formed replies
            if isinstance(msg, HealthReply):
                out.append(msg)
        return out

    def close(self) -> None:
        """Undeclare the liveliness subscriber (the session stays open; its owner closes it)."""
        try:
            self._sub.undeclare()
        except (zenoh.ZError, RuntimeError):
            pass  # the session was closed first
