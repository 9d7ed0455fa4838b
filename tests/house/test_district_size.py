"""Another district side reaches the safety filter and the network's features in metres: a 600 m and a 1500 m
district (random layouts of that side, oracle perception), checked against the simulator's privileged truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from protocol.layout import random_layout
from sim_server.config import SimConfig, TaskConfig
from sim_server.observation import DISTRICT_KEY
from sim_server.vec_env import DistrictVecEnv
from trainer.config import ShieldConfig
from trainer.model import edge_geometry
from trainer.shield import ShieldedEnv, obstacle_directions


@pytest.mark.parametrize("side_m", [600.0, 1500.0])
def test_filter_and_features_use_each_districts_metres(tmp_path: Path, side_m: float) -> None:
    n_b = 20 if side_m < 1000 else 49
    layout = random_layout(7, n_buildings=n_b, district_size_m=side_m)
    path = tmp_path / "city.json"
    path.write_text(json.dumps(layout.to_json_dict()))
    env = DistrictVecEnv(SimConfig(num_envs=3, seed=1, layout_file=str(path), wind_source="none",
                                   task=TaskConfig(wind_mode="none")))
    try:
        shielded = ShieldedEnv(env, ShieldConfig(enabled=True))
        for _ in range(3):
            obs, *_ = shielded.step(torch.zeros(3, 3))
        st = env.privileged()
        assert torch.allclose(obs[DISTRICT_KEY], torch.full((3, 1), side_m))
        assert np.allclose(st.district_size_m, side_m)
        x, y = st.pos_w_m[:, 0], st.pos_w_m[:, 1]
        true_edges = np.stack([x, side_m - x, y, side_m - y], axis=1)          # W, E, S, N metres
        # the filter's edge distances
        _, d, _ = obstacle_directions(obs["policy"], obs[DISTRICT_KEY])
        assert np.allclose(d[:, -4:].numpy(), true_edges, atol=0.05)
        # the network's edge features
        f = edge_geometry(obs["policy"], obs[DISTRICT_KEY]).numpy()
        near = np.clip(true_edges, 0.0, None)
        assert np.allclose(f, np.concatenate([np.exp(-near / 10.0), np.exp(-near / 40.0)], axis=1), atol=1e-4)
        # and the filter's footprints sit where the privileged scene has buildings
        rects = env.scenes([0])[0].rects_m
        from trainer.shield import box_rects_w
        r, ok = box_rects_w(obs["policy"][:1], obs[DISTRICT_KEY][:1])
        for k in np.flatnonzero(ok[0].numpy()):
            assert np.abs(rects - r[0, k].numpy()).max(axis=1).min() < 0.05
    finally:
        env.close()
