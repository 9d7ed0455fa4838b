"""Shared zenoh fixtures: real sessions over unix sockets in a short temp dir, always closed (an unclosed
session keeps its threads and sockets and can hang the interpreter at exit)."""
from __future__ import annotations

import shutil
import tempfile
from typing import Callable, Iterator

import pytest


@pytest.fixture
def sock_dir() -> Iterator[str]:
    """A short directory for unix sockets (paths must stay under 108 bytes)."""
    d = tempfile.mkdtemp(prefix="wz", dir="/tmp")
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def open_session() -> Iterator[Callable]:
    """Factory ``open_session(ZenohSessionConfig) -> zenoh.Session``; every session is closed at teardown."""
    sessions = []

    def _open(cfg):
        s = cfg.open()
        sessions.append(s)
        return s

    try:
        yield _open
    finally:
        for s in reversed(sessions):
            s.close()
