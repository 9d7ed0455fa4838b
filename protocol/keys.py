"""Key expressions of the wind service (this docstring is their documentation).

- ``windsar/wind/solve/<replica_id>``: queryable of one wind replica (declared ``complete=True``). A client sends an
  encoded ``SolveRequest`` or ``PrefetchRequest`` with ``get(..., consolidation=NONE)`` to ONE replica's key and
  gets one reply: ``WindFieldReply``, ``PrefetchAck`` or ``ErrorReply``. zenoh does not load-balance queryables, so the
  client picks the replica itself (round-robin over the live ones; a prefetch slot pins an env to its replica).
- ``windsar/wind/replica/<replica_id>``: liveliness token of a replica, declared once its queryables are ready and
  undeclared on shutdown (zenoh also drops it ~10 ms after the process dies). Clients subscribe to
  ``windsar/wind/replica/*`` with ``history=True`` to track the live set.
- ``windsar/wind/health/<replica_id>``: queryable answering an encoded ``HealthRequest`` with a ``HealthReply``.

``<replica_id>`` is one key chunk: letters, digits, ``-`` and ``_`` only (``validate_replica_id``).
"""
from __future__ import annotations

import re

PREFIX = "windsar/wind"
SOLVE_ALL = f"{PREFIX}/solve/*"
REPLICA_ALL = f"{PREFIX}/replica/*"
HEALTH_ALL = f"{PREFIX}/health/*"
_ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def validate_replica_id(replica_id: str) -> str:
    """Return ``replica_id`` or raise ValueError saying which characters are allowed."""
    if not isinstance(replica_id, str) or not _ID_RE.match(replica_id):
        raise ValueError(f"replica id {replica_id!r} is invalid: use 1-64 letters, digits, '-' or '_'")
    return replica_id


def solve_key(replica_id: str) -> str:
    """Queryable key for solve/prefetch requests to one replica."""
    return f"{PREFIX}/solve/{validate_replica_id(replica_id)}"


def replica_key(replica_id: str) -> str:
    """Liveliness token key of one replica."""
    return f"{PREFIX}/replica/{validate_replica_id(replica_id)}"


def health_key(replica_id: str) -> str:
    """Health queryable key of one replica."""
    return f"{PREFIX}/health/{validate_replica_id(replica_id)}"


def replica_of(key: str) -> str:
    """The replica id (last chunk) of a solve/replica/health key."""
    return str(key).rsplit("/", 1)[-1]
