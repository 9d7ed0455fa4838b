"""Session hardening over real zenoh: with authentication on, a client without (or with wrong) credentials cannot
reach the wind service while an authenticated one can; an oversized query is dropped by the link before it is
buffered and the service keeps answering; credentials come from the environment and are never written out."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import zenoh

from protocol.client import ClientConfig, WindClient
from protocol.config import ZenohSessionConfig
from wind_server.backends import UniformBackend
from wind_server.service import ServiceConfig, WindService

from .helpers import client_cfg, replica_cfg


@pytest.fixture()
def users(tmp_path: Path) -> Path:
    p = tmp_path / "users.txt"
    p.write_text("windsar:s3cret\n")
    return p


def _client(open_session, cfg: ZenohSessionConfig) -> WindClient:
    return WindClient(open_session(cfg), ClientConfig(timeout_s=1.0, discovery_timeout_s=1.0))


def test_unauthenticated_clients_cannot_reach_the_service(open_session, sock_dir, users: Path) -> None:
    srv_cfg = replace(replica_cfg(sock_dir, "auth"), user="windsar", password="s3cret", user_dictionary=str(users))
    WindService(open_session(srv_cfg), UniformBackend(), ServiceConfig(replica_id="auth"))
    base = client_cfg(sock_dir, "auth")
    for bad in (base, replace(base, user="windsar", password="wrong")):
        assert _client(open_session, bad).health(timeout_s=1.0) == []
    good = _client(open_session, replace(base, user="windsar", password="s3cret"))
    good.wait_for_replicas(1, timeout_s=5.0)
    assert [h.replica_id for h in good.health(timeout_s=2.0)] == ["auth"]


def test_an_oversized_query_is_dropped_and_the_service_keeps_answering(open_session, sock_dir) -> None:
    limit = 256 * 1024
    srv_cfg = replace(replica_cfg(sock_dir, "small"), max_message_bytes=limit)
    WindService(open_session(srv_cfg), UniformBackend(), ServiceConfig(replica_id="small"))
    client = _client(open_session, client_cfg(sock_dir, "small"))
    client.wait_for_replicas(1, timeout_s=5.0)
    big = b"\x00" * (4 * limit)
    replies = list(client.session.get("windsar/wind/solve/small", payload=big, timeout=1.0))
    assert replies == [] or all(r.ok is None for r in replies)
    assert [h.replica_id for h in client.health(timeout_s=2.0)] == ["small"]


def test_credentials_come_from_the_environment_and_are_not_written(users: Path) -> None:
    env = {"WINDSAR_ZENOH_USER": "windsar", "WINDSAR_ZENOH_PASSWORD": "s3cret",
           "WINDSAR_ZENOH_USER_DICT": str(users), "WINDSAR_ZENOH_MAX_MESSAGE_BYTES": str(1 << 20)}
    cfg = ZenohSessionConfig.from_env("server", env)
    assert (cfg.user, cfg.password, cfg.max_message_bytes) == ("windsar", "s3cret", 1 << 20)
    assert cfg.to_json_dict()["password"] == "***" and "s3cret" not in repr(cfg)
    assert isinstance(cfg.to_zenoh(), zenoh.Config)
    kept = ZenohSessionConfig(connect=("tcp/127.0.0.1:7999",)).with_env(
        {"WINDSAR_ZENOH_CONNECT": "tcp/10.0.0.5:7447", **env}, endpoints=False)
    assert kept.connect == ("tcp/127.0.0.1:7999",) and kept.user == "windsar"
    with pytest.raises(ValueError, match="both"):
        ZenohSessionConfig(user="windsar")
    with pytest.raises(ValueError, match="no such file"):
        ZenohSessionConfig(user_dictionary="/nonexistent/users.txt")


def _certs(folder: Path) -> tuple[Path, Path, Path]:
    """A throw-away CA and a server certificate for localhost / 127.0.0.1 (openssl)."""
    import subprocess

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=windsar-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "srv.key", "-out", "srv.csr", "-subj", "/CN=localhost")
    (folder / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("x509", "-req", "-in", "srv.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out", "srv.pem",
        "-days", "2", "-extfile", "ext.cnf")
    return folder / "ca.pem", folder / "srv.pem", folder / "srv.key"


@pytest.mark.skipif(__import__("shutil").which("openssl") is None, reason="needs openssl to make test certificates")
def test_tls_endpoint_reaches_the_service_only_with_the_ca(open_session, tmp_path: Path) -> None:
    import socket

    ca, cert, key = _certs(tmp_path)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tls/localhost:{port}"
    srv = ZenohSessionConfig(listen=(ep,), shared_memory=False, tls_cert=str(cert), tls_key=str(key),
                             tls_root_ca=str(ca))
    WindService(open_session(srv), UniformBackend(), ServiceConfig(replica_id="tls"))
    good = _client(open_session, ZenohSessionConfig(connect=(ep,), shared_memory=False, tls_root_ca=str(ca)))
    good.wait_for_replicas(1, timeout_s=5.0)
    assert [h.replica_id for h in good.health(timeout_s=2.0)] == ["tls"]
    stranger = _client(open_session, ZenohSessionConfig(connect=(ep,), shared_memory=False))
    assert stranger.health(timeout_s=1.0) == []
