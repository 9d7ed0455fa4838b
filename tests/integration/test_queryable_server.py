"""protocol.server.QueryableServer on its own: batching, handler errors, Deferred replies, stop()."""
from __future__ import annotations

import threading
import time

import zenoh

from protocol.codec import decode, encode
from protocol.config import ZenohSessionConfig
from protocol.schemas import ErrorCode, ErrorReply, HealthReply, HealthRequest
from protocol.server import Deferred, QueryableServer


def _pair(sock_dir, open_session):
    srv, cli = ZenohSessionConfig.unix_socket_pair(sock_dir)
    a, b = open_session(srv), open_session(cli)
    return a, b


def _ask(session, key, payloads):
    pend = [session.get(key, payload=p, timeout=3.0, consolidation=zenoh.ConsolidationMode.NONE) for p in payloads]
    return [[decode(r.ok.payload.to_bytes()) for r in rs if r.ok is not None] for rs in pend]


def _wait_ready(session, key):
    for _ in range(300):
        if list(session.get(key, payload=b"x", timeout=1.0)):
            return
        time.sleep(0.01)
    raise AssertionError("queryable never reachable")


def test_batches_errors_deferred_and_stop(sock_dir, open_session):
    a, b = _pair(sock_dir, open_session)
    batches: list[int] = []
    mode = {"v": "ok"}

    def handler(reqs):
        batches.append(len(reqs))
        if len(batches) == 1:
            time.sleep(0.05)  # the other queries queue up meanwhile and arrive as one batch
        if mode["v"] == "raise":
            raise ZeroDivisionError("boom")
        if mode["v"] == "defer":
            ds = [Deferred() for _ in reqs]
            threading.Timer(0.05, lambda: [d.resolve(HealthReply("t", "m", 1.0, request_id=r.request_id))
                                           for d, r in zip(ds, reqs)]).start()
            return ds
        return [HealthReply("t", "m", 1.0, request_id=r.request_id) for r in reqs]

    srv = QueryableServer(a, "t/q", handler, accept=(HealthRequest,), replica_id="t")
    _wait_ready(b, "t/q")
    out = _ask(b, "t/q", [encode(HealthRequest(f"h{i}")) for i in range(20)] + [b"junk"])
    assert [o[0].request_id for o in out[:20]] == [f"h{i}" for i in range(20)]
    assert isinstance(out[20][0], ErrorReply) and out[20][0].code == ErrorCode.BAD_MESSAGE
    assert sum(batches) == 20 and max(batches) > 1  # queries that arrived together were one handler call
    mode["v"] = "raise"
    (r,), = _ask(b, "t/q", [encode(HealthRequest("x"))])
    assert r.code == ErrorCode.INTERNAL and "boom" in r.message and r.request_id == "x"
    mode["v"] = "defer"
    out = _ask(b, "t/q", [encode(HealthRequest("d1")), encode(HealthRequest("d2"))])
    assert [o[0].request_id for o in out] == ["d1", "d2"]
    assert srv.alive
    t0 = time.perf_counter()
    srv.stop()
    assert not srv.alive and time.perf_counter() - t0 < 2.0
    assert _ask(b, "t/q", [encode(HealthRequest("late"))]) == [[]]  # nothing serves the key any more
