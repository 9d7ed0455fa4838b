"""Oracle perception on a hand-made layout: the known 3 nearest visible buildings and their exact vertices."""

import numpy as np
import pytest

from sim_server.config import PerceptionConfig, SimConfig, TaskConfig
from sim_server.core import DistrictCore
from sim_server.district import box_vertices
from sim_server.perception import OraclePerception

from .conftest import HAND_BUILDINGS, HAND_HEIGHTS

NAMES = list(HAND_BUILDINGS)


def _arrays():
    rects = np.array([[HAND_BUILDINGS[k] for k in NAMES]])
    heights = np.array([[HAND_HEIGHTS[k] for k in NAMES]])
    return rects, heights, np.ones((1, len(NAMES)), bool)


def test_nearest_visible_buildings_known():
    rects, heights, valid = _arrays()
    per = OraclePerception(PerceptionConfig())
    ids = per.visible_nearest(np.array([[100.0, 450.0, 30.0]]), np.array([0.0]), rects, valid)
    assert [NAMES[i] for i in ids[0]] == ["A", "C", "D"]       # B hidden by A, E behind, F out of range


def test_turning_changes_what_is_seen():
    rects, heights, valid = _arrays()
    per = OraclePerception(PerceptionConfig())
    ids = per.visible_nearest(np.array([[100.0, 450.0, 30.0]]), np.array([np.pi]), rects, valid)
    assert [NAMES[i] for i in ids[0] if i >= 0] == ["E"]
    # a narrow FOV only sees A; no second or third building -> -1 padding
    per = OraclePerception(PerceptionConfig(hfov_deg=20.0))
    ids = per.visible_nearest(np.array([[100.0, 450.0, 30.0]]), np.array([0.0]), rects, valid)
    assert ids[0].tolist() == [NAMES.index("A"), -1, -1]


def test_box_vertices_order():
    v = box_vertices(np.array([150.0, 430.0, 200.0, 470.0]), np.array(80.0))
    expected = [[150, 430, 0], [200, 430, 0], [150, 470, 0], [200, 470, 0],
                [150, 430, 80], [200, 430, 80], [150, 470, 80], [200, 470, 80]]
    np.testing.assert_allclose(v, expected)


def test_observation_boxes_on_hand_layout(hand_layout_file):
    cfg = SimConfig(num_envs=1, layout_file=hand_layout_file, wind_source="none", task=TaskConfig(wind_mode="none"))
    core = DistrictCore(cfg)
    try:
        core.reset([0])
        core.place([0], [[100.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]])
        core.yaw[0] = 0.0
        obs = core.observe()[0]
        assert obs.dtype == np.float32 and obs.shape == (87,)
        boxes = obs[:72].reshape(3, 8, 3) * 100.0
        for slot, name in enumerate(["A", "C", "D"]):
            true = box_vertices(np.array(HAND_BUILDINGS[name]), np.array(HAND_HEIGHTS[name]))
            np.testing.assert_allclose(boxes[slot], true - [100.0, 450.0, 30.0], atol=1e-3)
        np.testing.assert_allclose(obs[72:75] * 914.4, [800.0, 0.0, 0.0], atol=1e-3)
        np.testing.assert_allclose(obs[78:81], [100 / 914.4, 450 / 914.4, 30 / 61.0], atol=1e-5)
        np.testing.assert_allclose(obs[84:87], 0.0)
    finally:
        core.close()


@pytest.mark.parametrize("seed", [0, 1])
def test_ray_fan_agrees_with_pybullet_rays(seed):
    """The 2D fan's first hits equal PyBullet ray casts at the drone's altitude (visibility is exactly 2D)."""
    import pybullet as p

    cfg = SimConfig(num_envs=1, seed=seed, wind_source="none", task=TaskConfig(wind_mode="none"))
    core = DistrictCore(cfg)
    try:
        core.reset([0])
        rng = np.random.default_rng(seed)
        per = core.oracle
        checked = 0
        for _ in range(10):
            pos = np.array([[rng.uniform(50, 850), rng.uniform(50, 850), rng.uniform(5, 60)]])
            d = core.rects[0, core.valid[0]]
            if ((pos[0, 0] >= d[:, 0]) & (pos[0, 0] <= d[:, 2]) & (pos[0, 1] >= d[:, 1]) & (pos[0, 1] <= d[:, 3])).any():
                continue
            yaw = np.array([rng.uniform(-np.pi, np.pi)])
            _, _, t_first, _ = per.fan(pos, yaw, core.rects, core.valid)
            th = yaw[0] + per.ray_rel.astype(np.float64)
            o = pos[0] + core.offsets[0]
            rng_m = per.cfg.max_range_m
            ends = o[None, :] + rng_m * np.stack([np.cos(th), np.sin(th), 0 * th], 1)
            p.performCollisionDetection(physicsClientId=core.world.cid)
            res = p.rayTestBatch([o.tolist()] * len(th), ends.tolist(), physicsClientId=core.world.cid,
                                 collisionFilterMask=1)
            d_pb = np.array([r[2] * rng_m if r[0] >= 0 else np.inf for r in res])
            d_fan = np.where(t_first[0] <= rng_m, t_first[0], np.inf)
            assert np.array_equal(np.isfinite(d_pb), np.isfinite(d_fan))
            fin = np.isfinite(d_pb)
            np.testing.assert_allclose(d_fan[fin], d_pb[fin], atol=0.05)
            checked += int(fin.sum())
        assert checked > 50
    finally:
        core.close()


def test_city_grid_layout_without_heights(tmp_path):
    """A 12 x 12 real-city-like block grid (144 buildings, no heights: default 100 m) loads and is perceived."""
    import json

    blocks = [[20.0 + 75.0 * i, 20.0 + 75.0 * j, 75.0 + 75.0 * i, 75.0 + 75.0 * j] for i in range(12) for j in range(12)]
    path = tmp_path / "grid.json"
    path.write_text(json.dumps({"units": "m", "district_size": 914.4, "buildings": blocks}))
    core = DistrictCore(SimConfig(num_envs=2, layout_file=str(path), spawn_clearance_m=5.0, spawn_margin_m=10.0,
                                  wind_source="none", task=TaskConfig(wind_mode="none")))
    try:
        core.reset([0, 1])
        assert core.valid.sum(axis=1).tolist() == [144, 144] and np.allclose(core.heights[core.valid], 100.0)
        core.place([0], [[47.5, 10.0, 30.0]])            # in the street south of block (0, 0), looking north
        core.yaw[0] = np.pi / 2
        ids, verts, ok = core.perceive()
        assert ok[0, 0] and blocks[ids[0, 0]] == [20.0, 20.0, 75.0, 75.0]
        assert verts[0, 0, :, 2].max() == 100.0
    finally:
        core.close()
