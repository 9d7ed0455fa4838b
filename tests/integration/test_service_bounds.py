"""The wind service shares itself fairly and bounds its work: batches are filled round-robin over clients, a
client that floods prefetch slots evicts its own, a full queue answers "busy", and the service refuses to send a
non-finite field its own model produced."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from protocol.client import WindServerError, WindUnavailableError
from protocol.layout import WindCondition, random_layout
from protocol.schemas import PrefetchRequest, WindField
from wind_server.backends import UniformBackend
from wind_server.service import WindService, _Job

from .helpers import make_client, start_replica

LAY = random_layout(4, n_buildings=5)


def _job(client: str) -> _Job:
    return _Job(LAY, WindCondition(0.0, 5.0), 128, False, client)


def test_fair_pick_takes_clients_in_turn_and_keeps_the_rest_in_order() -> None:
    flood = [_job("flood") for _ in range(6)]
    legit = _job("legit")
    q = deque(flood[:5] + [legit] + flood[5:])
    picked = WindService._fair_pick(q, 3)
    assert picked == [flood[0], legit, flood[1]]          # the late client's case is in the first batch
    assert list(q) == flood[2:]
    dead = _job("x")
    dead.done = True
    q2 = deque([dead, flood[0]])
    assert WindService._fair_pick(q2, 5) == [flood[0]] and not q2


def test_a_client_flooding_slots_evicts_its_own(open_session, sock_dir) -> None:
    _, svc = start_replica(open_session, sock_dir, "slots", max_slots=8)
    trainer = PrefetchRequest("t", "trainer", 0, 1, -1, LAY, WindCondition(0.0, 5.0), "uniform")
    svc._handle([trainer])
    flood = [PrefetchRequest(f"f{k}", "other", k, 1, -1, LAY, WindCondition(0.0, 5.0), "uniform") for k in range(20)]
    svc._handle(flood)
    assert ("trainer", 0) in svc._slots and len(svc._slots) == 8
    svc.close()


class NaNBackend(UniformBackend):
    name = "uniform"

    def compute(self, layouts, winds, n=128, include_p=False):
        out = super().compute(layouts, winds, n, include_p)
        bad = np.full((n, n), np.nan, np.float32)
        return [WindField(ux=bad, uy=bad, dx_m=f.dx_m, wind=f.wind, model=f.model) for f in out]


def test_the_service_refuses_its_own_non_finite_output(open_session, sock_dir) -> None:
    start_replica(open_session, sock_dir, "nan", backend=NaNBackend())
    c = make_client(open_session, sock_dir, "nan", timeout_s=5.0)
    with pytest.raises(WindServerError, match="NaN or infinite"):
        c.solve(LAY, WindCondition(0.0, 5.0), model="uniform")


def test_a_full_queue_answers_busy(open_session, sock_dir) -> None:
    start_replica(open_session, sock_dir, "full", max_queue=0)
    c = make_client(open_session, sock_dir, "full", timeout_s=2.0, max_attempts=1)
    with pytest.raises(WindUnavailableError, match="busy"):
        c.solve(LAY, WindCondition(0.0, 5.0), model="uniform")


def test_work_for_queriers_that_gave_up_is_dropped(open_session, sock_dir) -> None:
    """A solve that waited longer than expire_s is not computed: its querier is answered busy (if still there)."""
    import time as _time

    from protocol.schemas import SolveRequest

    _, svc = start_replica(open_session, sock_dir, "expire", expire_s=0.05)
    with svc._cv:                                   # hold the worker off while the request goes stale
        old = _job("gone")
        old.t_urgent = _time.monotonic() - 1.0
        svc._urgent.append(old)
    before = svc.compute_batches
    svc._expire()
    assert old.done and old.error == "expired" and old not in svc._urgent
    assert svc.compute_batches == before
    req = SolveRequest("r", "c", 0, 0, LAY, WindCondition(0.0, 5.0), "uniform")
    assert svc._answer(req, 0, old).code.value == "busy"
    svc.close()
