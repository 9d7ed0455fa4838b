"""Training the forecast pilot (``--observation forecast``): the checkpoint records the observation and the
networks read the 87 values and the forecast block; commands that cannot give the forecast refuse it in one
line instead of flying it on zeros."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import torch

from sim_server.forecast import ForecastConfig
from sim_server.observation import OBS_DIM
from trainer.train import main as train_main

REPO = Path(__file__).resolve().parents[2]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_forecast_pilot_trains_in_served_wind_and_records_its_observation(tmp_path: Path) -> None:
    run = tmp_path / "fc"
    rc = train_main(["--quick", "--start-phase", "2", "--imitation-iterations", "2", "--iterations", "3",
                     "--observation", "forecast", "--forecast-error", "20,25", "--run-dir", str(run),
                     "--wind-model", "analytic", "--wind-endpoint", f"tcp/127.0.0.1:{_port()}", "--no-progress"])
    assert rc == 0
    cfg = json.loads((run / "train_config.json").read_text())
    assert cfg["forecast"]["enabled"] and (cfg["forecast"]["error_deg"], cfg["forecast"]["error_pct"]) == (20.0, 25.0)
    ck = torch.load(run / "latest.pt", weights_only=True)
    width = OBS_DIM + ForecastConfig().dim
    assert ck["actor_state_dict"]["obs_normalizer._mean"].shape[-1] == width == 595
    assert ck["critic_state_dict"]["obs_normalizer._mean"].shape[-1] == width
    ck_path = str(run / "latest.pt")
    # a run's budget counts its earlier parts: resumed with less budget than its log spent, it trains nothing
    from trainer.train import training_time_s

    spent = training_time_s(run / "metrics.jsonl")
    assert spent > 0
    rc = train_main(["--run-dir", str(run), "--resume", "--budget-minutes", f"{spent / 120:.6f}", "--no-progress",
                     "--wind-endpoint", f"tcp/127.0.0.1:{_port()}"])
    assert rc == 0 and training_time_s(run / "metrics.jsonl") == spent
    # trainer.evaluate flies it with the served forecast of each episode's weather report
    out = tmp_path / "eval"
    p = subprocess.run([sys.executable, "-m", "trainer.evaluate", "--checkpoint", ck_path, "--episodes", "5",
                        "--num-envs", "5", "--wind", "analytic", "--no-feasibility", "--plots", "0", "--out", str(out),
                        "--forecast-error", "20,25", "--wind-endpoint", f"tcp/127.0.0.1:{_port()}"],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["episodes"] == 5
    assert json.loads((out / "eval.json").read_text())["args"]["forecast_error"] == "20,25"
    # a forecast it cannot be given is refused in one line, nothing flown: a field file that names no inlet
    import numpy as np

    bare = tmp_path / "bare.npz"
    np.savez(bare, Ux=np.ones((8, 8), np.float32), Uy=np.zeros((8, 8), np.float32), dx_m=np.float64(914.4 / 8))
    for extra, words in ((["--wind-field", str(bare)], "names no inlet wind"), (["--workers", "2", "--wind", "none"],
                         "--workers 2"), (["--pilot", "hybrid"], "flies alone")):
        p = subprocess.run([sys.executable, "-m", "trainer.evaluate", "--checkpoint", ck_path, "--episodes", "2",
                            *extra], cwd=REPO, capture_output=True, text=True, timeout=60)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and words in lines[0], (extra, p.stderr)


def test_a_paper_run_keeps_the_87_values(tmp_path: Path) -> None:
    from trainer.train_cli import parse_args, plan_run

    plan = plan_run(parse_args(["--run-dir", str(tmp_path / "p")]))
    assert plan.cfg.observation == "paper87" and plan.cfg.obs_groups() == ["policy"]
    plan = plan_run(parse_args(["--run-dir", str(tmp_path / "f"), "--observation", "forecast"]))
    assert plan.cfg.observation == "forecast" and plan.cfg.obs_groups() == ["policy", "forecast"]


def test_a_scenario_reads_its_own_forecast_never_the_flown_field() -> None:
    """``flight.batch.scenario_env``: the forecast observation of a benchmark's case is its plan_field (the field
    of its weather report) and the report block is that field's inlet, not the flown one."""
    import math

    import numpy as np

    from flight.batch import scenario_env
    from flight.scenario import Scenario
    from protocol.layout import WindCondition, random_layout
    from protocol.schemas import WindField

    lay = random_layout(5)
    flown, report = WindCondition(30.0, 8.0), WindCondition(40.0, 9.2)
    sc = Scenario(lay, field=WindField.uniform(flown, n=64, district_size_m=lay.district_size_m),
                  plan_field=WindField.uniform(report, n=64, district_size_m=lay.district_size_m))
    env = scenario_env([sc], 2, seed=1, forecast=ForecastConfig(enabled=True))
    try:
        block = env.get_observations()["forecast"].numpy()
        core = env.core
        for i in range(2):
            d = core.target[i, :2] - core.pos[i, :2]
            rel = math.radians(report.angle_deg) - math.atan2(d[1], d[0])
            assert np.allclose(block[i, 379:382], [report.speed_ms / 13.4, math.cos(rel), math.sin(rel)], atol=1e-5)
            assert core.forecast.fields[i] is sc.plan_field and core.fields[i] is sc.field
    finally:
        env.close()
    import pytest

    with pytest.raises(ValueError, match="plan_field"):
        scenario_env([Scenario(lay, field=sc.field)], 1, seed=1, forecast=ForecastConfig(enabled=True))


def test_a_field_without_meta_takes_its_inlet_from_the_layout_json(tmp_path: Path) -> None:
    """DESIGN.md: a forecast pilot's inlet is the npz's meta_json, or else the layout JSON's ``wind``."""
    import numpy as np

    from protocol.layout import WindCondition, random_layout
    from trainer.eval_cli import field_inlet

    bare = tmp_path / "bare.npz"
    np.savez(bare, Ux=np.ones((8, 8), np.float32), Uy=np.zeros((8, 8), np.float32), dx_m=np.float64(914.4 / 8))
    lay = random_layout(3)
    with_wind, without = tmp_path / "w.json", tmp_path / "n.json"
    with_wind.write_text(json.dumps(lay.to_json_dict(WindCondition(30.0, 9.0))))
    without.write_text(json.dumps(lay.to_json_dict()))
    assert field_inlet(str(bare), str(with_wind)) == WindCondition(30.0, 9.0)
    assert field_inlet(str(bare), str(without)) is None and field_inlet(str(bare), None) is None
