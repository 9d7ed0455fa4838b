"""Typed, versioned messages of the simulator <-> wind-server protocol (schema version ``SCHEMA_VERSION``).

Every message is a frozen dataclass; ``protocol.codec.encode`` turns one into MessagePack bytes and
``protocol.codec.decode`` turns bytes back into one (or raises ``CodecError``). Arrays travel as
``{"shape", "dtype", "data": bin}``; never pickle.

Messages (``kind`` tag on the wire in brackets):

- ``SolveRequest`` ("solve"): compute the field of one layout + wind now (paper Fig. 2a, sequential).
- ``PrefetchRequest`` ("prefetch"): the paper's parallel exchange (Fig. 2b). It carries the layout + wind of the
  coming epoch ``epoch`` and asks for the field of the epoch sent before (``collect_epoch``; -1 = nothing to collect,
  used once to prime the slot). The wind side keeps one memory slot per ``(client_id, env_slot)``, replies at once
  with the stored field, then computes the new one while the simulator flies its epoch.
- ``WindFieldReply`` ("field"): the grid (n, dx_m), ``ux``/``uy`` (and ``p`` when asked), compute time.
- ``PrefetchAck`` ("ack"): answer to a priming ``PrefetchRequest`` (nothing to hand back yet).
- ``ErrorReply`` ("error"): an ``ErrorCode``, a message saying what was wrong, the request id.
- ``HealthRequest`` ("health?") / ``HealthReply`` ("health"): liveness and counters of one replica.

Frames and units: arrays ``[iy, ix]`` over the district (origin SW corner, x east, y north), velocities m/s,
kinematic pressure m^2/s^2, cell side ``dx_m`` metres.
"""
from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Union

import numpy as np

from protocol.layout import DEFAULT_GRID_N, DISTRICT_RANGE_M, DISTRICT_SIZE_M

if TYPE_CHECKING:  # runtime import is lazy so that this module loads on its own
    from protocol.layout import Layout, WindCondition

SCHEMA_VERSION = 1
_DISTRICT_SIZE_M = DISTRICT_SIZE_M


MIN_FIELD_N = 4
"""Smallest wind grid a reader accepts (cells per side)."""
MAX_FIELD_SPEED_MS = 150.0
"""Largest |U| a wind field may hold (far above any urban wind; a larger value is a unit or solver error)."""


class FieldFileError(ValueError):
    """A wind-field file or array is malformed; the message names the file and what is wrong."""


def check_field_arrays(ux: np.ndarray, uy: np.ndarray, dx_m: float, source: str) -> None:
    """Raise :class:`FieldFileError` unless ``ux``, ``uy`` are equal square float grids of >= ``MIN_FIELD_N``
    cells, finite, with |U| <= ``MAX_FIELD_SPEED_MS``, and ``dx_m`` a positive cell size giving a district side in
    ``DISTRICT_RANGE_M``. ``source`` names the file (or message) in the error."""
    if ux.ndim != 2 or ux.shape[0] != ux.shape[1] or uy.shape != ux.shape:
        raise FieldFileError(f"{source}: Ux {ux.shape} and Uy {uy.shape} must be the same N x N grid")
    if not (np.issubdtype(ux.dtype, np.floating) and np.issubdtype(uy.dtype, np.floating)):
        raise FieldFileError(f"{source}: Ux / Uy must be floating point, got {ux.dtype} / {uy.dtype}")
    n = ux.shape[0]
    if n < MIN_FIELD_N:
        raise FieldFileError(f"{source}: a {n} x {n} grid is too coarse; need at least {MIN_FIELD_N} x {MIN_FIELD_N}")
    if not (np.isfinite(ux).all() and np.isfinite(uy).all()):
        raise FieldFileError(f"{source}: Ux / Uy hold NaN or infinite values")
    top = float(np.sqrt(np.max(ux.astype(np.float64) ** 2 + uy.astype(np.float64) ** 2)))
    if top > MAX_FIELD_SPEED_MS:
        raise FieldFileError(f"{source}: |U| reaches {top:.3g} m/s > {MAX_FIELD_SPEED_MS:g} m/s (wrong units?)")
    if not (math.isfinite(dx_m) and dx_m > 0):
        raise FieldFileError(f"{source}: dx_m must be a positive number of metres, got {dx_m}")
    lo, hi = DISTRICT_RANGE_M
    if not lo <= n * dx_m <= hi:
        raise FieldFileError(f"{source}: {n} cells x dx_m {dx_m:g} m = {n * dx_m:g} m, outside the sensible "
                             f"district range [{lo:g}, {hi:g}] m")


class ErrorCode(str, enum.Enum):
    """Error codes of ``ErrorReply`` (stable strings on the wire).

    - ``bad_message``: not decodable (not msgpack, wrong fields or types, garbled bytes).
    - ``schema_version``: the message's schema version is not ``SCHEMA_VERSION``.
    - ``too_large``: a size limit was exceeded (bytes, array elements, buildings, string length, nesting).
    - ``bad_layout``: the layout or wind was rejected (units, xmin >= xmax, outside district, non-finite, too many).
    - ``bad_request``: a well-formed request the server cannot serve (e.g. grid n the model does not support).
    - ``unknown_model``: the requested model is not the one this replica serves.
    - ``no_slot``: a ``PrefetchRequest`` asked for a field this replica does not hold (it restarted, evicted the
      slot, or never saw the priming request). The client falls back to a blocking ``SolveRequest``.
    - ``model_error``: the model raised while computing (or returned a malformed / non-finite field). Not retried.
    - ``busy``: the replica's queue is full; the client tries another replica, then waits (``outage_s``).
    - ``internal``: any other server-side failure; the server stays up.
    """

    BAD_MESSAGE = "bad_message"
    SCHEMA_VERSION = "schema_version"
    TOO_LARGE = "too_large"
    BAD_LAYOUT = "bad_layout"
    BAD_REQUEST = "bad_request"
    UNKNOWN_MODEL = "unknown_model"
    NO_SLOT = "no_slot"
    MODEL_ERROR = "model_error"
    BUSY = "busy"
    INTERNAL = "internal"


@dataclass(frozen=True, eq=False)
class WindField:
    """A 2D wind field over the district.

    ``ux``, ``uy``: (N, N) float32, ``[iy, ix]``, m/s, district frame, 0 in solid cells. ``dx_m``: cell side in
    metres (district_size_m / N). ``p``: (N, N) float32 kinematic pressure m^2/s^2 or None. ``model`` names the
    source ("surrogate" | "analytic" | "uniform" | "openfoam" | "file" | ...), ``compute_ms`` its compute time.
    """

    ux: np.ndarray
    uy: np.ndarray
    dx_m: float
    p: np.ndarray | None = None
    wind: "WindCondition | None" = None
    model: str = ""
    compute_ms: float = 0.0

    @property
    def n(self) -> int:
        """Cells per side."""
        return int(self.ux.shape[0])

    @staticmethod
    def uniform(wind: "WindCondition", n: int = DEFAULT_GRID_N,
                district_size_m: float = _DISTRICT_SIZE_M) -> "WindField":
        """The free-stream field: ``speed_ms`` along the wind direction everywhere (buildings ignored)."""
        if n < 1:
            raise ValueError(f"WindField.uniform: n must be >= 1, got {n}")
        angle_rad = np.deg2rad(float(wind.angle_deg))
        ux = np.full((n, n), float(wind.speed_ms) * np.cos(angle_rad), dtype=np.float32)
        uy = np.full((n, n), float(wind.speed_ms) * np.sin(angle_rad), dtype=np.float32)
        return WindField(ux=ux, uy=uy, dx_m=float(district_size_m) / n, p=None, wind=wind, model="uniform")

    @staticmethod
    def from_npz(path: str | Path) -> "WindField":
        """Load an npz with ``Ux``, ``Uy`` (float32, N x N) and ``dx_m`` (optional: district 914.4 m / N),
        optional ``p``; the wind comes from ``meta_json`` (angle_deg, speed_ms) when present."""
        from protocol.layout import WindCondition

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"wind field file {path} does not exist; give an npz with Ux, Uy, dx_m")
        with np.load(path, allow_pickle=False) as z:
            for key in ("Ux", "Uy"):
                if key not in z.files:
                    raise ValueError(f"{path}: missing array {key!r} (found {sorted(z.files)}); need Ux, Uy, dx_m")
            ux_raw, uy_raw = z["Ux"], z["Uy"]
            n = ux_raw.shape[0] if ux_raw.ndim >= 1 and ux_raw.shape[0] > 0 else 1
            dx_m = float(z["dx_m"]) if "dx_m" in z.files else _DISTRICT_SIZE_M / n
            check_field_arrays(ux_raw, uy_raw, dx_m, str(path))
            ux = np.ascontiguousarray(ux_raw, dtype=np.float32)
            uy = np.ascontiguousarray(uy_raw, dtype=np.float32)
            p = np.ascontiguousarray(z["p"], dtype=np.float32) if "p" in z.files else None
            wind = None
            if "meta_json" in z.files:
                meta = json.loads(str(z["meta_json"]))
                if "angle_deg" in meta and "speed_ms" in meta:
                    wind = WindCondition(angle_deg=float(meta["angle_deg"]), speed_ms=float(meta["speed_ms"]))
        return WindField(ux=ux, uy=uy, dx_m=dx_m, p=p, wind=wind, model="file")


@dataclass(frozen=True, eq=False)
class SolveRequest:
    """Compute the field of ``layout`` under ``wind`` with ``model`` and reply with it (blocking, Fig. 2a).

    ``env_slot`` (>= 0) and ``epoch`` (>= 0) identify the simulator env and its epoch; they are echoed back.
    ``n``: grid cells per side. ``include_p``: also send the pressure when the model has one.
    """

    request_id: str
    client_id: str
    env_slot: int
    epoch: int
    layout: "Layout"
    wind: "WindCondition"
    model: str = "surrogate"
    include_p: bool = False
    n: int = DEFAULT_GRID_N
    schema_version: int = SCHEMA_VERSION


@dataclass(frozen=True, eq=False)
class PrefetchRequest:
    """Parallel exchange (Fig. 2b): store ``layout``/``wind`` for epoch ``epoch`` in the slot of
    ``(client_id, env_slot)``, compute it in the background, and reply with the field of ``collect_epoch``
    (the layout sent the time before), or with ``PrefetchAck`` when ``collect_epoch`` is -1."""

    request_id: str
    client_id: str
    env_slot: int
    epoch: int
    collect_epoch: int
    layout: "Layout"
    wind: "WindCondition"
    model: str = "surrogate"
    include_p: bool = False
    n: int = DEFAULT_GRID_N
    schema_version: int = SCHEMA_VERSION


@dataclass(frozen=True, eq=False)
class WindFieldReply:
    """A computed field: ``n`` x ``n`` grid of side ``dx_m`` m; ``ux``/``uy`` (``p`` or None) float32
    ``[iy, ix]``; ``compute_ms`` the model time of the batch that produced it; ids echoed from the request."""

    request_id: str
    env_slot: int
    epoch: int
    n: int
    dx_m: float
    ux: np.ndarray
    uy: np.ndarray
    p: np.ndarray | None = None
    model: str = ""
    compute_ms: float = 0.0
    replica_id: str = ""
    schema_version: int = SCHEMA_VERSION

    def to_field(self, wind: "WindCondition | None" = None) -> WindField:
        """The reply as a ``WindField`` (arrays copied so that they are writable)."""
        return WindField(ux=np.array(self.ux, dtype=np.float32), uy=np.array(self.uy, dtype=np.float32),
                         dx_m=self.dx_m, p=None if self.p is None else np.array(self.p, dtype=np.float32),
                         wind=wind, model=self.model, compute_ms=self.compute_ms)


@dataclass(frozen=True)
class PrefetchAck:
    """Reply to a priming ``PrefetchRequest``: the slot for ``(env_slot, epoch)`` is stored and computing."""

    request_id: str
    env_slot: int
    epoch: int
    replica_id: str = ""
    schema_version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class ErrorReply:
    """A request failed: ``code`` (``ErrorCode``), ``message`` (what was wrong and what to do), the request id
    ("" when the request could not be decoded)."""

    code: ErrorCode
    message: str
    request_id: str = ""
    replica_id: str = ""
    schema_version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class HealthRequest:
    """Ask a replica for its ``HealthReply``."""

    request_id: str = ""
    schema_version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class HealthReply:
    """State of one replica: model served, uptime s, counters, memory slots held, largest batch seen."""

    replica_id: str
    model: str
    uptime_s: float
    requests: int = 0
    errors: int = 0
    batches: int = 0
    max_batch: int = 0
    slots: int = 0
    request_id: str = ""
    schema_version: int = SCHEMA_VERSION


Message = Union[SolveRequest, PrefetchRequest, WindFieldReply, PrefetchAck, ErrorReply, HealthRequest, HealthReply]
Request = Union[SolveRequest, PrefetchRequest, HealthRequest]
