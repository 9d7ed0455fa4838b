"""The surrogate's recipe and device: a CPU run keeps v0.6's recipe exactly, ``large`` is ~9x the parameters, and
the served model runs on the device it is given (the CPU here; a GPU where one is)."""

from __future__ import annotations

import pytest

from wind_server.surrogate.model import ModelConfig, SurrogateNet, count_parameters
from wind_server.surrogate.recipe import recipe_for, scale_recipe
from wind_server.surrogate.train import TrainConfig


def test_auto_is_the_base_recipe_on_the_cpu_and_large_on_a_gpu() -> None:
    assert recipe_for("auto", "cpu") == "base" and recipe_for("auto", "cuda:0") == "large"
    assert recipe_for("base", "cuda:0") == "base" and recipe_for("large", "cpu") == "large"
    with pytest.raises(ValueError, match="--recipe"):
        recipe_for("huge", "cpu")


def test_base_changes_nothing_and_large_is_about_nine_times_the_parameters() -> None:
    m, t = ModelConfig(), TrainConfig()
    assert scale_recipe(m, t, "base") == (m, t)
    ml, tl = scale_recipe(m, t, "large")
    assert (ml.base_channels, tl.epochs, tl.batch_size) == (3 * m.base_channels, 2 * t.epochs, 4 * t.batch_size)
    ratio = count_parameters(SurrogateNet(ml)) / count_parameters(SurrogateNet(m))
    assert 8.0 < ratio < 9.5, ratio            # 3x3 conv weights grow with width^2; biases and norms with width


def test_a_gpu_surrogate_is_refused_in_one_line_where_there_is_none(tmp_path) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is here")
    from protocol.device import DeviceError
    from wind_server.surrogate.inference import Surrogate

    with pytest.raises(DeviceError, match="no GPU here"):
        Surrogate(SurrogateNet(ModelConfig()), freeze=False, device="cuda")
