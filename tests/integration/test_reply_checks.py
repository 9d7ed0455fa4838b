"""The client checks every field it receives: an impostor replica answering with NaN fields or the wrong grid is
never used; the request goes to a replica that answers correctly (or fails with a named error)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from protocol.client import InvalidReplyError, check_field_reply
from protocol.layout import WindCondition, random_layout
from protocol.schemas import SolveRequest, WindField, WindFieldReply
from tests.integration.helpers import make_client, start_replica
from wind_server.backends import UniformBackend


class NaNBackend(UniformBackend):
    name = "uniform"

    def compute(self, layouts, winds, n=128, include_p=False):
        return [replace(f, ux=np.full_like(f.ux, np.nan)) for f in super().compute(layouts, winds, n, include_p)]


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
    start_replica(open_session, sock_dir, "impostor", NaNBackend())
    start_replica(open_session, sock_dir, "good")
    c = make_client(open_session, sock_dir, "impostor", "good", wait=2, max_attempts=2)
    lay = random_layout(2, n_buildings=5)
    for k in range(6):                                 # round robin: half the first attempts hit the impostor
        f = c.solve(lay, WindCondition(10.0 * k, 5.0), model="uniform")
        assert isinstance(f, WindField) and np.isfinite(f.ux).all() and f.ux.shape == (128, 128)


def test_only_an_impostor_fails_with_a_named_error(sock_dir, open_session) -> None:
    start_replica(open_session, sock_dir, "impostor", NaNBackend())
    c = make_client(open_session, sock_dir, "impostor", max_attempts=1)
    with pytest.raises(InvalidReplyError, match="NaN or infinite velocities; the field was not used"):
        c.solve(random_layout(2, n_buildings=5), WindCondition(0.0, 5.0), model="uniform")
