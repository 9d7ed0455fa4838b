"""The client checks every field it receives: an impostor replica answering with NaN fields or the wrong grid is
never used; the request goes to a replica that answers correctly (or fails with a named error)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from protocol import keys
from protocol.client import InvalidReplyError, check_field_reply
from protocol.codec import decode, encode
from protocol.layout import DISTRICT_SIZE_M, WindCondition, random_layout
from protocol.schemas import SolveRequest, WindField, WindFieldReply
from tests.integration.helpers import make_client, replica_cfg, start_replica


def start_impostor(open_session, sock_dir: str, name: str) -> tuple:
    """Not our service (which refuses to send its own model's NaN fields): a bare process on the replica keys
    that announces itself and answers every solve with a NaN field of the asked grid."""
    s = open_session(replica_cfg(sock_dir, name))
    token = s.liveliness().declare_token(keys.replica_key(name))     # kept by the caller: dropped = undeclared
    q = s.declare_queryable(keys.solve_key(name))

    def serve() -> None:
        try:
            for query in q:
                req = decode(query.payload.to_bytes())
                nan = np.full((req.n, req.n), np.nan, np.float32)
                query.reply(query.key_expr, encode(WindFieldReply(req.request_id, req.env_slot, req.epoch, req.n,
                                                                   DISTRICT_SIZE_M / req.n, nan, nan,
                                                                   model="uniform", replica_id=name)))
                query.drop()
        except Exception:       # noqa: BLE001  the session closed at teardown
            return

    threading.Thread(target=serve, daemon=True).start()
    return token, q


def _reply(ux: np.ndarray, n: int) -> WindFieldReply:
    return WindFieldReply("r", 0, 0, n, 914.4 / n, ux, np.zeros_like(ux))


def test_check_field_reply_hand_computed() -> None:
    req = SolveRequest("r", "c", 0, 0, random_layout(1, n_buildings=3), WindCondition(0.0, 5.0), n=8)
    assert check_field_reply(_reply(np.full((8, 8), 5.0, np.float32), 8), req) is None
    assert "grid" in check_field_reply(_reply(np.zeros((4, 4), np.float32), 4), req)
    bad = np.zeros((8, 8), np.float32)
    bad[3, 3] = np.nan
    assert "NaN" in check_field_reply(_reply(bad, 8), req)
    fast = np.zeros((8, 8), np.float32)
    fast[0, 0] = 21.5                                  # bound: 4 x 5 m/s + 1 m/s = 21 m/s
    assert "bound 21" in check_field_reply(_reply(fast, 8), req)
    fast[0, 0] = 20.9
    assert check_field_reply(_reply(fast, 8), req) is None


def test_impostor_replies_are_never_used(sock_dir, open_session) -> None:
    """(A wrong grid never leaves our own server, which checks its backend's shape; the unit test above covers
    the client's grid check for anyone else's.)"""
    held = start_impostor(open_session, sock_dir, "impostor")
    start_replica(open_session, sock_dir, "good")
    c = make_client(open_session, sock_dir, "impostor", "good", wait=2, max_attempts=2)
    lay = random_layout(2, n_buildings=5)
    for k in range(6):                                 # round robin: half the first attempts hit the impostor
        f = c.solve(lay, WindCondition(10.0 * k, 5.0), model="uniform")
        assert isinstance(f, WindField) and np.isfinite(f.ux).all() and f.ux.shape == (128, 128)
    assert held


def test_only_an_impostor_fails_with_a_named_error(sock_dir, open_session) -> None:
    held = start_impostor(open_session, sock_dir, "impostor")
    c = make_client(open_session, sock_dir, "impostor", max_attempts=1)
    with pytest.raises(InvalidReplyError, match="NaN or infinite velocities; the field was not used"):
        c.solve(random_layout(2, n_buildings=5), WindCondition(0.0, 5.0), model="uniform")
    assert held
