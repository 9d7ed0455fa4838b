"""Surrogate: checkpoint loading with weights_only=True, Reynolds scaling in inference, a training step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from protocol.layout import WindCondition, random_layout
from wind_server.surrogate.inference import DEFAULT_CHECKPOINT, Surrogate, resolve_precision
from wind_server.surrogate.losses import LOSSES, loss_fn, rel_l2_velocity
from wind_server.surrogate.model import ModelConfig, SurrogateNet


def test_checkpoint_loads_weights_only(tiny_checkpoint: Path) -> None:
    blob = torch.load(tiny_checkpoint, weights_only=True)
    assert blob["format"] == "windsar-surrogate-v1"
    assert tiny_checkpoint.with_suffix(".json").is_file()
    Surrogate.load(tiny_checkpoint)


def test_shipped_checkpoint_loads_and_is_small() -> None:
    if not DEFAULT_CHECKPOINT.is_file():
        pytest.skip("checkpoints/wind_surrogate.pt not trained yet")
    assert DEFAULT_CHECKPOINT.stat().st_size < 20 * 2 ** 20
    torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    assert DEFAULT_CHECKPOINT.with_suffix(".json").is_file()


def test_reynolds_scaling_in_inference(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    lay = random_layout(3)
    f5, f10 = model.predict([lay, lay], [WindCondition(40.0, 5.0), WindCondition(40.0, 10.0)])
    assert np.allclose(f10.ux, 2 * f5.ux, rtol=1e-5, atol=1e-6)
    assert np.allclose(f10.uy, 2 * f5.uy, rtol=1e-5, atol=1e-6)
    assert np.allclose(f10.p, 4 * f5.p, rtol=1e-5, atol=1e-6)
    solid = f5.ux == 0
    assert f5.ux.shape == (128, 128) and f5.ux.dtype == np.float32 and f5.model == "surrogate"
    from wind_server.geometry import solid_mask
    m = solid_mask(lay) == 1
    assert (f5.ux[m] == 0).all() and (f5.uy[m] == 0).all() and solid[m].all()
    assert f5.dx_m == pytest.approx(914.4 / 128)


def test_predict_rejects_mismatched_lengths(tiny_checkpoint: Path) -> None:
    with pytest.raises(ValueError, match="winds"):
        Surrogate.load(tiny_checkpoint).predict([random_layout(1)], [])


def test_precision_choices(tiny_checkpoint: Path) -> None:
    assert resolve_precision("fp32") == "fp32" and resolve_precision("bf16") == "bf16"
    assert resolve_precision("auto") in ("fp32", "bf16")
    with pytest.raises(ValueError, match="precision must be one of"):
        Surrogate.load(tiny_checkpoint, precision="fp16")


@pytest.mark.parametrize("freeze", [True, False])
def test_bf16_matches_fp32(tiny_checkpoint: Path, freeze: bool) -> None:
    """bf16 autocast (traced or eager) returns float32 fields within 2 % relative L2 of full float32."""
    ref = Surrogate.load(tiny_checkpoint, precision="fp32")
    low = Surrogate(ref.net, precision="bf16", freeze=freeze)
    assert low.precision == "bf16"
    lays, winds = [random_layout(4), random_layout(5)], [WindCondition(10.0, 5.0), WindCondition(200.0, 5.0)]
    a, b = ref.predict(lays, winds), low.predict(lays, winds)
    for fa, fb in zip(a, b):
        assert fb.ux.dtype == np.float32
        rel = np.linalg.norm(np.hypot(fa.ux - fb.ux, fa.uy - fb.uy)) / np.linalg.norm(np.hypot(fa.ux, fa.uy))
        assert 0 < rel < 0.02


def test_missing_checkpoint_message(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="train"):
        Surrogate.load(tmp_path / "none.pt")


@pytest.mark.parametrize("loss", LOSSES)
def test_training_steps_reduce_the_loss(loss: str) -> None:
    torch.manual_seed(0)
    net = SurrogateNet(ModelConfig(base_channels=4, depth=2, max_channels=8))
    x = torch.randn(2, 10, 32, 32)
    air = (torch.rand(2, 1, 32, 32) > 0.2).float()
    y = torch.tanh(x[:, 5:8]) * air            # a learnable target
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    first = None
    for _ in range(30):
        l = loss_fn(loss, net(x, air), y, air, net.out_std)
        first = float(l.detach()) if first is None else first
        opt.zero_grad()
        l.backward()
        opt.step()
    assert float(l.detach()) < 0.9 * first


def test_rel_l2_metric_hand_case() -> None:
    y = torch.zeros(1, 3, 2, 2)
    y[0, 0] = 1.0
    pred = y.clone()
    pred[0, 0] = 1.5
    air = torch.ones(1, 1, 2, 2)
    assert float(rel_l2_velocity(pred, y, air)[0]) == pytest.approx(0.5)
    air[0, 0, 0, 0] = 0
    assert float(rel_l2_velocity(pred, y, air)[0]) == pytest.approx(0.5)
