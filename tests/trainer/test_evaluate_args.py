"""Argument handling of trainer.evaluate that needs no policy run."""

import pytest

from sim_server.outcomes import parse_outcomes
from trainer.eval_summary import summarize


def test_parse_outcomes() -> None:
    assert parse_outcomes(None) == ()
    assert parse_outcomes("") == ()
    assert parse_outcomes("timeout, out_of_bounds") == ("timeout", "out_of_bounds")
    with pytest.raises(ValueError, match="unknown outcome.*'crash'"):
        parse_outcomes("timeout,crash")


def test_summarize_hand_computed() -> None:
    recs = [{"outcome": "success", "time_s": 60.0, "path_m": 900.0, "reward": 100.0},
            {"outcome": "success", "time_s": 80.0, "path_m": 1100.0, "reward": 90.0},
            {"outcome": "timeout", "time_s": 180.0, "path_m": 500.0, "reward": 10.0},
            {"outcome": "collision", "time_s": 10.0, "path_m": 100.0, "reward": -20.0}]
    s = summarize(recs)
    assert s["episodes"] == 4
    assert (s["success_rate"], s["timeout_rate"], s["collision_rate"], s["out_of_bounds_rate"]) == (0.5, 0.25, 0.25, 0.0)
    assert s["mean_time_s"] == 70.0 and s["mean_path_m"] == 1000.0   # over successes only
    assert s["mean_reward"] == 45.0                                    # over all episodes


def test_wind_precision_reaches_the_server_command() -> None:
    from trainer.envs import WindLink
    from trainer.eval_cli import parse_config
    from trainer.wind_process import WindServerProcess

    assert parse_config([]).wind_precision == "fp32"      # evaluation figures independent of the CPU
    cmd = WindServerProcess(WindLink("surrogate", precision="fp32").spec).command()
    assert cmd[cmd.index("--precision") + 1] == "fp32"
    assert "--precision" not in WindServerProcess(WindLink("analytic", precision="fp32").spec).command()
    assert "--precision" not in WindServerProcess(WindLink("surrogate").spec).command()


# ---- bad inputs fail fast (before torch, the simulator or a wind server), one line naming flag and file ----
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _bad_inputs(tmp: Path) -> list[tuple[list[str], str]]:
    (tmp / "notes.txt").write_text("not a checkpoint")
    (tmp / "empty.pt").write_bytes(b"")
    (tmp / "bad.json").write_text('{"buildings": [[10, 10, 5, 20]]}')
    np.savez(tmp / "shape.npz", Ux=np.zeros((4, 4)), Uy=np.zeros((4, 5)))
    np.savez(tmp / "nan.npz", Ux=np.full((4, 4), np.nan), Uy=np.zeros((4, 4)))
    np.savez(tmp / "keys.npz", U=np.zeros(3))
    return [
        (["--checkpoint", str(tmp / "missing.pt")], f"--checkpoint {tmp / 'missing.pt'}: no such file"),
        (["--checkpoint", str(tmp / "empty.pt")], "empty"),
        (["--checkpoint", str(tmp / "notes.txt")], "not a torch checkpoint"),
        (["--checkpoint", "checkpoints/wind_surrogate.pt"], "not a policy written by trainer.train"),
        (["--pilot", "expert", "--layout", str(tmp / "bad.json")], f"--layout {tmp / 'bad.json'}: buildings[0]"),
        (["--pilot", "expert", "--wind-field", str(tmp / "notes.txt")], "not an .npz archive"),
        (["--pilot", "expert", "--wind-field", str(tmp / "shape.npz")], "same N x N grid"),
        (["--pilot", "expert", "--wind-field", str(tmp / "nan.npz")], "NaN"),
        (["--pilot", "expert", "--wind-field", str(tmp / "keys.npz")], "missing ['Ux', 'Uy']"),
        (["--episodes", "0"], "--episodes: must be >= 1"),
        (["--max-episode-s", "-3"], "--max-episode-s"),
        (["--plot-outcomes", "crash"], "--plot-outcomes"),
        (["--map-filter", "-2"], "--map-filter: must be >= 0"),
        (["--map-filter", "4", "--shield", "off"], "flies without"),
        (["--pilot", "expert", "--map-filter", "4"], "flies without"),
        (["--pilot", "hybrid", "--escape", "on"], "choose one"),
        (["--pilot", "hybrid", "--stochastic"], "--pilot hybrid"),
    ]


def test_bad_inputs_fail_fast_with_one_line(tmp_path: Path) -> None:
    for argv, expect in _bad_inputs(tmp_path):
        t0 = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "trainer.evaluate", *argv, "--out", str(tmp_path / "o")],
                             cwd=REPO, capture_output=True, text=True, timeout=60)
        wall = time.monotonic() - t0
        assert res.returncode == 2, (argv, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0], (argv, res.stderr)
        assert "Traceback" not in res.stderr
        assert wall < 2.0, (argv, wall)


def test_help_is_fast_and_shows_defaults() -> None:
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "trainer.evaluate", "--help"], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0 and time.monotonic() - t0 < 2.0
    assert res.stdout.startswith("usage: python -m trainer.evaluate")
    assert "(default: checkpoints/policy.pt)" in " ".join(res.stdout.split())


def test_checkpoint_that_runs_code_is_refused(tmp_path: Path) -> None:
    """A .pt whose pickle would call os.system is refused by weights_only loading: the command never runs."""
    import pickle
    import zipfile

    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            import os
            return (os.system, (f"touch {marker}",))

    ck = tmp_path / "evil.pt"
    with zipfile.ZipFile(ck, "w") as z:   # the torch archive layout, with names the fast check looks for
        z.writestr("evil/data.pkl", pickle.dumps({"train_config": {}, "actor_state_dict": Evil()}, protocol=2))
        z.writestr("evil/version", "3\n")
    from trainer.pilots import load_actor

    with pytest.raises(ValueError, match="refused"):
        load_actor(ck, obs=None)
    assert not marker.exists()


def test_escape_needs_the_filter() -> None:
    from trainer.config import TrainConfig
    from trainer.pilots import shield_config

    cfg = TrainConfig()                                   # filter on, stuck recovery off
    assert shield_config("config", cfg).escape is False
    on = shield_config("config", cfg, "on")
    assert on.escape and on.enabled and on.escape_terminal_m == 50.0
    with pytest.raises(ValueError, match="needs the safety filter"):
        shield_config("off", cfg, "on")
