"""Data: compact store round trip, split by layout, loading without ../shared."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from protocol.layout import WindCondition, random_layout
from wind_server.data.cases import load_case, load_cases
from wind_server.data.splits import SplitConfig, assign_split, make_split
from wind_server.data.store import STORE_PATH, load_all_cases, load_store, reynolds_check, save_store
from wind_server.geometry import solid_mask


def _fake_case(path: Path, seed: int, angle: float, speed: float, scale: float = 1.0) -> None:
    lay = random_layout(seed)
    solid = solid_mask(lay)
    rng = np.random.default_rng(seed)
    ux = (rng.normal(size=(128, 128)) * speed * scale * (solid == 0)).astype(np.float32)
    meta = {"angle_deg": angle, "speed_ms": speed, "wall_time": 123.0}
    np.savez(path, Ux=ux, Uy=0.5 * ux, p=ux * speed, k=np.abs(ux), solid=solid,
             layout_json=json.dumps(lay.to_json_dict()), meta_json=json.dumps(meta))


def test_store_round_trip_and_reynolds_check(tmp_path: Path) -> None:
    cdir = tmp_path / "cases"
    cdir.mkdir()
    _fake_case(cdir / "case_0000001.npz", 1, 30.0, 5.0)
    _fake_case(cdir / "case_0000002.npz", 2, 120.0, 5.0)
    cases = load_cases([cdir])
    assert [c.seed for c in cases] == [1, 2] and cases[0].wind == WindCondition(30.0, 5.0)
    store = save_store(cases, tmp_path / "store.npz")
    back = load_store(store)
    assert len(back) == 2 and np.array_equal(back[1].solid, cases[1].solid)
    assert np.allclose(back[0].ux, cases[0].ux, atol=2e-3 * np.abs(cases[0].ux).max())
    # the store alone (no case folders) gives the same cases, deduplicated when the folders exist too
    assert len(load_all_cases([tmp_path / "nowhere"], store)) == 2
    assert len(load_all_cases([cdir], store)) == 2
    # the same layout and angle at 10 m/s with U exactly doubled: Reynolds check finds 0 difference
    sdir = tmp_path / "speed10"
    sdir.mkdir()
    _fake_case(sdir / "case_0000001.npz", 1, 30.0, 10.0)
    rows = reynolds_check(load_cases([cdir, sdir]))
    assert len(rows) == 1 and rows[0]["rel_l2_u_over_uin"] < 1e-6


def test_split_by_layout_is_disjoint_and_stable() -> None:
    keys = [f"{i:016x}" for i in range(200)]
    split = make_split(keys + keys[:50], [f"c{i}" for i in range(250)], SplitConfig())
    sets = [set(split[p]["layouts"]) for p in ("train", "val", "test")]
    assert not (sets[0] & sets[1]) and not (sets[0] & sets[2]) and not (sets[1] & sets[2])
    assert sum(len(s) for s in sets) == 200
    assert 100 < len(sets[0]) < 180
    assert all(assign_split(k) == assign_split(k) for k in keys)


def test_committed_store_is_present_and_compact() -> None:
    assert STORE_PATH.is_file(), "data/wind_dataset_f16.npz missing: python -m wind_server.data.store build"
    with np.load(STORE_PATH) as z:
        assert z["ux"].dtype == np.float16 and len(z["names"]) >= 45
    assert STORE_PATH.stat().st_size < 40 * 2 ** 20


def test_load_case_rejects_missing_keys(tmp_path: Path) -> None:
    np.savez(tmp_path / "case_0000009.npz", Ux=np.zeros((2, 2)))
    try:
        load_case(tmp_path / "case_0000009.npz")
    except ValueError as e:
        assert "missing keys" in str(e)
    else:
        raise AssertionError("expected ValueError")
