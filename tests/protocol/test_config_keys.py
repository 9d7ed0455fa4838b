"""Session settings (env, CLI, zenoh readback) and key expressions."""
from __future__ import annotations

import argparse
import json
import time

import pytest

from protocol import keys
from protocol.config import DEFAULT_ENDPOINT, ZenohSessionConfig, add_cli_args, from_cli


def test_defaults_are_loopback_and_scouting_off():
    s, c = ZenohSessionConfig.server_default(), ZenohSessionConfig.client_default()
    assert s.listen == (DEFAULT_ENDPOINT,) == ("tcp/127.0.0.1:7447",) and s.connect == ()
    assert c.connect == (DEFAULT_ENDPOINT,) and c.listen == ()
    z = c.to_zenoh()
    assert json.loads(z.get_json("scouting/multicast/enabled")) is False
    assert json.loads(z.get_json("listen/endpoints")) == []
    assert json.loads(z.get_json("connect/endpoints")) == [DEFAULT_ENDPOINT]
    assert json.loads(ZenohSessionConfig(shared_memory=False).to_zenoh().get_json(
        "transport/shared_memory/enabled")) is False


def test_env_overrides():
    env = {"WINDSAR_ZENOH_MODE": "client", "WINDSAR_ZENOH_CONNECT": "tcp/10.0.0.5:7447, tcp/10.0.0.6:7447",
           "WINDSAR_ZENOH_SHM": "0"}
    c = ZenohSessionConfig.from_env("client", env)
    assert c == ZenohSessionConfig("client", (), ("tcp/10.0.0.5:7447", "tcp/10.0.0.6:7447"), False)
    s = ZenohSessionConfig.from_env("server", {"WINDSAR_ZENOH_LISTEN": "tcp/0.0.0.0:7448"})
    assert s.listen == ("tcp/0.0.0.0:7448",) and s.mode == "peer"
    with pytest.raises(ValueError, match="WINDSAR_ZENOH_SHM"):
        ZenohSessionConfig.from_env("client", {"WINDSAR_ZENOH_SHM": "maybe"})


def test_cli_flags(monkeypatch):
    for k in ("WINDSAR_ZENOH_MODE", "WINDSAR_ZENOH_CONNECT", "WINDSAR_ZENOH_LISTEN", "WINDSAR_ZENOH_SHM"):
        monkeypatch.delenv(k, raising=False)
    ap = argparse.ArgumentParser()
    add_cli_args(ap)
    a = ap.parse_args(["--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447", "--no-shm"])
    assert from_cli(a, "client") == ZenohSessionConfig("client", (), ("tcp/router:7447",), False)
    a = ap.parse_args(["--zenoh-listen", "tcp/127.0.0.1:9000", "--zenoh-connect", ""])
    assert from_cli(a, "server") == ZenohSessionConfig("peer", ("tcp/127.0.0.1:9000",), (), True)


def test_invalid_configs():
    with pytest.raises(ValueError, match="mode"):
        ZenohSessionConfig(mode="mesh")
    with pytest.raises(ValueError, match="connect"):
        ZenohSessionConfig(mode="client")


def test_unix_socket_pair_connects(sock_dir, open_session):
    srv, cli = ZenohSessionConfig.unix_socket_pair(sock_dir)
    assert srv.listen == (f"unixsock-stream/{sock_dir}/windsar.sock",) and cli.connect == srv.listen
    a, b = open_session(srv), open_session(cli)
    q = a.declare_queryable("t/echo")
    got: list[bytes] = []
    for _ in range(200):  # the link comes up asynchronously: retry until the query reaches the queryable
        replies = b.get("t/echo", timeout=2.0)
        time.sleep(0.01)
        query = q.try_recv()
        if query is not None:
            with query:
                query.reply("t/echo", b"pong")
            got = [r.ok.payload.to_bytes() for r in replies]
            break
        list(replies)
    assert got == [b"pong"]


def test_keys():
    assert keys.solve_key("w1") == "windsar/wind/solve/w1"
    assert keys.replica_key("w1") == "windsar/wind/replica/w1"
    assert keys.health_key("w1") == "windsar/wind/health/w1"
    assert keys.replica_of("windsar/wind/replica/w-2") == "w-2"
    for bad in ("", "a/b", "a*", "x" * 65):
        with pytest.raises(ValueError):
            keys.solve_key(bad)
