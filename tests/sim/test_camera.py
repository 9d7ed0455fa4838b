"""Camera perception (depth + segmentation -> 2D boxes -> 3D boxes) against the oracle."""

import numpy as np
import pytest

from sim_server.camera import compare_to_oracle
from sim_server.config import PerceptionConfig, SimConfig, TaskConfig
from sim_server.core import DistrictCore
from sim_server.district import box_vertices

from .conftest import HAND_BUILDINGS

NAMES = list(HAND_BUILDINGS)


def test_camera_on_hand_layout(hand_layout_file):
    cfg = SimConfig(num_envs=1, layout_file=hand_layout_file, wind_source="none", task=TaskConfig(wind_mode="none"),
                    perception=PerceptionConfig(mode="camera"))
    core = DistrictCore(cfg)
    try:
        core.reset([0])
        core.place([0], [[100.0, 450.0, 30.0]], target_m=[[900.0, 450.0, 30.0]])
        core.yaw[0] = 0.0
        ids, verts, ok = core.perceive()
        assert [NAMES[i] for i in ids[0]] == ["A", "C", "D"]          # same buildings, same order as the oracle
        a = verts[0, 0]
        # A's west face (x = 150, y 430..470) is fully in view: near side and width exact to a pixel;
        # its depth comes from the 59.4 m footprint prior, its height from the 91.5 m prior (roof out of view)
        assert a[:, 0].min() == pytest.approx(150.0, abs=0.5)
        assert a[:, 0].max() == pytest.approx(150.0 + 59.4, abs=0.5)
        assert a[:, 1].min() == pytest.approx(430.0, abs=1.5) and a[:, 1].max() == pytest.approx(470.0, abs=1.5)
        assert a[:, 2].max() == pytest.approx(91.5)
        obs = core.observe()[0]
        np.testing.assert_allclose(obs[:24].reshape(8, 3) * 100.0, a - [100.0, 450.0, 30.0], atol=1e-3)
    finally:
        core.close()


def test_camera_vs_oracle_error_random_districts():
    cfg = SimConfig(num_envs=4, seed=11, perception=PerceptionConfig(mode="camera"),
                    task=TaskConfig(wind_mode="none"))
    core = DistrictCore(cfg)
    try:
        core.reset(np.arange(4))
        rng = np.random.default_rng(0)
        stats = []
        for _ in range(15):
            core.step(rng.standard_normal((4, 3)))
            ids, verts, ok = core.perceive()
            oracle = core.oracle.visible_nearest(core.pos, core.yaw, core.rects, core.valid)
            stats.append(compare_to_oracle(ids, verts, ok, oracle, core.rects, core.heights))
        err = np.nanmean([s["vertex_error_m_mean"] for s in stats])
        wrong = np.nanmean([s["wrong_building_rate"] for s in stats])
        assert err < 35.0, f"camera vertex error {err:.1f} m"
        assert wrong < 0.25, f"wrong-building rate {wrong:.2f}"
    finally:
        core.close()


def test_fast_box_matches_box_vertices():
    from sim_server.camera import _box

    r = np.array([1.0, 2.0, 5.0, 9.0])
    np.testing.assert_allclose(_box(r, 70.0), box_vertices(r, np.array(70.0)))
