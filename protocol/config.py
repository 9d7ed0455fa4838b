"""zenoh session settings of every WindSAR process: explicit mode and endpoints, multicast scouting always off.

Defaults are loopback only: the wind server (``ZenohSessionConfig.server_default()``) is a peer listening on
``tcp/127.0.0.1:7447``; a simulator/trainer (``client_default()``) is a peer connecting to it and listening nowhere.
Across machines run one zenoh router per host and make every process a client of its local router, e.g.
``WINDSAR_ZENOH_MODE=client WINDSAR_ZENOH_CONNECT=tcp/10.0.0.5:7447`` or the CLI flags of ``add_cli_args``.

Environment variables (override the defaults, CLI flags override them):
``WINDSAR_ZENOH_MODE`` (peer|client|router), ``WINDSAR_ZENOH_CONNECT`` / ``WINDSAR_ZENOH_LISTEN`` (comma-separated
endpoints; empty string = none), ``WINDSAR_ZENOH_SHM`` (1/0: zenoh shared memory for same-host messages >= 3 KB),
``WINDSAR_ZENOH_MAX_MESSAGE_BYTES`` (largest message a link reassembles; larger ones are dropped before they are
buffered), and across machines ``WINDSAR_ZENOH_USER`` / ``WINDSAR_ZENOH_PASSWORD`` (user/password authentication
of every session; the accepting side also needs ``WINDSAR_ZENOH_USER_DICT``, a file of ``user:password`` lines) and
``WINDSAR_ZENOH_TLS_ROOT_CA`` / ``WINDSAR_ZENOH_TLS_CERT`` / ``WINDSAR_ZENOH_TLS_KEY`` (PEM files for ``tls/host:port``
endpoints). Credentials are read from the environment only, never from command lines (visible in ``ps``).
Tests use ``unix_socket_pair(dir)``: a unix socket needs no port, so parallel tests cannot collide.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_MAX_MESSAGE_BYTES = 4 * 1024 * 1024
"""Largest message a link reassembles (the codec's own limit is 1 MiB; a field reply is ~200 KB)."""
_MODES = ("peer", "client", "router")


def _split(value: str) -> tuple[str, ...]:
    return tuple(e.strip() for e in value.split(",") if e.strip())


_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_PATH_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock", "serial")
ENDPOINT_EXPECTED = "a zenoh locator: tcp/HOST:PORT (or udp, tls, quic, ws; port 1-65535) or unixsock-stream/PATH"
_HOST = re.compile(r"^(\[[0-9A-Fa-f:.%\w]+\]|[A-Za-z0-9]([A-Za-z0-9.\-_]*[A-Za-z0-9])?)$")


def endpoint_problem(text: str) -> str | None:
    """None for a well-formed zenoh endpoint (``tcp/127.0.0.1:7447``, ``udp/[::1]:7447``,
    ``unixsock-stream/PATH``; a ``?metadata`` / ``#config`` tail is allowed), else what is expected."""
    loc = str(text).strip().split("#", 1)[0].split("?", 1)[0]
    proto, sep, addr = loc.partition("/")
    if not sep or not addr:
        return ENDPOINT_EXPECTED
    if proto in _PATH_PROTOCOLS:
        return None
    if proto not in _IP_PROTOCOLS:
        return f"{ENDPOINT_EXPECTED} ({proto!r} is no zenoh protocol)"
    host, colon, port = addr.rpartition(":")
    if not colon or not _HOST.match(host):
        return f"{ENDPOINT_EXPECTED} ({addr!r} is not HOST:PORT)"
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"{ENDPOINT_EXPECTED} (port {port!r} is not in 1-65535)"
    return None


def endpoint_list(text: str) -> tuple[str, ...]:
    """``argparse`` ``type=`` of a comma-separated endpoint list ('' = none); a bad one is an argparse error."""
    eps = _split(text)
    for ep in eps:
        problem = endpoint_problem(ep)
        if problem:
            raise argparse.ArgumentTypeError(f"expected {problem}, got {ep!r}")
    return eps


@dataclass(frozen=True)
class ZenohSessionConfig:
    """One zenoh session: ``mode`` peer|client|router, ``listen``/``connect`` endpoint tuples,
    ``shared_memory`` (zenoh SHM transport; both ends need it), ``adminspace`` (off unless a test reads ports).
    Multicast scouting is always disabled (not a field on purpose)."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    shared_memory: bool = True
    adminspace: bool = False
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    user: str = ""                   # user/password authentication (both ends); "" = off
    password: str = field(default="", repr=False)
    user_dictionary: str = ""        # accepting side: file of "user:password" lines
    tls_root_ca: str = ""            # PEM files for tls/ endpoints
    tls_cert: str = ""
    tls_key: str = ""

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"zenoh mode {self.mode!r} unknown; use one of {_MODES}")
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))
        if self.mode == "client" and not self.connect:
            raise ValueError("zenoh client mode needs a connect endpoint (e.g. tcp/127.0.0.1:7447 of a router)")
        if self.mode == "client" and self.listen:
            raise ValueError("zenoh client mode cannot listen; drop the listen endpoints or use mode 'peer'")
        if not 64 * 1024 <= self.max_message_bytes <= 1 << 30:
            raise ValueError(f"max_message_bytes {self.max_message_bytes}: use 64 KiB .. 1 GiB (a 128 x 128 field "
                             "reply is ~200 KB)")
        if bool(self.user) != bool(self.password):
            raise ValueError("zenoh authentication needs both WINDSAR_ZENOH_USER and WINDSAR_ZENOH_PASSWORD")
        for name in ("user_dictionary", "tls_root_ca", "tls_cert", "tls_key"):
            path = getattr(self, name)
            if path and not Path(path).is_file():
                raise ValueError(f"zenoh {name}: no such file {path}")

    @staticmethod
    def server_default() -> "ZenohSessionConfig":
        """Wind-server side: peer listening on loopback tcp/127.0.0.1:7447."""
        return ZenohSessionConfig(mode="peer", listen=(DEFAULT_ENDPOINT,))

    @staticmethod
    def client_default() -> "ZenohSessionConfig":
        """Simulator side: peer connecting to tcp/127.0.0.1:7447, listening nowhere."""
        return ZenohSessionConfig(mode="peer", connect=(DEFAULT_ENDPOINT,))

    @staticmethod
    def unix_socket_pair(directory: str | Path, name: str = "windsar",
                         shared_memory: bool = False) -> tuple["ZenohSessionConfig", "ZenohSessionConfig"]:
        """(server, client) configs over ``unixsock-stream/<directory>/<name>.sock`` (for tests)."""
        ep = f"unixsock-stream/{Path(directory) / name}.sock"
        return (ZenohSessionConfig(listen=(ep,), shared_memory=shared_memory),
                ZenohSessionConfig(connect=(ep,), shared_memory=shared_memory))

    def with_env(self, env: Mapping[str, str] | None = None, endpoints: bool = True) -> "ZenohSessionConfig":
        """This config with the WINDSAR_ZENOH_* environment variables applied; ``endpoints=False`` keeps this
        config's mode and endpoints (a session to a server this process started) and takes the rest (credentials,
        TLS, limits, SHM)."""
        env = os.environ if env is None else env
        kw: dict[str, Any] = {}
        if not endpoints:
            env = {k: v for k, v in env.items()
                   if k not in ("WINDSAR_ZENOH_MODE", "WINDSAR_ZENOH_CONNECT", "WINDSAR_ZENOH_LISTEN")}
        if "WINDSAR_ZENOH_MODE" in env:
            kw["mode"] = env["WINDSAR_ZENOH_MODE"].strip()
        if "WINDSAR_ZENOH_CONNECT" in env:
            kw["connect"] = _split(env["WINDSAR_ZENOH_CONNECT"])
        if "WINDSAR_ZENOH_LISTEN" in env:
            kw["listen"] = _split(env["WINDSAR_ZENOH_LISTEN"])
        elif kw.get("mode") == "client":
            kw["listen"] = ()
        for var, name in (("WINDSAR_ZENOH_USER", "user"), ("WINDSAR_ZENOH_PASSWORD", "password"),
                          ("WINDSAR_ZENOH_USER_DICT", "user_dictionary"), ("WINDSAR_ZENOH_TLS_ROOT_CA", "tls_root_ca"),
                          ("WINDSAR_ZENOH_TLS_CERT", "tls_cert"), ("WINDSAR_ZENOH_TLS_KEY", "tls_key")):
            if var in env:
                kw[name] = env[var].strip()
        if "WINDSAR_ZENOH_MAX_MESSAGE_BYTES" in env:
            try:
                kw["max_message_bytes"] = int(env["WINDSAR_ZENOH_MAX_MESSAGE_BYTES"])
            except ValueError:
                raise ValueError("WINDSAR_ZENOH_MAX_MESSAGE_BYTES: an integer number of bytes") from None
        if "WINDSAR_ZENOH_SHM" in env:
            v = env["WINDSAR_ZENOH_SHM"].strip().lower()
            if v not in ("0", "1", "true", "false", "on", "off"):
                raise ValueError(f"WINDSAR_ZENOH_SHM={v!r}: use 1 or 0")
            kw["shared_memory"] = v in ("1", "true", "on")
        return dataclasses.replace(self, **kw)

    @staticmethod
    def from_env(role: str = "client", env: Mapping[str, str] | None = None) -> "ZenohSessionConfig":
        """The ``role`` default ("server" or "client") with the environment variables applied."""
        base = ZenohSessionConfig.server_default() if role == "server" else ZenohSessionConfig.client_default()
        return base.with_env(env)

    def to_zenoh(self) -> zenoh.Config:
        """The zenoh.Config: mode, endpoints, scouting off, SHM on/off."""
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/shared_memory/enabled", "true" if self.shared_memory else "false")
        conf.insert_json5("adminspace/enabled", "true" if self.adminspace else "false")
        conf.insert_json5("transport/link/rx/max_message_size", str(int(self.max_message_bytes)))
        if self.user:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password))
        if self.user_dictionary:
            conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(self.user_dictionary))
        if self.tls_root_ca:
            conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(self.tls_root_ca))
        if self.tls_cert and self.tls_key:
            conf.insert_json5("transport/link/tls/listen_certificate", json.dumps(self.tls_cert))
            conf.insert_json5("transport/link/tls/listen_private_key", json.dumps(self.tls_key))
        return conf

    def open(self) -> zenoh.Session:
        """Open a session (the caller closes it: ``with cfg.open() as s:`` or ``try/finally: s.close()``)."""
        return zenoh.open(self.to_zenoh())

    def to_json_dict(self) -> dict[str, Any]:
        """The settings for logs and results (the password is never written)."""
        d = dataclasses.asdict(self)
        d["password"] = "***" if self.password else ""
        return d


def add_cli_args(parser: argparse.ArgumentParser) -> None:
    """Add --zenoh-mode, --zenoh-listen, --zenoh-connect (comma-separated endpoints), --shm/--no-shm."""
    g = parser.add_argument_group("zenoh (defaults: loopback tcp/127.0.0.1:7447, then WINDSAR_ZENOH_* env)")
    g.add_argument("--zenoh-mode", choices=_MODES, default=None, help="session mode (peer|client|router)")
    g.add_argument("--zenoh-listen", default=None, type=_checked_list,
                   help="comma-separated listen endpoints ('' = none)")
    g.add_argument("--zenoh-connect", default=None, type=_checked_list,
                   help="comma-separated connect endpoints, e.g. tcp/host:7447")
    g.add_argument("--shm", dest="zenoh_shm", action="store_true", default=None, help="zenoh shared memory on")
    g.add_argument("--no-shm", dest="zenoh_shm", action="store_false", help="zenoh shared memory off (pure TCP)")


def _checked_list(text: str) -> str:
    """The flag's text, once every endpoint in it is well formed (``from_cli`` splits it)."""
    endpoint_list(text)
    return text


def from_cli(args: argparse.Namespace, role: str = "client") -> ZenohSessionConfig:
    """Role default, then environment variables, then the CLI flags of ``add_cli_args``."""
    cfg = ZenohSessionConfig.from_env(role)
    kw: dict[str, Any] = {}
    if getattr(args, "zenoh_mode", None) is not None:
        kw["mode"] = args.zenoh_mode
        if args.zenoh_mode == "client" and getattr(args, "zenoh_listen", None) is None:
            kw["listen"] = ()
    if getattr(args, "zenoh_listen", None) is not None:
        kw["listen"] = _split(args.zenoh_listen)
    if getattr(args, "zenoh_connect", None) is not None:
        kw["connect"] = _split(args.zenoh_connect)
    if getattr(args, "zenoh_shm", None) is not None:
        kw["shared_memory"] = bool(args.zenoh_shm)
    return dataclasses.replace(cfg, **kw)
