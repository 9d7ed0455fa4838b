"""The wind service over real zenoh sessions (unix sockets): solve, batching, bad input, health, replicas."""
from __future__ import annotations

import time

import msgpack
import numpy as np
import pytest

from protocol import keys
from protocol.client import WindServerError, WindUnavailableError
from protocol.codec import decode, encode
from protocol.layout import WindCondition, random_layout, rasterize_solid
from protocol.schemas import ErrorCode, ErrorReply, SolveRequest
from tests.integration.helpers import make_client, start_replica
from wind_server.backends import EmulatedBackend

LAY = random_layout(5, n_buildings=12)
WIND = WindCondition(0.0, 5.0)


def test_solve_uniform_field(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    f = c.solve(LAY, WIND, model="uniform", include_p=True)
    air = rasterize_solid(LAY, 128) == 0
    assert f.ux.shape == (128, 128) and f.ux.dtype == np.float32 and f.p.shape == (128, 128)
    assert np.allclose(f.ux[air], 5.0) and np.all(f.ux[~air] == 0) and np.allclose(f.uy, 0.0, atol=1e-6)
    assert f.model == "uniform" and f.wind == WIND and abs(f.dx_m - 914.4 / 128) < 1e-12
    assert c.solve(LAY, WIND, model="any", n=16).ux.shape == (16, 16)
    svc.close()


def test_requests_arriving_together_are_batched(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1", EmulatedBackend(50.0))
    c = make_client(open_session, sock_dir, "w1")
    t0 = time.perf_counter()
    fields = c.solve_many([(LAY, WindCondition(10.0 * i, 5.0)) for i in range(8)], model="emulated")
    dt = time.perf_counter() - t0
    assert [round(float(np.degrees(np.arctan2(f.uy.max(), f.ux.max())))) for f in fields] == [10 * i for i in range(8)]
    assert dt < 8 * 0.05  # 8 cases of 50 ms each in far less than 400 ms: one (or two) batches
    assert svc.compute_batches <= 2  # the compute worker took the burst as one (or two) backend calls
    svc.close()


def _raw_get(session, replica: str, payload: bytes) -> ErrorReply:
    replies = [r for r in session.get(keys.solve_key(replica), payload=payload, timeout=3.0)]
    assert len(replies) == 1 and replies[0].ok is not None
    return decode(replies[0].ok.payload.to_bytes())


@pytest.mark.parametrize("payload,code", [
    (b"", ErrorCode.BAD_MESSAGE),
    (b"\xc1garbage", ErrorCode.BAD_MESSAGE),
    (msgpack.packb({"v": 99, "kind": "solve"}), ErrorCode.SCHEMA_VERSION),
    (b"\x00" * (2 << 20), ErrorCode.TOO_LARGE),  # 2 MiB > the service's 1 MiB request limit
    (encode(ErrorReply(ErrorCode.INTERNAL, "x")), ErrorCode.BAD_MESSAGE),  # a reply type sent as request
])
def test_bad_payloads_get_error_replies_and_server_stays_up(sock_dir, open_session, payload, code):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    rep = _raw_get(c.session, "w1", payload)
    assert isinstance(rep, ErrorReply) and rep.code == code and rep.replica_id == "w1"
    assert c.solve(LAY, WIND, model="uniform").ux.shape == (128, 128)  # still serving
    svc.close()


@pytest.mark.parametrize("mutate,needle", [
    (lambda L: L.update(units="yards"), "units"),
    (lambda L: L.update(buildings=[[50.0, 20.0, 10.0, 60.0]]), "xmin >= xmax"),
    (lambda L: L.update(buildings=[[10.0, 60.0, 50.0, 20.0]]), "ymin >= ymax"),
    (lambda L: L.update(buildings=[[10.0, 20.0, 2000.0, 60.0]]), "outside"),
    (lambda L: L.update(buildings=[[10.0, 20.0, float("inf"), 60.0]]), "non-finite"),
    (lambda L: L.update(buildings=[[1.0, 1.0, 2.0, 2.0]] * 300), "maximum"),
])
def test_bad_layouts_get_bad_layout_replies(sock_dir, open_session, mutate, needle):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    raw = msgpack.unpackb(encode(SolveRequest("bad-1", "c", 0, 0, LAY, WIND, "uniform")))
    raw["layout"].pop("heights", None)
    mutate(raw["layout"])
    rep = _raw_get(c.session, "w1", msgpack.packb(raw))
    assert rep.code == ErrorCode.BAD_LAYOUT and needle in rep.message and rep.request_id == "bad-1"
    assert c.solve(LAY, WIND, model="uniform").ux.shape == (128, 128)
    svc.close()


def test_model_errors_are_typed_and_not_retried(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    with pytest.raises(WindServerError) as ei:
        c.solve(LAY, WIND, model="surrogate")
    assert ei.value.code == ErrorCode.UNKNOWN_MODEL and ei.value.replica_id == "w1"
    with pytest.raises(WindServerError) as ei:
        c.solve(LAY, WIND, model="uniform", n=1024)  # refused by the codec's grid limit
    assert ei.value.code == ErrorCode.TOO_LARGE

    class Broken:
        name = "broken"

        def supports_n(self, n):
            return True

        def compute(self, *a):
            raise FloatingPointError("diverged")

    _, svc2 = start_replica(open_session, sock_dir, "w2", Broken())
    c2 = make_client(open_session, sock_dir, "w2")
    with pytest.raises(WindServerError) as ei:
        c2.solve(LAY, WIND, model="broken")
    assert ei.value.code == ErrorCode.MODEL_ERROR and "diverged" in ei.value.message
    assert svc2.solver.alive
    svc.close(), svc2.close()


def test_health(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    c.solve(LAY, WIND, model="uniform")
    (h,) = c.health(timeout_s=2.0)
    assert h.replica_id == "w1" and h.model == "uniform" and h.requests == 1 and h.uptime_s > 0
    svc.close()


def test_round_robin_and_replica_death(sock_dir, open_session):
    s1, svc1 = start_replica(open_session, sock_dir, "r1")
    s2, svc2 = start_replica(open_session, sock_dir, "r2")
    c = make_client(open_session, sock_dir, "r1", "r2", wait=2, timeout_s=2.0)
    for _ in range(6):
        c.solve(LAY, WIND, model="uniform")
    assert svc1.solver.stats.requests == 3 and svc2.solver.stats.requests == 3  # round-robin 3/3
    s1.close()  # replica r1 dies (session gone, liveliness token dropped)
    t0 = time.perf_counter()
    for _ in range(4):
        assert c.solve(LAY, WIND, model="uniform").ux.shape == (128, 128)
    assert time.perf_counter() - t0 < 2.0
    assert svc2.solver.stats.requests == 7
    deadline = time.monotonic() + 2.0
    while c.replicas() != ["r2"] and time.monotonic() < deadline:
        time.sleep(0.01)
    assert c.replicas() == ["r2"]
    s2.close()
    with pytest.raises(WindUnavailableError):
        make_client(open_session, sock_dir, "r2", wait=0, discovery_timeout_s=0.3).solve(LAY, WIND, model="uniform")


def test_replica_dies_while_a_query_is_in_flight(sock_dir, open_session):
    """A query sent to a replica that dies mid-computation is answered by the other replica."""
    s1, _ = start_replica(open_session, sock_dir, "r1", EmulatedBackend(400.0))
    _, svc2 = start_replica(open_session, sock_dir, "r2", EmulatedBackend(10.0))
    c = make_client(open_session, sock_dir, "r1", "r2", wait=2, timeout_s=3.0)
    req = c.solve_request(LAY, WIND, model="emulated")
    pend = c.submit(req)
    first = pend.replica_id
    assert first in ("r1", "r2")
    if first == "r2":  # make sure the in-flight one is on the dying replica
        pend.result()
        pend = c.submit(c.solve_request(LAY, WIND, model="emulated"))
        assert pend.replica_id == "r1"
    time.sleep(0.1)
    s1.close()
    rep = pend.result()
    assert rep.replica_id == "r2" and pend.tried == ["r1", "r2"]
    svc2.close()


def test_slow_replica_times_out_cleanly_and_stays_usable(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "slow", EmulatedBackend(600.0))
    c = make_client(open_session, sock_dir, "slow")
    t0 = time.perf_counter()
    with pytest.raises(WindUnavailableError, match="within 0.2 s"):
        c.solve(LAY, WIND, model="emulated", timeout_s=0.2)
    assert time.perf_counter() - t0 < 1.5
    assert c.replicas() == ["slow"]  # a slow replica is not forgotten
    time.sleep(0.5)  # let the abandoned computation finish
    assert c.solve(LAY, WIND, model="emulated", timeout_s=3.0).ux.shape == (128, 128)
    assert svc.solver.stats.lost_replies <= 1
    svc.close()


def test_through_a_router_in_client_mode(sock_dir, open_session):
    """The cross-machine layout: a router, the replica and the simulator both zenoh clients of it."""
    from protocol.client import ClientConfig, WindClient
    from protocol.config import ZenohSessionConfig
    from wind_server.backends import UniformBackend
    from wind_server.service import ServiceConfig, WindService

    ep = f"unixsock-stream/{sock_dir}/router.sock"
    open_session(ZenohSessionConfig(mode="router", listen=(ep,), shared_memory=False))
    rs = open_session(ZenohSessionConfig(mode="client", connect=(ep,), shared_memory=False))
    svc = WindService(rs, UniformBackend(), ServiceConfig(replica_id="via-router"))
    c = WindClient(open_session(ZenohSessionConfig(mode="client", connect=(ep,), shared_memory=False)),
                   ClientConfig(timeout_s=3.0))
    assert c.wait_for_replicas(1, 5.0) == ["via-router"]
    assert c.solve(LAY, WIND, model="uniform").ux.shape == (128, 128)
    svc.close()
