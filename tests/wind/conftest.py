"""Shared fixtures of the wind tests: a tiny randomly initialised surrogate checkpoint (fast, no training)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from wind_server.surrogate.model import ModelConfig, SurrogateNet
from wind_server.surrogate.train import TrainConfig, export

torch.set_num_threads(1)  # the machine's 2 cores are shared; tiny models gain nothing from more


@pytest.fixture()
def tiny_checkpoint(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    mcfg = ModelConfig(base_channels=4, depth=2, max_channels=8)
    net = SurrogateNet(mcfg)
    path = tmp_path / "tiny.pt"
    export(net, mcfg, TrainConfig(), {"note": "untrained test model"}, path)
    return path
