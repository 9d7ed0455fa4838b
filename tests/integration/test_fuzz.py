"""Garbled payloads to a running server: every one answered with an error reply or a clean timeout; it stays up."""
from __future__ import annotations

import json

import numpy as np
import pytest
import zenoh

from benchmarks.fuzz_server import main as fuzz_main
from benchmarks.fuzz_server import payloads
from protocol import keys
from protocol.codec import decode
from protocol.layout import WindCondition, random_layout
from protocol.schemas import ErrorReply, WindFieldReply
from tests.integration.helpers import make_client, start_replica


def test_fuzz_in_process_server_stays_up(sock_dir, open_session):
    _, svc = start_replica(open_session, sock_dir, "w1")
    c = make_client(open_session, sock_dir, "w1")
    kinds: dict[str, int] = {}
    for kind, b in payloads(np.random.default_rng(1), 600):
        replies = list(c.session.get(keys.solve_key("w1"), payload=b, timeout=2.0,
                                     consolidation=zenoh.ConsolidationMode.NONE))
        assert len(replies) == 1 and replies[0].ok is not None, kind
        m = decode(replies[0].ok.payload.to_bytes())
        assert isinstance(m, (ErrorReply, WindFieldReply)) or type(m).__name__ == "PrefetchAck", (kind, m)
        kinds[kind] = kinds.get(kind, 0) + 1
    assert len(kinds) >= 7 and svc.solver.alive
    assert c.solve(random_layout(1), WindCondition(0.0, 5.0), model="uniform").ux.shape == (128, 128)
    svc.close()


@pytest.mark.slow
def test_fuzz_10000_payloads_subprocess(tmp_path):
    out = tmp_path / "fuzz.json"
    assert fuzz_main(["--count", "10000", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["server_alive_after"] and res["server_exit_code_on_sigterm"] == 0
    assert sum(res["outcomes"].values()) == 10000
    assert set(res["outcomes"]) <= {"client_timeout", "valid_field", "valid:PrefetchAck"} | {
        k for k in res["outcomes"] if k.startswith("error:")}
    assert res["rss_growth_kb_after_warmup"] < 64 * 1024
