"""The CFD pool: training in OpenFOAM fields (sim_server/cfd_pool.py), with hand-made pools whose every number is
known, the env drawing its layouts and wind directions from the pool, and the writer's round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim_server.cfd_pool import POOL_FORMAT, CfdPool, headwind_pair

L = 914.4
N = 16


def _write_pool(path: Path, angles: tuple[float, ...] = (0.0,), ux: float = 1.0, uy: float = 0.0,
                replace: dict[str, object] | None = None) -> Path:
    """C cases, one building each at [100, 200, 150, 260] (heights 90 m), a uniform field (ux, uy) x U_in."""
    c = len(angles)
    arrays: dict[str, object] = {
        "format": np.array(POOL_FORMAT), "names": np.array([f"case_{k}" for k in range(c)]),
        "buildings_m": np.tile(np.array([[[100.0, 200.0, 150.0, 260.0], [np.nan] * 4]]), (c, 1, 1)),
        "n_buildings": np.ones(c, np.int64), "heights_m": np.tile(np.array([[90.0, np.nan]]), (c, 1)),
        "district_m": np.full(c, L), "angle_deg": np.array(angles, float),
        "ux": np.full((c, N, N), ux, np.float16), "uy": np.full((c, N, N), uy, np.float16)}
    arrays.update(replace or {})
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


def test_a_quarter_turn_moves_the_building_the_field_and_the_direction(tmp_path: Path) -> None:
    """Symmetry 1 (a CCW quarter turn, (x, y) -> (L - y, x)): the building [100, 200, 150, 260] goes to
    [L - 260, 100, L - 200, 150], east wind (1, 0) becomes north wind (0, 1), 0 deg becomes 90 deg."""
    pool = CfdPool(_write_pool(tmp_path / "p.npz"))
    assert len(pool) == 1 and pool.pairs == 8
    lay = pool.layout(0, 1)
    assert lay is pool.layout(0, 1)                      # one object per pair: the sim matches by identity
    np.testing.assert_allclose(lay.buildings_m[0], [L - 260.0, 100.0, L - 200.0, 150.0])
    assert lay.heights_m is not None and lay.heights_m[0] == 90.0
    assert pool.angle_of(lay) == pytest.approx(90.0)
    f = pool.field(lay, 10.0)
    np.testing.assert_allclose(f.ux, 0.0, atol=1e-6)
    np.testing.assert_allclose(f.uy, 10.0)
    assert f.dx_m == pytest.approx(L / N) and f.wind is not None and f.wind.speed_ms == 10.0
    # the mirror (s = 4): x -> L - x, ux -> -ux, 0 deg -> 180 deg
    m = pool.layout(0, 4)
    np.testing.assert_allclose(m.buildings_m[0], [L - 150.0, 200.0, L - 100.0, 260.0])
    assert pool.angle_of(m) == pytest.approx(180.0)
    np.testing.assert_allclose(pool.field(m, 2.0).ux, -2.0)


def test_a_layout_from_elsewhere_is_not_the_pools(tmp_path: Path) -> None:
    pool = CfdPool(_write_pool(tmp_path / "p.npz"))
    other = CfdPool(_write_pool(tmp_path / "q.npz")).layout(0, 0)
    assert pool.angle_of(other) is None and pool.pair_of(other) is None
    with pytest.raises(KeyError, match="not drawn from the pool"):
        pool.field(other, 5.0)


def test_headwind_pair_faces_the_wind() -> None:
    """Wind towards 0 deg (east): the headwind pair has the start east of the target. A sampler offering
    (west, east) is taken reversed; one that never fits within the jitter gives the closest it saw."""
    west, east = np.array([100.0, 400.0, 30.0]), np.array([800.0, 400.0, 30.0])
    s, t = headwind_pair(lambda: (west, east), 0.0, 15.0)
    assert s is east and t is west
    north = np.array([100.0, 900.0, 30.0])
    draws = iter([(west, north), (np.array([800.0, 500.0, 30.0]), west)])   # headings 90 / 8.13 deg off
    s, t = headwind_pair(lambda: next(draws), 0.0, 1.0, tries=2)
    d = s[:2] - t[:2]
    assert np.degrees(np.arctan2(d[1], d[0])) == pytest.approx(np.degrees(np.arctan2(100.0, 700.0)))


@pytest.mark.parametrize("bad, match", [
    ({"format": np.array("something-else")}, "format"),
    ({"ux": np.full((1, N, N), np.nan, np.float16)}, "non-finite"),
    ({"uy": np.zeros((1, N, N + 1), np.float16)}, "need"),
])
def test_a_bad_pool_is_refused_with_its_reason(tmp_path: Path, bad: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CfdPool(_write_pool(tmp_path / "p.npz", replace=bad))


def test_a_missing_or_unreadable_pool_names_the_command_that_makes_one(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="wind_server.data.pool"):
        CfdPool(tmp_path / "absent.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable npz"):
        CfdPool(tmp_path / "junk.npz")
    np.savez(tmp_path / "partial.npz", format=np.array(POOL_FORMAT))
    with pytest.raises(ValueError, match="missing keys"):
        CfdPool(tmp_path / "partial.npz")


def test_sim_config_checks_the_pool_settings() -> None:
    from sim_server.config import SimConfig

    with pytest.raises(ValueError, match="cfd_pool_file"):
        SimConfig(wind_source="cfd_pool")
    with pytest.raises(ValueError, match="draws the layouts"):
        SimConfig(cfd_pool_file="p.npz", layout_file="x.json")
    with pytest.raises(ValueError, match="cfd_pool_symmetries"):
        SimConfig(cfd_pool_file="p.npz", cfd_pool_symmetries=9)


@pytest.mark.parametrize("mode", ["random", "headwind"])
def test_the_env_flies_the_pools_layouts_in_their_own_fields(tmp_path: Path, mode: str) -> None:
    """Every episode: a pool layout, the wind towards its case's direction (turned by the symmetry), the field
    U / U_in x the drawn speed; a headwind episode's start lies upwind of its target (within the jitter)."""
    from sim_server.config import SimConfig, TaskConfig
    from sim_server.vec_env import DistrictVecEnv

    path = _write_pool(tmp_path / "p.npz", angles=(30.0, 200.0), ux=0.5, uy=0.25)
    task = TaskConfig(wind_mode=mode, speed_range_ms=(4.0, 8.0))
    env = DistrictVecEnv(SimConfig(num_envs=6, seed=3, wind_source="cfd_pool", cfd_pool_file=str(path),
                                   task=task))
    try:
        core = env.core
        assert core.pool is not None
        for i in range(6):
            lay, wind, field = core.layouts[i], core.winds[i], core.fields[i]
            assert lay is not None and wind is not None and field is not None
            c, s = core.pool.pair_of(lay)  # type: ignore[misc]
            assert wind.angle_deg == pytest.approx(core.pool.angle_of(lay))
            assert 4.0 <= wind.speed_ms <= 8.0
            assert np.hypot(field.ux, field.uy) == pytest.approx(np.full((N, N), np.hypot(0.5, 0.25)
                                                                        * wind.speed_ms), rel=1e-3)
            if mode == "headwind":
                d = core.start[i, :2] - core.target[i, :2]
                err = (np.degrees(np.arctan2(d[1], d[0])) - wind.angle_deg + 180.0) % 360.0 - 180.0
                assert abs(err) <= task.headwind_jitter_deg + 1e-9
    finally:
        env.close()


def test_the_writer_round_trips_store_cases(tmp_path: Path) -> None:
    """wind_server.data.pool writes what the reader flies: symmetry 0 of a case is its own U / U_in x speed
    (float16: 1e-3 relative), its own direction, and the heights of the random district it was made from."""
    from wind_server.data.pool import split_cases, write_pool

    cases = split_cases("train")[:2]
    pool = CfdPool(write_pool(cases, tmp_path / "pool.npz"))
    assert pool.names == [c.name for c in cases]
    for k, c in enumerate(cases):
        lay = pool.layout(k, 0)
        f = pool.field(lay, 7.0)
        np.testing.assert_allclose(f.ux, c.ux * 7.0, rtol=2e-3, atol=2e-3)
        assert pool.angle_of(lay) == pytest.approx(c.wind.angle_deg % 360.0)
        np.testing.assert_allclose(lay.buildings_m, c.layout.buildings_m, atol=1e-2)
        assert lay.heights_m is not None and (lay.heights_m >= 61.0).all()
