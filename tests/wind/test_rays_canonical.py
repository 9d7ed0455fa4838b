"""Ray-distance input channels (hand-computed) and the canonical frame: symmetry choice, inverses, and a
canonical surrogate that is exactly equivariant under the square's symmetries."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from protocol.layout import Layout, WindCondition, random_layout
from wind_server.data import augment as A
from wind_server.data.dataset import build_tensors
from wind_server.geometry import ALL_CHANNELS, CHANNELS, RAY_MAX_M, input_channels, ray_distances_m
from wind_server.surrogate.inference import Surrogate
from wind_server.surrogate.model import ModelConfig, SurrogateNet


def test_ray_distance_hand_computed() -> None:
    solid = np.zeros((16, 16), np.uint8)
    solid[4:8, 10:12] = 1                      # a block in columns 10-11, rows 4-7
    d = ray_distances_m(solid, np.array([1.0, 0.0]), dx_m=2.0, max_m=40.0)
    # cell (row 5, column 2): centre at x = 2.5 cells, the block's face at 10 -> 7.5 cells = 15 m
    assert d[5, 2] == pytest.approx(15.0)
    assert d[5, 9] == pytest.approx(1.0)       # half a cell from the face
    assert d[5, 10] == 0.0                     # solid
    assert d[2, 2] == 40.0                     # row 2 misses the block: capped
    west = ray_distances_m(solid, np.array([-1.0, 0.0]), dx_m=2.0, max_m=40.0)
    assert west[5, 14] == pytest.approx(2 * 2.5)   # centre 14.5, face at 12


def test_ray_channels_are_optional_and_scaled() -> None:
    lay = random_layout(np.random.default_rng(3))
    w = WindCondition(30.0, 5.0)
    base = input_channels(lay, w, 128)
    full = input_channels(lay, w, 128, channels=ALL_CHANNELS)
    assert base.shape[0] == len(CHANNELS) and full.shape[0] == len(ALL_CHANNELS)
    assert np.array_equal(full[:len(CHANNELS)], base)
    assert full[len(CHANNELS):].min() >= 0.0 and full[len(CHANNELS):].max() <= 1.0
    with pytest.raises(ValueError, match="not supported"):
        input_channels(lay, w, 128, channels=("sdf1",))
    assert RAY_MAX_M > 0


@pytest.mark.parametrize("angle", [0.0, 10.0, 45.0, 46.0, 135.0, 200.0, 269.9, 359.9])
def test_canonical_symmetry_lands_in_the_first_octant(angle: float) -> None:
    s = A.canonical_symmetry(angle)
    a = A.transform_angle(angle, s)
    assert 0.0 <= a <= 45.0 + 1e-9
    assert A.transform_angle(a, A.inverse_symmetry(s)) == pytest.approx(angle % 360.0)


def test_inverse_symmetry_undoes_every_symmetry() -> None:
    rng = np.random.default_rng(0)
    x, ux, uy = rng.random((3, 5, 5))
    for s in range(8):
        inv = A.inverse_symmetry(s)
        assert np.array_equal(A.transform_scalar(A.transform_scalar(x, s), inv), x)
        vx, vy = A.transform_vector(*A.transform_vector(ux, uy, s), inv)
        assert np.allclose(vx, ux) and np.allclose(vy, uy)


def test_canonical_surrogate_is_equivariant() -> None:
    torch.manual_seed(0)
    net = SurrogateNet(ModelConfig.for_channels(True, base_channels=4, depth=3, canonical=True))
    model = Surrogate(net, n=128)
    lay = random_layout(np.random.default_rng(5))
    w = WindCondition(117.0, 8.0)
    ref = model.predict([lay], [w])[0]
    for s in (1, 4, 6):
        got = model.predict([A.transform_layout(lay, s)], [A.transform_wind(w, s)])[0]
        ux, uy = A.transform_vector(ref.ux, ref.uy, s)
        assert np.allclose(got.ux, ux, atol=1e-4) and np.allclose(got.uy, uy, atol=1e-4)


def test_canonical_training_tensors_hold_one_sample_per_case() -> None:
    from wind_server.data.store import STORE_PATH, load_store

    cases = load_store(STORE_PATH)[:2]            # the committed store: no ../shared needed
    x, y, air = build_tensors(cases, channels=ALL_CHANNELS, canonical=True, progress=False)
    assert x.shape[0] == 2 and x.shape[1] == len(ALL_CHANNELS)
    ang = np.degrees(np.arctan2(x[:, CHANNELS.index("sin"), 0, 0].numpy(), x[:, CHANNELS.index("cos"), 0, 0].numpy()))
    assert ((ang >= -1e-6) & (ang <= 45.0 + 1e-6)).all()


def test_old_model_configs_load_with_the_base_channels() -> None:
    cfg = ModelConfig.from_json_dict({"in_channels": 10, "base_channels": 12})
    assert cfg.channels == CHANNELS and not cfg.canonical and cfg.norm == "none"
    with pytest.raises(ValueError, match="in_channels"):
        ModelConfig(in_channels=14)
    assert Layout is not None
