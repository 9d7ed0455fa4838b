"""``python -m trainer.train --cfd-pool FILE``: the wind phases fly the pool's OpenFOAM fields, no wind server."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocol.cli import InputError
from trainer.train_cli import parse_args, resolve_config


@pytest.fixture(scope="module")
def pool_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from wind_server.data.pool import split_cases, write_pool

    return write_pool(split_cases("train")[:3], tmp_path_factory.mktemp("pool") / "pool.npz")


def _train_phase2(run: Path, envs: int, iterations: int, *extra: str) -> int:
    """A quick pure-PPO run that starts in phase 2 (a wind phase), with ``extra`` flags."""
    from trainer.train import main as train_main

    return train_main(["--quick", "--num-envs", str(envs), "--steps-per-env", "8", "--no-progress",
                       "--iterations", str(iterations), "--start-phase", "2", "--imitation-iterations", "0",
                       "--run-dir", str(run), *extra])


def test_the_flag_reaches_the_config_and_off_drops_it(tmp_path: Path, pool_file: Path) -> None:
    cfg, _, _ = resolve_config(parse_args(["--run-dir", str(tmp_path / "a"), "--cfd-pool", str(pool_file)]))
    assert cfg.sim_overrides["cfd_pool_file"] == str(pool_file)
    off, _, _ = resolve_config(parse_args(["--run-dir", str(tmp_path / "b"), "--cfd-pool", "off"]))
    assert "cfd_pool_file" not in off.sim_overrides


def test_a_missing_pool_or_a_layout_beside_it_is_refused(tmp_path: Path, pool_file: Path) -> None:
    with pytest.raises(InputError, match="wind_server.data.pool"):
        resolve_config(parse_args(["--run-dir", str(tmp_path / "a"), "--cfd-pool", str(tmp_path / "none.npz")]))
    with pytest.raises(InputError, match="drop --layout"):
        resolve_config(parse_args(["--run-dir", str(tmp_path / "b"), "--cfd-pool", str(pool_file),
                                   "--layout", "data/manhattan/manhattan.json"]))


def test_a_wind_phase_trains_in_the_pool_without_a_wind_server(tmp_path: Path, pool_file: Path) -> None:
    """Phase 2 from the start, 2 iterations: the run never opens a wind link (none listens on the endpoint it
    would use, and --no-start-server would make that an error), and its checkpoint keeps the pool."""
    from trainer.checkpoint import checkpoint_meta

    run = tmp_path / "run"
    assert _train_phase2(run, 2, 2, "--no-start-server", "--wind-endpoint", "tcp/127.0.0.1:1",
                         "--cfd-pool", str(pool_file)) == 0
    meta = checkpoint_meta(run / "latest.pt")
    assert meta["train_config"]["sim_overrides"]["cfd_pool_file"] == str(pool_file)
    assert int(meta["curriculum"]["phase"]) == 2
    cfg = json.loads((run / "train_config.json").read_text())
    assert cfg["sim_overrides"]["cfd_pool_file"] == str(pool_file)


def test_the_fraction_needs_a_pool_and_reaches_the_config(tmp_path: Path, pool_file: Path, capsys) -> None:
    with pytest.raises(InputError, match="needs --cfd-pool"):
        resolve_config(parse_args(["--run-dir", str(tmp_path / "a"), "--cfd-pool-fraction", "0.5"]))
    with pytest.raises(SystemExit) as e:         # the flag's own bounds: one argparse line, exit 2
        resolve_config(parse_args(["--run-dir", str(tmp_path / "b"), "--cfd-pool", str(pool_file),
                                   "--cfd-pool-fraction", "1.5"]))
    assert e.value.code == 2 and "--cfd-pool-fraction: expected a number in (0, 1]" in capsys.readouterr().err
    cfg, _, _ = resolve_config(parse_args(["--run-dir", str(tmp_path / "c"), "--cfd-pool", str(pool_file),
                                           "--cfd-pool-fraction", "0.25"]))
    assert cfg.sim_overrides["cfd_pool_env_fraction"] == 0.25


def test_a_mixed_wind_phase_flies_the_pool_beside_the_wind_server(tmp_path: Path, pool_file: Path) -> None:
    """Fraction 0.5 of 4 envs: the trainer starts the (analytic) wind server for the two envs off the pool,
    trains 2 phase-2 iterations and stops the server."""
    run = tmp_path / "mix"
    assert _train_phase2(run, 4, 2, "--wind-model", "analytic", "--wind-endpoint", "tcp/127.0.0.1:7491",
                         "--cfd-pool", str(pool_file), "--cfd-pool-fraction", "0.5") == 0
    cfg = json.loads((run / "train_config.json").read_text())
    assert cfg["sim_overrides"]["cfd_pool_env_fraction"] == 0.5
    assert '"event": "stopped"' in (run / "wind_server.log").read_text()
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["phase"] for m in lines] == [2, 2]


def test_the_control_flies_the_pools_layouts_in_the_service_wind(tmp_path: Path, pool_file: Path) -> None:
    """--cfd-pool-wind service: the pool's layouts and directions, the wind server's fields (it is started)."""
    from trainer.config import WindConfig

    with pytest.raises(ValueError, match="pool_fields"):
        WindConfig(pool_fields="les")
    run = tmp_path / "control"
    assert _train_phase2(run, 2, 1, "--wind-model", "analytic", "--wind-endpoint", "tcp/127.0.0.1:7492",
                         "--cfd-pool", str(pool_file), "--cfd-pool-wind", "service") == 0
    cfg = json.loads((run / "train_config.json").read_text())
    assert cfg["wind"]["pool_fields"] == "service" and cfg["sim_overrides"]["cfd_pool_file"] == str(pool_file)
    assert '"event": "stopped"' in (run / "wind_server.log").read_text()
