"""Riding out a wind-service outage (TransferConfig.outage_s): the only replica dies mid-run, the transfer waits
with backoff, saying so, and carries on with a replica that comes up later; without outage_s it fails at once;
when nothing comes back within outage_s it raises."""

from __future__ import annotations

import os
import threading
import time

import pytest

from protocol.client import WindUnavailableError
from protocol.transfer import PrefetchTransfer, SequentialTransfer, TransferConfig
from tests.integration.helpers import draw_for, make_client, start_replica

N_ENVS = 3


@pytest.mark.parametrize("cls", [SequentialTransfer, PrefetchTransfer])
def test_transfer_rides_out_a_dead_replica_until_a_new_one_answers(sock_dir, open_session, cls) -> None:
    session_a, svc_a = start_replica(open_session, sock_dir, "a")
    client = make_client(open_session, sock_dir, "a", "b", discovery_timeout_s=0.5, timeout_s=2.0)
    t = cls(client, N_ENVS, draw_for(N_ENVS), TransferConfig(model="uniform", timeout_s=2.0, outage_s=30.0,
                                                               outage_backoff_s=0.5))
    said: list[str] = []
    t.on_outage = said.append
    ids = list(range(N_ENVS))
    assert len(t.next_episodes(ids)) == N_ENVS
    svc_a.close()                       # the only replica goes away (as a SIGKILLed server's would)
    session_a.close()
    started = threading.Event()

    def later() -> None:
        time.sleep(1.5)
        start_replica(open_session, sock_dir, "b")
        started.set()

    threading.Thread(target=later, daemon=True).start()
    t0 = time.monotonic()
    eps = t.next_episodes(ids)
    assert len(eps) == N_ENVS and all(f is not None and f.model == "uniform" for _, _, f in eps)
    assert started.is_set() and time.monotonic() - t0 < 25.0
    assert t.stats.get("outage_recovered", 0) >= 1 and said and "no replica answers" in said[0]
    assert len(t.next_episodes(ids)) == N_ENVS          # and carries on


def test_without_outage_s_a_dead_service_fails_at_once(sock_dir, open_session) -> None:
    session_a, svc_a = start_replica(open_session, sock_dir, "a")
    client = make_client(open_session, sock_dir, "a", discovery_timeout_s=0.5, timeout_s=1.0)
    t = SequentialTransfer(client, 1, draw_for(1), TransferConfig(model="uniform", timeout_s=1.0))
    t.next_episodes([0])
    svc_a.close()
    session_a.close()
    t0 = time.monotonic()
    with pytest.raises(WindUnavailableError):
        t.next_episodes([0])
    assert time.monotonic() - t0 < 5.0


def test_an_outage_longer_than_outage_s_raises(sock_dir, open_session) -> None:
    session_a, svc_a = start_replica(open_session, sock_dir, "a")
    client = make_client(open_session, sock_dir, "a", discovery_timeout_s=0.3, timeout_s=1.0)
    t = SequentialTransfer(client, 1, draw_for(1), TransferConfig(model="uniform", timeout_s=1.0, outage_s=2.0,
                                                                  outage_backoff_s=0.5))
    t.next_episodes([0])
    svc_a.close()
    session_a.close()
    t0 = time.monotonic()
    with pytest.raises(WindUnavailableError):
        t.next_episodes([0])
    assert 2.0 <= time.monotonic() - t0 < 8.0


def test_the_trainers_link_restarts_the_server_it_started(tmp_path) -> None:
    import signal
    import socket

    from trainer.envs import WindLink

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = WindLink("uniform", f"tcp/127.0.0.1:{port}", start_server=True, log_path=str(tmp_path / "wind.log"),
                    outage_s=30.0).open()
    try:
        sup = link.supervisor
        assert link.started_server and sup is not None and sup.pid is not None
        first = sup.pid
        os.kill(first, signal.SIGKILL)       # no outage needed: its supervisor sees the death and restarts it
        deadline = time.monotonic() + 30
        while link.restarts < 1:
            assert time.monotonic() < deadline, (tmp_path / "wind.log").read_text()
            time.sleep(0.2)
        assert sup.pid != first and sup.failure is None
        link.client.wait_for_replicas(1, timeout_s=20.0)
        deadline = time.monotonic() + 20
        while not any(h.model == "uniform" for h in link.client.health(timeout_s=1.0)):
            assert time.monotonic() < deadline
        assert "wind: restarted the wind server" in (tmp_path / "wind.log").read_text()
    finally:
        link.close()
