"""Round trips of every message and the codec's limits (hand-computed expectations)."""
from __future__ import annotations

import pickle

import msgpack
import numpy as np
import pytest

from protocol.codec import DEFAULT_LIMITS, CodecError, CodecLimits, decode, encode
from protocol.layout import MAX_BUILDINGS, Layout, WindCondition
from protocol.schemas import (
    SCHEMA_VERSION,
    ErrorCode,
    ErrorReply,
    HealthReply,
    HealthRequest,
    PrefetchAck,
    PrefetchRequest,
    SolveRequest,
    WindField,
    WindFieldReply,
)

LAYOUT = Layout(np.array([[10.0, 20.0, 50.0, 60.0], [100.0, 100.0, 150.5, 170.0]]), np.array([70.0, 90.0]))
WIND = WindCondition(30.0, 9.0)


def _raw(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def _code(data: bytes, **kw) -> ErrorCode:
    with pytest.raises(CodecError) as ei:
        decode(data, **kw)
    return ei.value.code


def test_solve_request_round_trip_and_wire_form():
    m = SolveRequest("r1", "c1", 3, 7, LAYOUT, WIND, "analytic", True, 128)
    d = decode(encode(m))
    assert isinstance(d, SolveRequest)
    assert (d.request_id, d.client_id, d.env_slot, d.epoch, d.model, d.include_p, d.n) == ("r1", "c1", 3, 7,
                                                                                             "analytic", True, 128)
    assert d.layout == LAYOUT and d.wind == WIND
    raw = _raw(m)
    assert raw["v"] == SCHEMA_VERSION == 1 and raw["kind"] == "solve"
    assert raw["layout"] == {"units": "m", "district_size": 914.4, "buildings": LAYOUT.buildings_m.tolist(),
                             "heights": [70.0, 90.0]}
    assert raw["wind"] == {"angle_deg": 30.0, "speed_ms": 9.0}


def test_prefetch_request_round_trip():
    m = PrefetchRequest("r2", "c1", 0, 5, 4, LAYOUT, WIND)
    d = decode(encode(m))
    assert isinstance(d, PrefetchRequest) and (d.epoch, d.collect_epoch, d.model, d.n) == (5, 4, "surrogate", 128)
    first = decode(encode(PrefetchRequest("r3", "c1", 0, 1, -1, LAYOUT, WIND)))
    assert first.collect_epoch == -1


def test_field_reply_round_trip_arrays_exact():
    ux = np.arange(16, dtype=np.float32).reshape(4, 4)
    uy = -ux
    m = WindFieldReply("r1", 2, 9, 4, 228.6, ux, uy, None, "uniform", 1.25, "rep")
    raw = _raw(m)
    # 4 x 4 float32 = 64 bytes of data, dtype string '<f4', shape [4, 4]
    assert raw["ux"]["shape"] == [4, 4] and raw["ux"]["dtype"] == "<f4" and len(raw["ux"]["data"]) == 64
    assert raw["p"] is None
    d = decode(encode(m))
    assert np.array_equal(d.ux, ux) and np.array_equal(d.uy, uy) and d.p is None
    assert (d.n, d.dx_m, d.compute_ms, d.replica_id, d.epoch, d.env_slot) == (4, 228.6, 1.25, "rep", 9, 2)
    f = d.to_field(WIND)
    f.ux[0, 0] = 5.0  # writable copy
    assert f.wind == WIND and f.model == "uniform"


def test_field_reply_with_pressure_and_size():
    n = 128
    a = np.ones((n, n), np.float32)
    data = encode(WindFieldReply("r", 0, 0, n, 914.4 / n, a, a, a))
    assert 3 * n * n * 4 < len(data) < 3 * n * n * 4 + 400  # 196 608 bytes of arrays plus a small header
    assert decode(data).p.shape == (n, n)


@pytest.mark.parametrize("msg", [
    PrefetchAck("r", 1, 2, "rep"),
    ErrorReply(ErrorCode.NO_SLOT, "slot lost", "r9", "rep"),
    HealthRequest("h1"),
    HealthReply("rep", "uniform", 12.5, 10, 2, 3, 4, 5, "h1"),
])
def test_small_messages_round_trip(msg):
    assert decode(encode(msg)) == msg


def test_error_codes_are_stable_strings():
    assert [c.value for c in ErrorCode] == ["bad_message", "schema_version", "too_large", "bad_layout",
                                            "bad_request", "unknown_model", "no_slot", "model_error", "busy", "internal"]


def test_schema_version_checked():
    raw = _raw(HealthRequest("x"))
    raw["v"] = 2
    with pytest.raises(CodecError) as ei:
        decode(msgpack.packb(raw))
    assert ei.value.code == ErrorCode.SCHEMA_VERSION and ei.value.request_id == "x"


def test_size_limits():
    ok = encode(HealthRequest("x"))
    assert _code(ok, max_bytes=len(ok) - 1) == ErrorCode.TOO_LARGE
    assert _code(b"\x00" * (DEFAULT_LIMITS.max_bytes + 1)) == ErrorCode.TOO_LARGE
    # array elements: 513 x 512 > 512 x 512
    raw = _raw(WindFieldReply("r", 0, 0, 1, 1.0, np.zeros((1, 1), np.float32), np.zeros((1, 1), np.float32)))
    raw["ux"] = {"shape": [513, 512], "dtype": "<f4", "data": b""}
    assert _code(msgpack.packb(raw)) == ErrorCode.TOO_LARGE
    # string length: 257 > 256 for ids
    assert _code(encode(HealthRequest("a" * 257))) == ErrorCode.TOO_LARGE
    # nesting deeper than max_depth
    deep: object = 1
    for _ in range(10):
        deep = [deep]
    assert _code(msgpack.packb({"v": 1, "kind": "health?", "request_id": "", "x": deep})) == ErrorCode.TOO_LARGE
    # grid n above max_grid_n
    raw = _raw(SolveRequest("r", "c", 0, 0, LAYOUT, WIND))
    raw["n"] = 513
    assert _code(msgpack.packb(raw)) == ErrorCode.TOO_LARGE
    # a custom limit object
    assert _code(ok, limits=CodecLimits(max_bytes=4)) == ErrorCode.TOO_LARGE


def test_building_limits():
    raw = _raw(SolveRequest("r", "c", 0, 0, LAYOUT, WIND))
    raw["layout"]["buildings"] = [[1.0, 1.0, 2.0, 2.0]] * (MAX_BUILDINGS + 1)
    raw["layout"].pop("heights")
    with pytest.raises(CodecError) as ei:
        decode(msgpack.packb(raw))
    assert ei.value.code == ErrorCode.BAD_LAYOUT and "buildings" in ei.value.message
    raw["layout"]["buildings"] = [[1.0, 1.0, 2.0, 2.0]] * (4 * MAX_BUILDINGS + 1)  # beyond the msgpack list limit
    assert _code(msgpack.packb(raw)) == ErrorCode.TOO_LARGE


@pytest.mark.parametrize("mutate,needle", [
    (lambda L: L.update(units="furlong"), "units"),
    (lambda L: L.update(buildings=[[50.0, 20.0, 10.0, 60.0]], heights=None), "xmin >= xmax"),
    (lambda L: L.update(buildings=[[10.0, 60.0, 50.0, 20.0]], heights=None), "ymin >= ymax"),
    (lambda L: L.update(buildings=[[10.0, 20.0, 950.0, 60.0]], heights=None), "outside"),
    (lambda L: L.update(buildings=[[10.0, 20.0, float("nan"), 60.0]], heights=None), "non-finite"),
    (lambda L: L.update(buildings=[[10.0, 20.0, 50.0]], heights=None), "buildings[0]"),
    (lambda L: L.update(buildings="oops"), "buildings"),
])
def test_bad_layouts_name_the_field(mutate, needle):
    raw = _raw(SolveRequest("r7", "c", 0, 0, LAYOUT, WIND))
    mutate(raw["layout"])
    with pytest.raises(CodecError) as ei:
        decode(msgpack.packb(raw))
    assert ei.value.code == ErrorCode.BAD_LAYOUT and needle in ei.value.message and ei.value.request_id == "r7"


def test_bad_wind_and_types():
    raw = _raw(SolveRequest("r", "c", 0, 0, LAYOUT, WIND))
    raw["wind"] = {"angle_deg": "north", "speed_ms": 5}
    assert _code(msgpack.packb(raw)) == ErrorCode.BAD_LAYOUT
    raw = _raw(SolveRequest("r", "c", 0, 0, LAYOUT, WIND))
    raw["env_slot"] = -1
    assert _code(msgpack.packb(raw)) == ErrorCode.BAD_MESSAGE
    raw["env_slot"] = True
    assert _code(msgpack.packb(raw)) == ErrorCode.BAD_MESSAGE


def test_no_pickle_no_object_dtype_no_ext():
    assert _code(pickle.dumps({"v": 1, "kind": "health?"})) == ErrorCode.BAD_MESSAGE
    raw = _raw(WindFieldReply("r", 0, 0, 1, 1.0, np.zeros((1, 1), np.float32), np.zeros((1, 1), np.float32)))
    raw["ux"]["dtype"] = "|O"
    assert _code(msgpack.packb(raw)) == ErrorCode.BAD_MESSAGE
    raw["ux"] = {"shape": [1, 1], "dtype": "<f4", "data": b"\x00\x00\x00"}  # 3 bytes for 1 float32
    assert _code(msgpack.packb(raw)) == ErrorCode.BAD_MESSAGE
    assert _code(msgpack.packb(msgpack.ExtType(1, b"x"))) == ErrorCode.BAD_MESSAGE
    with pytest.raises(TypeError):
        encode({"not": "a message"})  # type: ignore[arg-type]


def test_every_truncation_and_random_bytes_give_codec_error():
    data = encode(SolveRequest("r", "c", 1, 2, LAYOUT, WIND))
    for k in range(len(data)):
        with pytest.raises(CodecError):
            decode(data[:k])
    with pytest.raises(CodecError):
        decode(data + b"\x00")
    rng = np.random.default_rng(0)
    for _ in range(2000):
        blob = bytearray(data)
        for j in rng.integers(0, len(blob), size=int(rng.integers(1, 8))):
            blob[j] = int(rng.integers(0, 256))
        try:
            decode(bytes(blob))
        except CodecError:
            pass
        blob = rng.bytes(int(rng.integers(0, 300)))
        try:
            decode(blob)
        except CodecError:
            pass


def test_windfield_uniform_and_npz(tmp_path):
    f = WindField.uniform(WindCondition(90.0, 5.0), n=8)
    assert f.ux.shape == (8, 8) and f.ux.dtype == np.float32 and abs(f.dx_m - 114.3) < 1e-9
    assert np.allclose(f.uy, 5.0) and np.allclose(f.ux, 0.0, atol=1e-6)
    np.savez(tmp_path / "c.npz", Ux=f.ux, Uy=f.uy, dx_m=f.dx_m)
    g = WindField.from_npz(tmp_path / "c.npz")
    assert np.array_equal(g.uy, f.uy) and g.dx_m == f.dx_m and g.p is None and g.model == "file"
    np.savez(tmp_path / "bad.npz", Ux=f.ux)
    with pytest.raises(ValueError, match="Uy"):
        WindField.from_npz(tmp_path / "bad.npz")
