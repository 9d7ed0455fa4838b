"""Helpers for the integration tests: a wind replica on its own unix socket, and a client connected to several."""
from __future__ import annotations

from protocol.client import ClientConfig, WindClient
from protocol.config import ZenohSessionConfig
from protocol.layout import WindCondition, random_layout
from wind_server.backends import Backend, UniformBackend
from wind_server.service import ServiceConfig, WindService


def replica_cfg(sock_dir: str, name: str) -> ZenohSessionConfig:
    return ZenohSessionConfig(listen=(f"unixsock-stream/{sock_dir}/{name}.sock",), shared_memory=False)


def client_cfg(sock_dir: str, *names: str) -> ZenohSessionConfig:
    return ZenohSessionConfig(connect=tuple(f"unixsock-stream/{sock_dir}/{n}.sock" for n in names),
                              shared_memory=False)


def start_replica(open_session, sock_dir: str, name: str, backend: Backend | None = None, **kw):
    """(session, WindService) of replica ``name``; the session closes at fixture teardown."""
    s = open_session(replica_cfg(sock_dir, name))
    return s, WindService(s, backend or UniformBackend(), ServiceConfig(replica_id=name, **kw))


def make_client(open_session, sock_dir: str, *names: str, wait: int = 1, **kw) -> WindClient:
    c = WindClient(open_session(client_cfg(sock_dir, *names)), ClientConfig(**kw))
    if wait:
        c.wait_for_replicas(wait, timeout_s=5.0)
    return c


def draw_for(num_envs: int):
    """draw(env) -> (layout, wind) with a distinct wind angle per (env, call): angle = 7 * env + 1 * call."""
    calls = [0] * num_envs
    lay = random_layout(3, n_buildings=10)

    def draw(env: int):
        calls[env] += 1
        return lay, WindCondition(angle_deg=float(7 * env + calls[env]), speed_ms=5.0)

    return draw
