"""The protocol-backed wind source: DistrictVecEnv over real zenoh with a uniform-model wind replica, in both
transfer modes (each env's field is the one for the layout and wind it drew)."""

import numpy as np
import pytest
import torch

pytest.importorskip("zenoh")

from protocol.layout import rasterize_solid  # noqa: E402
from protocol.transfer import TransferConfig  # noqa: E402
from sim_server.config import SimConfig, TaskConfig  # noqa: E402
from sim_server.vec_env import DistrictVecEnv  # noqa: E402
from sim_server.wind import ProtocolWind  # noqa: E402
from tests.integration.helpers import make_client, start_replica  # noqa: E402


@pytest.mark.parametrize("prefetch", [False, True])
def test_vecenv_with_wind_server(sock_dir, open_session, prefetch):
    _, svc = start_replica(open_session, sock_dir, "w1")
    client = make_client(open_session, sock_dir, "w1")
    task = TaskConfig(wind_mode="random", speed_range_ms=(4.0, 9.0), max_episode_s=0.6)
    source = ProtocolWind(client, TransferConfig(model="uniform", timeout_s=10.0), prefetch=prefetch)
    env = DistrictVecEnv(SimConfig(num_envs=3, seed=7, n_layouts=8, task=task), wind=source)
    try:
        for _ in range(2):                       # two episode boundaries per env (3 steps each)
            for _ in range(3):
                env.step(torch.zeros(3, 3))
            c = env.core
            for i in range(3):
                lay, w, f = c.layouts[i], c.winds[i], c.fields[i]
                assert 4.0 <= w.speed_ms <= 9.0
                air = rasterize_solid(lay, f.n) == 0
                np.testing.assert_allclose(f.ux[air], w.velocity_ms()[0], atol=1e-4)
        assert env.wind_wait_s > 0.0
    finally:
        env.close()
        svc.close()
