"""The surrogate's second stage (model.Refiner), its frozen-first-stage training, and the continuity residual
(losses.rel_divergence), hand-computed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from wind_server.surrogate.inference import Surrogate
from wind_server.surrogate.losses import divergence_2d, loss_fn, rel_divergence
from wind_server.surrogate.model import ModelConfig, SurrogateNet
from wind_server.surrogate.start import load_init, trainable_parameters
from wind_server.surrogate.train import TrainConfig, export


def test_divergence_of_a_linear_field() -> None:
    """u_x = 2 ix, u_y = -0.5 iy (per cell): du_x/dx + du_y/dy = 1.5 at every interior cell; a solid cell
    removes itself and its four neighbours from the mask."""
    n = 6
    iy, ix = torch.meshgrid(torch.arange(n, dtype=torch.float32), torch.arange(n, dtype=torch.float32),
                            indexing="ij")
    u = torch.stack([2.0 * ix, -0.5 * iy]).unsqueeze(0)
    air = torch.ones(1, 1, n, n)
    air[0, 0, 3, 3] = 0.0
    div, mask = divergence_2d(u, air)
    assert div.shape == (1, 1, 4, 4)
    torch.testing.assert_close(div, torch.full_like(div, 1.5))
    assert mask.sum() == 16 - 5     # the solid cell (3, 3) and its 4 neighbours, all interior here


def test_rel_divergence_is_zero_for_a_shear_and_one_for_a_pure_expansion() -> None:
    """A shear u_x = iy is divergence-free: 0. For u = y = (ix, 0) (div 1, du_x/dx 1, du_y/dy 0) the ratio is 1."""
    n = 6
    iy, ix = torch.meshgrid(torch.arange(n, dtype=torch.float32), torch.arange(n, dtype=torch.float32),
                            indexing="ij")
    air = torch.ones(1, 1, n, n)
    expand = torch.stack([ix, torch.zeros_like(ix), torch.zeros_like(ix)]).unsqueeze(0)
    shear = torch.stack([iy, torch.zeros_like(iy), torch.zeros_like(iy)]).unsqueeze(0)
    assert float(rel_divergence(shear, expand, air)) == pytest.approx(0.0)
    assert float(rel_divergence(expand, expand, air)) == pytest.approx(1.0)
    base = loss_fn("rel_l2", expand, expand, air, torch.ones(3))
    with_div = loss_fn("rel_l2", expand, expand, air, torch.ones(3), div_weight=0.5)
    assert float(with_div - base) == pytest.approx(0.5)


@pytest.mark.parametrize("heads", [False, True])
def test_a_new_refiner_starts_as_the_identity_and_exports(tiny_checkpoint: Path, tmp_path: Path, heads: bool,
                                                          ) -> None:
    """--init-from a one-stage checkpoint: the same prediction; the exported two-stage model loads in the
    service's Surrogate (frozen trace) and predicts the same, also with fidelity heads (the refiner reads both,
    the service serves the URANS one)."""
    blob = torch.load(tiny_checkpoint, weights_only=True)
    cfg = replace(ModelConfig.from_json_dict(blob["model_config"]), refiner_channels=4, refiner_depth=2,
                  fidelity_heads=heads)
    net = SurrogateNet(cfg)
    load_init(net, str(tiny_checkpoint))
    plain = Surrogate.load(tiny_checkpoint, precision="fp32").net
    x, air = torch.randn(2, 10, 128, 128), (torch.rand(2, 1, 128, 128) > 0.2).float()
    with torch.inference_mode():
        torch.testing.assert_close(net(x, air), plain(x, air), atol=1e-4, rtol=1e-4)
    path = tmp_path / "refined.pt"
    export(net, cfg, TrainConfig(), {"note": "test"}, path)
    sur = Surrogate.load(path, precision="fp32")
    assert sur.net.refiner is not None
    with torch.inference_mode():
        torch.testing.assert_close(sur.net(x, air), plain(x, air), atol=1e-4, rtol=1e-4)


def test_train_only_refiner_freezes_the_first_stage(tiny_checkpoint: Path) -> None:
    """Only the refiner's parameters are trained; one gradient step moves them and leaves the first stage."""
    blob = torch.load(tiny_checkpoint, weights_only=True)
    cfg = replace(ModelConfig.from_json_dict(blob["model_config"]), refiner_channels=4, refiner_depth=2)
    net = SurrogateNet(cfg)
    load_init(net, str(tiny_checkpoint))
    params = trainable_parameters(net, "refiner")
    assert {id(p) for p in params} == {id(p) for p in net.refiner.parameters()}   # type: ignore[union-attr]
    before = {k: v.clone() for k, v in net.net.state_dict().items()}
    opt = torch.optim.SGD(params, lr=0.1)
    x, air = torch.randn(2, 10, 128, 128), torch.ones(2, 1, 128, 128)
    net(x, air).pow(2).mean().backward()
    opt.step()
    for k, v in net.net.state_dict().items():
        torch.testing.assert_close(v, before[k])
    assert float(net.refiner.unet.head.weight.detach().abs().sum()) > 0   # type: ignore[union-attr]
    with pytest.raises(ValueError, match="refiner-channels"):
        trainable_parameters(SurrogateNet(ModelConfig.from_json_dict(blob["model_config"])), "refiner")
    with pytest.raises(ValueError, match="train_only"):
        trainable_parameters(net, "decoder")


def test_cli_refuses_a_refiner_run_without_a_refiner(tiny_checkpoint: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from wind_server.surrogate.train import main

    with pytest.raises(SystemExit):
        main(["--init-from", str(tiny_checkpoint), "--train-only", "refiner", "--epochs", "1",
              "--checkpoint", str(tmp_path / "out.pt"), "--state", str(tmp_path / "state.pt")])
    assert "has no refiner" in capsys.readouterr().err
    with pytest.raises(ValueError, match="refiner_depth"):
        ModelConfig(depth=2, refiner_channels=4, refiner_depth=3)
