"""The global Fourier filter block of the surrogate (model.SpectralMix), hand-computed, and its checkpoints."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from wind_server.surrogate.inference import Surrogate
from wind_server.surrogate.model import ModelConfig, SpectralMix, SurrogateNet
from wind_server.surrogate.start import load_init
from wind_server.surrogate.train import TrainConfig, export


def test_a_new_block_is_the_identity() -> None:
    blk = SpectralMix(4, 3)
    h = torch.randn(2, 4, 16, 16)
    torch.testing.assert_close(blk(h), h)


def test_a_constant_map_is_scaled_by_the_dc_filter() -> None:
    """A constant map has only the (0, 0) frequency: with filter value 2 + 0i there and the 1x1 mix the identity,
    the output is h + 2 h = 3 h. A pure x-wave of frequency 1 is kept with filter 0.5 at (0, 1): h + 0.5 h."""
    blk = SpectralMix(1, 2)
    with torch.no_grad():
        blk.filt_re.zero_()
        blk.filt_im.zero_()
        blk.filt_re[0, 0, 0] = 2.0
        blk.filt_re[0, 0, 1] = 0.5
        blk.mix.weight.fill_(1.0)
    const = torch.full((1, 1, 8, 8), 0.7)
    torch.testing.assert_close(blk(const), 3.0 * const)
    x = torch.arange(8.0)
    wave = torch.cos(2 * torch.pi * x / 8).expand(8, 8).reshape(1, 1, 8, 8)
    torch.testing.assert_close(blk(wave), 1.5 * wave, atol=1e-5, rtol=1e-5)


def test_modes_above_the_kept_ones_pass_unfiltered() -> None:
    """A wave of frequency 3 along x, beyond 2 kept modes: the filtered part is zero whatever the filter."""
    blk = SpectralMix(1, 2)
    with torch.no_grad():
        blk.filt_re.fill_(5.0)
        blk.mix.weight.fill_(1.0)
    x = torch.arange(8.0)
    wave = torch.cos(2 * torch.pi * 3 * x / 8).expand(8, 8).reshape(1, 1, 8, 8)
    torch.testing.assert_close(blk(wave), wave, atol=1e-5, rtol=1e-5)


def test_bad_levels_are_refused() -> None:
    with pytest.raises(ValueError, match="spectral_levels"):
        ModelConfig(depth=2, spectral_levels=(2,))
    with pytest.raises(ValueError, match="spectral_modes"):
        ModelConfig(spectral_levels=(1,), spectral_modes=0)


def test_a_plain_checkpoint_starts_a_spectral_model_unchanged(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """--init-from a U-Net without the blocks: the same prediction; the exported model (config with its levels)
    loads in the service's Surrogate and runs its frozen trace."""
    blob = torch.load(tiny_checkpoint, weights_only=True)
    cfg = replace(ModelConfig.from_json_dict(blob["model_config"]), spectral_levels=(0, 1), spectral_modes=4)
    net = SurrogateNet(cfg)
    load_init(net, str(tiny_checkpoint))
    plain = Surrogate.load(tiny_checkpoint, precision="fp32").net
    x, air = torch.randn(2, 10, 128, 128), torch.ones(2, 1, 128, 128)
    with torch.inference_mode():
        torch.testing.assert_close(net(x, air), plain(x, air), atol=1e-4, rtol=1e-4)
    path = tmp_path / "spec.pt"
    export(net, cfg, TrainConfig(), {"note": "test"}, path)
    sur = Surrogate.load(path, precision="fp32")
    assert sur.net.net.cfg.spectral_levels == (0, 1)
    with torch.inference_mode():
        torch.testing.assert_close(sur.net(x, air), plain(x, air), atol=1e-4, rtol=1e-4)


def test_init_from_a_spectral_checkpoint_refuses_other_blocks(tiny_checkpoint: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """--spectral-levels that differ from the blocks the --init-from checkpoint already has: refused, not ignored."""
    from wind_server.surrogate.train import main

    blob = torch.load(tiny_checkpoint, weights_only=True)
    cfg = replace(ModelConfig.from_json_dict(blob["model_config"]), spectral_levels=(1,), spectral_modes=4)
    path = tmp_path / "spec.pt"
    export(SurrogateNet(cfg), cfg, TrainConfig(), {"note": "test"}, path)
    with pytest.raises(SystemExit):
        main(["--init-from", str(path), "--spectral-levels", "0,1", "--epochs", "1",
              "--checkpoint", str(tmp_path / "out.pt"), "--state", str(tmp_path / "state.pt")])
    assert "already has blocks" in capsys.readouterr().err
