"""Both transfer modes over real zenoh with several envs, and their failure behaviour."""
from __future__ import annotations

import time

import numpy as np
import pytest

from protocol.client import WindUnavailableError
from protocol.layout import rasterize_solid
from protocol.transfer import PrefetchTransfer, SequentialTransfer, TransferConfig
from tests.integration.helpers import draw_for, make_client, start_replica
from wind_server.backends import EmulatedBackend

N_ENVS = 4


def _check(episodes, env_ids):
    """Each returned field is the uniform field of the returned wind (so no env got another env's field)."""
    assert len(env_ids) == len(episodes)
    for lay, w, f in episodes:
        air = rasterize_solid(lay, f.n) == 0
        exp = w.velocity_ms()
        assert f.wind == w
        assert np.allclose(f.ux[air], exp[0], atol=1e-5) and np.allclose(f.uy[air], exp[1], atol=1e-5)


def _angles(episodes):
    return [e[1].angle_deg for e in episodes]


def test_sequential_several_envs(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    t = SequentialTransfer(c, N_ENVS, draw_for(N_ENVS), TransferConfig(model="uniform", timeout_s=5.0))
    ids = list(range(N_ENVS))
    for k in range(3):
        eps = t.next_episodes(ids)
        _check(eps, ids)
        assert _angles(eps) == [7.0 * i + k + 1 for i in ids]
    eps = t.next_episodes([2])
    assert _angles(eps) == [18.0]
    assert t.stats["blocking_solves"] == 13 and t.wait_s_total > 0
    svc.close()


def test_prefetch_hands_over_the_field_drawn_the_epoch_before(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    t = PrefetchTransfer(c, N_ENVS, draw_for(N_ENVS), TransferConfig(model="uniform", timeout_s=5.0))
    ids = list(range(N_ENVS))
    # draw order per env: call 1 = epoch 0, call 2 = epoch 1, ... ; so epoch k flies angle 7 i + k + 1
    for k in range(4):
        eps = t.next_episodes(ids)
        _check(eps, ids)
        assert _angles(eps) == [7.0 * i + k + 1 for i in ids]
    eps = t.next_episodes([1, 3])  # envs reach their boundaries independently
    assert _angles(eps) == [12.0, 26.0]
    _check(eps, [1, 3])
    assert t.stats["blocking_solves"] == N_ENVS and t.stats["prefetch_hits"] == 3 * N_ENVS + 2
    assert svc.slots == N_ENVS
    with pytest.raises(ValueError):
        t.next_episodes([0, 0])
    svc.close()


def test_prefetch_hides_a_slow_model(sock_dir, open_session):
    """Model 150 ms per batch, 'RL epoch' 300 ms: after priming, the simulator does not wait for the model (3
    exchanges take a few ms each on an idle machine; the bound leaves room for a loaded CI host and is still a
    third of what the sequential transfer waits for the same 3 exchanges)."""
    _, svc = start_replica(open_session, sock_dir, "w1", EmulatedBackend(150.0))
    c = make_client(open_session, sock_dir, "w1")
    ids = list(range(N_ENVS))
    t = PrefetchTransfer(c, N_ENVS, draw_for(N_ENVS), TransferConfig(model="emulated", timeout_s=5.0))
    t.next_episodes(ids)
    primed = t.wait_s_total
    assert primed >= 0.15
    for _ in range(3):
        time.sleep(0.3)
        _check(t.next_episodes(ids), ids)
    assert t.wait_s_total - primed < 0.15  # 3 exchanges of 4 envs: a few ms each idle, 0.11 s seen in a loaded CI run
    s = SequentialTransfer(c, N_ENVS, draw_for(N_ENVS), TransferConfig(model="emulated", timeout_s=5.0))
    for _ in range(3):
        s.next_episodes(ids)
    assert s.wait_s_total >= 3 * 0.15
    svc.close()


def test_prefetch_waits_for_a_field_still_computing(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1", EmulatedBackend(200.0))
    c = make_client(open_session, sock_dir, "w1")
    t = PrefetchTransfer(c, 2, draw_for(2), TransferConfig(model="emulated", timeout_s=5.0))
    t.next_episodes([0, 1])  # epoch 0 solved; epoch 1 computed in the same batch
    t.next_episodes([0, 1])  # hands over epoch 1 at once, epoch 2 starts computing (200 ms)
    w0 = t.wait_s_total
    _check(t.next_episodes([0, 1]), [0, 1])  # at once again: epoch 2 is still computing, so this waits
    assert t.wait_s_total - w0 >= 0.1 and t.stats["prefetch_hits"] == 4
    svc.close()


def test_server_restart_loses_slots_then_blocking_fallback(sock_dir, open_session):
    s1, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    ids = list(range(N_ENVS))
    t = PrefetchTransfer(c, N_ENVS, draw_for(N_ENVS), TransferConfig(model="uniform", timeout_s=5.0))
    t.next_episodes(ids)
    svc.close()  # the replica restarts on the same session and key: its memory slots are gone
    from wind_server.backends import UniformBackend
    from wind_server.service import ServiceConfig, WindService
    svc = WindService(s1, UniformBackend(), ServiceConfig(replica_id="w1"))
    c.wait_for_replicas(1)
    eps = t.next_episodes(ids)
    _check(eps, ids)
    assert _angles(eps) == [7.0 * i + 2 for i in ids]
    assert t.stats["slot_lost"] == N_ENVS
    eps = t.next_episodes(ids)  # back to prefetching: the restarted replica stored the layouts it was sent
    _check(eps, ids)
    assert t.stats["prefetch_hits"] == N_ENVS and t.stats["slot_lost"] == N_ENVS
    svc.close()


def test_replica_death_moves_envs_to_another(sock_dir, open_session):
    s1, _ = start_replica(open_session, sock_dir, "r1")
    _, svc2 = start_replica(open_session, sock_dir, "r2")
    c = make_client(open_session, sock_dir, "r1", "r2", wait=2, timeout_s=2.0)
    ids = list(range(N_ENVS))
    t = PrefetchTransfer(c, N_ENVS, draw_for(N_ENVS), TransferConfig(model="uniform", timeout_s=2.0))
    t.next_episodes(ids)
    assert sorted(set(t._replica)) == ["r1", "r2"]
    s1.close()
    t0 = time.perf_counter()
    eps = t.next_episodes(ids)
    assert time.perf_counter() - t0 < 2.0
    _check(eps, ids)
    assert _angles(eps) == [7.0 * i + 2 for i in ids]
    assert t.stats["replica_lost"] == N_ENVS // 2 and set(t._replica) == {"r2"}
    eps = t.next_episodes(ids)
    _check(eps, ids)
    assert _angles(eps) == [7.0 * i + 3 for i in ids]
    svc2.close()


def test_absent_server_raise_or_uniform_fallback(sock_dir, open_session):
    c = make_client(open_session, sock_dir, "nobody", wait=0, discovery_timeout_s=0.2, timeout_s=0.5)
    for cls in (SequentialTransfer, PrefetchTransfer):
        t = cls(c, 2, draw_for(2), TransferConfig(model="uniform", timeout_s=0.5))
        t0 = time.perf_counter()
        with pytest.raises(WindUnavailableError, match="wind_server serve"):
            t.next_episodes([0, 1])
        assert time.perf_counter() - t0 < 2.0
        u = cls(c, 2, draw_for(2), TransferConfig(model="uniform", timeout_s=0.5, fallback="uniform"))
        eps = u.next_episodes([0, 1])
        assert [e[2].model for e in eps] == ["uniform-fallback"] * 2 and u.stats["uniform_fallbacks"] == 2
        assert np.allclose(eps[0][2].ux, eps[0][1].velocity_ms()[0])
    with pytest.raises(ValueError, match="fallback"):
        TransferConfig(fallback="zero")


def test_slot_eviction_is_seen_as_no_slot(sock_dir, open_session):
    """max_slots=4 with 6 envs in all: evicted slots answer no_slot and the envs fall back to blocking solves
    (LRU over a working set larger than the cache evicts further slots while the first client re-stores)."""
    _, svc = start_replica(open_session, sock_dir, "w1", max_slots=N_ENVS)
    c1 = make_client(open_session, sock_dir, "w1")
    c2 = make_client(open_session, sock_dir, "w1")
    ids = list(range(N_ENVS))
    cfg = TransferConfig(model="uniform", timeout_s=5.0)
    t1 = PrefetchTransfer(c1, N_ENVS, draw_for(N_ENVS), cfg)
    t1.next_episodes(ids)
    PrefetchTransfer(c2, 2, draw_for(2), cfg).next_episodes([0, 1])
    assert svc.slots == N_ENVS
    eps = t1.next_episodes(ids)
    _check(eps, ids)
    assert t1.stats["slot_lost"] >= 2 and t1.stats["slot_lost"] + t1.stats["prefetch_hits"] == N_ENVS
    assert svc.slots == N_ENVS
    svc.close()
