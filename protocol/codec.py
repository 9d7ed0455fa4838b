"""MessagePack codec of the protocol messages (``protocol.schemas``); never pickle, never object arrays.

Wire form: one msgpack map ``{"v": SCHEMA_VERSION, "kind": <tag>, ...fields}``. Arrays are maps
``{"shape": [int, ...], "dtype": "<f4", "data": bin}`` with the dtype taken from a whitelist (``ALLOWED_DTYPES``);
layouts are the DESIGN.md JSON dict (``Layout.to_json_dict``, units "m"); winds ``{"angle_deg", "speed_ms"}``.

``decode`` turns ANY input into a message or raises ``CodecError`` (never another exception, never a hang): the
bytes are bounded first (``CodecLimits.max_bytes``), msgpack's own limits bound strings, bins, arrays and maps, ext
types are refused, nesting depth is checked, and every field is type-checked. ``CodecError.code`` is an
``ErrorCode`` (bad_message, schema_version, too_large, bad_layout) and ``request_id`` is filled when it was readable.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import msgpack
import numpy as np

from protocol.layout import MAX_BUILDINGS, Layout, LayoutError, WindCondition
from protocol.schemas import (
    SCHEMA_VERSION,
    ErrorCode,
    ErrorReply,
    HealthReply,
    HealthRequest,
    Message,
    PrefetchAck,
    PrefetchRequest,
    SolveRequest,
    WindFieldReply,
)

ALLOWED_DTYPES = frozenset({"<f2", "<f4", "<f8", "|u1", "<i4", "<i8"})
"""Array dtypes accepted on the wire (little-endian numeric only)."""


@dataclass(frozen=True)
class CodecLimits:
    """Size limits enforced by ``decode``.

    max_bytes: whole message (default 16 MiB; a 3 x 512 x 512 float32 field is 3 MiB).
    max_array_elements: elements of one array (512 x 512). max_grid_n: grid cells per side in a request.
    max_buildings_list: longest msgpack list (longer = too_large; above MAX_BUILDINGS = bad_layout naming the field).
    max_str_len: ids, model names (bytes). max_message_len: error texts. max_depth: map/list nesting.
    """

    max_bytes: int = 16 * 1024 * 1024
    max_array_elements: int = 512 * 512
    max_grid_n: int = 512
    max_list_len: int = 4 * MAX_BUILDINGS
    max_str_len: int = 256
    max_message_len: int = 4096
    max_map_len: int = 32
    max_depth: int = 6


DEFAULT_LIMITS = CodecLimits()


class CodecError(Exception):
    """The only exception ``decode`` raises: ``code`` (ErrorCode), a message, the request id when known."""

    def __init__(self, code: ErrorCode, message: str, request_id: str = "") -> None:
        super().__init__(f"{code.value}: {message}")
        self.code = code
        self.message = message
        self.request_id = request_id


# ----------------------------------------------------------------------------------------------- encoding
def _arr(a: np.ndarray) -> dict[str, Any]:
    a = np.ascontiguousarray(a)
    if a.dtype.str not in ALLOWED_DTYPES:
        a = a.astype(a.dtype.newbyteorder("<"))
        if a.dtype.str not in ALLOWED_DTYPES:
            raise TypeError(f"encode: dtype {a.dtype} is not in the wire whitelist {sorted(ALLOWED_DTYPES)}")
    return {"shape": list(a.shape), "dtype": a.dtype.str, "data": a.data.cast("B")}


def _wind(w: WindCondition) -> dict[str, float]:
    return {"angle_deg": float(w.angle_deg), "speed_ms": float(w.speed_ms)}


def _fields(msg: Message) -> tuple[str, dict[str, Any]]:
    if isinstance(msg, (SolveRequest, PrefetchRequest)):
        d = {"request_id": msg.request_id, "client_id": msg.client_id, "env_slot": int(msg.env_slot),
             "epoch": int(msg.epoch), "layout": msg.layout.to_json_dict(), "wind": _wind(msg.wind),
             "model": msg.model, "include_p": bool(msg.include_p), "n": int(msg.n)}
        if isinstance(msg, PrefetchRequest):
            d["collect_epoch"] = int(msg.collect_epoch)
            return "prefetch", d
        return "solve", d
    if isinstance(msg, WindFieldReply):
        return "field", {"request_id": msg.request_id, "env_slot": int(msg.env_slot), "epoch": int(msg.epoch),
                         "n": int(msg.n), "dx_m": float(msg.dx_m), "ux": _arr(np.asarray(msg.ux, np.float32)),
                         "uy": _arr(np.asarray(msg.uy, np.float32)),
                         "p": None if msg.p is None else _arr(np.asarray(msg.p, np.float32)),
                         "model": msg.model, "compute_ms": float(msg.compute_ms), "replica_id": msg.replica_id}
    if isinstance(msg, PrefetchAck):
        return "ack", {"request_id": msg.request_id, "env_slot": int(msg.env_slot), "epoch": int(msg.epoch),
                       "replica_id": msg.replica_id}
    if isinstance(msg, ErrorReply):
        return "error", {"code": ErrorCode(msg.code).value, "message": msg.message[:DEFAULT_LIMITS.max_message_len],
                         "request_id": msg.request_id, "replica_id": msg.replica_id}
    if isinstance(msg, HealthRequest):
        return "health?", {"request_id": msg.request_id}
    if isinstance(msg, HealthReply):
        return "health", {k: getattr(msg, k) for k in ("replica_id", "model", "uptime_s", "requests", "errors",
                                                       "batches", "max_batch", "slots", "request_id")}
    raise TypeError(f"encode: {type(msg).__name__} is not a protocol message (see protocol.schemas)")


def encode(msg: Message) -> bytes:
    """Serialise one protocol message to msgpack bytes (arrays as bin; raises TypeError on a non-message)."""
    kind, d = _fields(msg)
    return msgpack.packb({"v": SCHEMA_VERSION, "kind": kind, **d}, use_bin_type=True)


# ----------------------------------------------------------------------------------------------- decoding
class _Reader:
    """Typed field access into one decoded map; every failure is a CodecError naming the field."""

    def __init__(self, d: dict, limits: CodecLimits, request_id: str = "") -> None:
        self.d, self.lim, self.rid = d, limits, request_id

    def fail(self, msg: str, code: ErrorCode = ErrorCode.BAD_MESSAGE) -> CodecError:
        return CodecError(code, msg, self.rid)

    def _raw(self, key: str, optional: bool) -> Any:
        if key not in self.d:
            if optional:
                return None
            raise self.fail(f"field {key!r} missing")
        return self.d[key]

    def text(self, key: str, max_len: int | None = None, optional: bool = False, default: str = "") -> str:
        v = self._raw(key, optional)
        if v is None and optional:
            return default
        if not isinstance(v, str):
            raise self.fail(f"field {key!r} must be a string, got {type(v).__name__}")
        if len(v) > (max_len or self.lim.max_str_len):
            raise self.fail(f"field {key!r} longer than {max_len or self.lim.max_str_len}", ErrorCode.TOO_LARGE)
        return v

    def integer(self, key: str, lo: int, hi: int) -> int:
        v = self._raw(key, False)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(f"field {key!r} must be an integer, got {type(v).__name__}")
        if not lo <= v <= hi:
            raise self.fail(f"field {key!r}={v} outside [{lo}, {hi}]",
                            ErrorCode.TOO_LARGE if v > hi else ErrorCode.BAD_MESSAGE)
        return v

    def number(self, key: str, finite: bool = True) -> float:
        v = self._raw(key, False)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(f"field {key!r} must be a number, got {type(v).__name__}")
        if finite and not math.isfinite(v):
            raise self.fail(f"field {key!r} must be finite, got {v}")
        return float(v)

    def flag(self, key: str) -> bool:
        v = self._raw(key, False)
        if not isinstance(v, bool):
            raise self.fail(f"field {key!r} must be a boolean, got {type(v).__name__}")
        return v

    def array(self, key: str, optional: bool = False) -> np.ndarray | None:
        v = self._raw(key, optional)
        if v is None:
            if optional:
                return None
            raise self.fail(f"field {key!r} must be an array map, got nil")
        if not isinstance(v, dict) or set(v) != {"shape", "dtype", "data"}:
            raise self.fail(f"field {key!r} must be a map with exactly shape, dtype, data")
        shape, dtype, data = v["shape"], v["dtype"], v["data"]
        if (not isinstance(shape, list) or not 0 < len(shape) <= 4
                or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in shape)):
            raise self.fail(f"field {key!r}.shape must be a list of 1-4 non-negative integers")
        if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
            raise self.fail(f"field {key!r}.dtype {dtype!r} not allowed; use one of {sorted(ALLOWED_DTYPES)}")
        count = math.prod(shape)
        if count > self.lim.max_array_elements:
            raise self.fail(f"field {key!r} has {count} elements > {self.lim.max_array_elements}",
                            ErrorCode.TOO_LARGE)
        if not isinstance(data, bytes) or len(data) != count * np.dtype(dtype).itemsize:
            raise self.fail(f"field {key!r}.data must be bin of {count * np.dtype(dtype).itemsize} bytes "
                            f"for shape {shape} {dtype}")
        return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape)

    def field2d(self, key: str, n: int, optional: bool = False) -> np.ndarray | None:
        a = self.array(key, optional)
        if a is not None and (a.shape != (n, n) or a.dtype != np.float32):
            raise self.fail(f"field {key!r} must be ({n}, {n}) float32, got {a.shape} {a.dtype}")
        return a

    def grid2d(self, key: str, n: int) -> np.ndarray:
        """A required (n, n) float32 field."""
        a = self.field2d(key, n)
        if a is None:
            raise self.fail(f"field {key!r} must be an array map, got nil")
        return a

    def layout(self) -> Layout:
        v = self._raw("layout", False)
        if not isinstance(v, dict):
            raise self.fail("field 'layout' must be a map in the DESIGN.md layout format", ErrorCode.BAD_LAYOUT)
        try:
            lay, _ = Layout.from_json_dict(v)
        except LayoutError as e:
            raise self.fail(f"layout: {e}", ErrorCode.BAD_LAYOUT) from None
        except (TypeError, ValueError, OverflowError) as e:  # e.g. ragged lists numpy cannot shape
            raise self.fail(f"layout: malformed ({e})", ErrorCode.BAD_LAYOUT) from None
        return lay

    def wind(self) -> WindCondition:
        try:
            return WindCondition.from_json_dict(self._raw("wind", False))
        except LayoutError as e:
            raise self.fail(str(e), ErrorCode.BAD_LAYOUT) from None


def _check_depth(obj: Any, limit: int) -> bool:
    stack = [(obj, 0)]
    while stack:
        o, depth = stack.pop()
        if isinstance(o, (dict, list)):
            if depth >= limit:
                return False
            stack.extend((c, depth + 1) for c in (o.values() if isinstance(o, dict) else o))
    return True


def _request(r: _Reader, prefetch: bool) -> SolveRequest | PrefetchRequest:
    common: dict[str, Any] = dict(request_id=r.text("request_id"), client_id=r.text("client_id"),
                  env_slot=r.integer("env_slot", 0, 2**31 - 1), epoch=r.integer("epoch", 0, 2**62),
                  model=r.text("model", 64), include_p=r.flag("include_p"), n=r.integer("n", 1, r.lim.max_grid_n))
    lay, wind = r.layout(), r.wind()
    if prefetch:
        return PrefetchRequest(collect_epoch=r.integer("collect_epoch", -1, 2**62), layout=lay, wind=wind, **common)
    return SolveRequest(layout=lay, wind=wind, **common)


def _field(r: _Reader) -> WindFieldReply:
    n = r.integer("n", 1, r.lim.max_grid_n)
    return WindFieldReply(request_id=r.text("request_id"), env_slot=r.integer("env_slot", 0, 2**31 - 1),
                          epoch=r.integer("epoch", 0, 2**62), n=n, dx_m=r.number("dx_m"), ux=r.grid2d("ux", n),
                          uy=r.grid2d("uy", n), p=r.field2d("p", n, optional=True), model=r.text("model", 64),
                          compute_ms=r.number("compute_ms"), replica_id=r.text("replica_id"))


def _error(r: _Reader) -> ErrorReply:
    code = r.text("code", 64)
    try:
        ec = ErrorCode(code)
    except ValueError:
        raise r.fail(f"error code {code!r} unknown; known: {[c.value for c in ErrorCode]}") from None
    return ErrorReply(code=ec, message=r.text("message", r.lim.max_message_len), request_id=r.text("request_id"),
                      replica_id=r.text("replica_id"))


def _health(r: _Reader) -> HealthReply:
    big = 2**62
    return HealthReply(replica_id=r.text("replica_id"), model=r.text("model", 64), uptime_s=r.number("uptime_s"),
                       requests=r.integer("requests", 0, big), errors=r.integer("errors", 0, big),
                       batches=r.integer("batches", 0, big), max_batch=r.integer("max_batch", 0, big),
                       slots=r.integer("slots", 0, big), request_id=r.text("request_id"))


_DECODERS: dict[str, Callable[[_Reader], Message]] = {
    "solve": lambda r: _request(r, prefetch=False),
    "prefetch": lambda r: _request(r, prefetch=True),
    "field": _field,
    "ack": lambda r: PrefetchAck(request_id=r.text("request_id"), env_slot=r.integer("env_slot", 0, 2**31 - 1),
                                 epoch=r.integer("epoch", 0, 2**62), replica_id=r.text("replica_id")),
    "error": _error,
    "health?": lambda r: HealthRequest(request_id=r.text("request_id")),
    "health": _health,
}


def _refuse_ext(code: int, data: bytes) -> Any:
    raise ValueError(f"msgpack ext type {code} is not allowed")


def decode(data: bytes | bytearray | memoryview | None, max_bytes: int | None = None,
           limits: CodecLimits = DEFAULT_LIMITS) -> Message:
    """Parse msgpack bytes into one protocol message; raises only ``CodecError`` (see module docstring)."""
    if data is None:
        raise CodecError(ErrorCode.BAD_MESSAGE, "empty payload; send an encoded protocol message")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise CodecError(ErrorCode.BAD_MESSAGE, f"payload must be bytes, got {type(data).__name__}")
    cap = limits.max_bytes if max_bytes is None else min(max_bytes, limits.max_bytes)
    if len(data) > cap:
        raise CodecError(ErrorCode.TOO_LARGE, f"message of {len(data)} bytes exceeds the limit of {cap} bytes")
    if len(data) == 0:
        raise CodecError(ErrorCode.BAD_MESSAGE, "empty payload; send an encoded protocol message")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, use_list=True, strict_map_key=True, ext_hook=_refuse_ext,
                              max_str_len=limits.max_message_len, max_bin_len=cap,
                              max_array_len=limits.max_list_len, max_map_len=limits.max_map_len, max_ext_len=0)
    except msgpack.ExtraData:
        raise CodecError(ErrorCode.BAD_MESSAGE, "trailing bytes after the message") from None
    except ValueError as e:  # includes StackError, FormatError, UnicodeDecodeError, limit overruns
        if "ext" in str(e):
            raise CodecError(ErrorCode.BAD_MESSAGE, "msgpack ext types are not allowed") from None
        code = ErrorCode.TOO_LARGE if "exceeds max" in str(e) else ErrorCode.BAD_MESSAGE
        raise CodecError(code, f"not a valid msgpack message ({type(e).__name__}: {str(e)[:200]})") from None
    except Exception as e:  # noqa: BLE001 - any other unpack failure (TypeError, OverflowError, ...) is one error
        raise CodecError(ErrorCode.BAD_MESSAGE, f"not a valid msgpack message ({type(e).__name__})") from None
    if not isinstance(obj, dict):
        raise CodecError(ErrorCode.BAD_MESSAGE, f"message must be a msgpack map, got {type(obj).__name__}")
    if not _check_depth(obj, limits.max_depth):
        raise CodecError(ErrorCode.TOO_LARGE, f"message nested deeper than {limits.max_depth} levels")
    rid = obj.get("request_id")
    rid = rid if isinstance(rid, str) and len(rid) <= limits.max_str_len else ""
    version = obj.get("v")
    if isinstance(version, bool) or not isinstance(version, int):
        raise CodecError(ErrorCode.BAD_MESSAGE, "field 'v' (schema version) missing or not an integer", rid)
    if version != SCHEMA_VERSION:
        raise CodecError(ErrorCode.SCHEMA_VERSION,
                         f"schema version {version} is not supported (this side speaks {SCHEMA_VERSION}); "
                         "run the same WindSAR version on both sides", rid)
    kind = obj.get("kind")
    if not isinstance(kind, str) or kind not in _DECODERS:
        raise CodecError(ErrorCode.BAD_MESSAGE, f"field 'kind' {kind!r} unknown; known: {sorted(_DECODERS)}", rid)
    try:
        return _DECODERS[kind](_Reader(obj, limits, rid))
    except CodecError:
        raise
    except LayoutError as e:
        raise CodecError(ErrorCode.BAD_LAYOUT, str(e), rid) from None
    except Exception as e:  # noqa: BLE001 - the contract: nothing but CodecError leaves decode
        raise CodecError(ErrorCode.BAD_MESSAGE, f"malformed {kind} message ({type(e).__name__}: {e})", rid) from None
