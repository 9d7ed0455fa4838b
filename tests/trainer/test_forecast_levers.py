"""The forecast pilot's training levers together (--residual-command, --teacher forecast, --privileged-critic,
--aux-wind): a short run in served wind records them and its checkpoint holds the networks they imply; the
auxiliary label is hand-computed."""

from __future__ import annotations

import json
import socket
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from sim_server.forecast import ForecastConfig
from sim_server.observation import OBS_DIM
from trainer.imitation import DaggerLearner
from trainer.train import main as train_main


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_wind_label_is_the_true_wind_in_the_target_frame() -> None:
    """Target straight north of the drone: x' is north, y' is west; a 6.7 m/s east wind reads (0, -0.5) / top."""
    learner = object.__new__(DaggerLearner)
    state = SimpleNamespace(pos_w_m=np.array([[100.0, 100.0, 30.0]]), target_w_m=np.array([[100.0, 500.0, 30.0]]),
                            wind_at_drone_ms=np.array([[6.7, 0.0]]))
    learner.expert = SimpleNamespace(state=state, top_ms=13.4)
    np.testing.assert_allclose(learner._wind_label(), [[0.0, -0.5]], atol=1e-12)


def test_a_run_with_every_lever_records_them(tmp_path: Path) -> None:
    run = tmp_path / "levers"
    rc = train_main(["--quick", "--start-phase", "2", "--imitation-iterations", "2", "--iterations", "3",
                     "--observation", "forecast", "--residual-command", "--teacher", "forecast",
                     "--privileged-critic", "--aux-wind", "0.5", "--run-dir", str(run), "--wind-model", "analytic",
                     "--wind-endpoint", f"tcp/127.0.0.1:{_port()}", "--no-progress"])
    assert rc == 0
    cfg = json.loads((run / "train_config.json").read_text())
    assert cfg["model"]["residual_command"] and cfg["forecast"]["true_patch"]
    assert cfg["imitation"]["teacher"] == "forecast" and cfg["imitation"]["aux_wind_weight"] == 0.5
    ck = torch.load(run / "latest.pt", weights_only=True)
    fc = ForecastConfig(true_patch=True)
    assert ck["actor_state_dict"]["obs_normalizer._mean"].shape[-1] == OBS_DIM + fc.dim
    assert ck["critic_state_dict"]["obs_normalizer._mean"].shape[-1] == OBS_DIM + fc.dim + fc.privileged_dim
    assert ck["actor_state_dict"]["aux_head.weight"].shape == (2, cfg["model"]["rnn_hidden_dim"])
    assert not any(k.startswith("aux_head") for k in ck["critic_state_dict"])
