"""Argument handling of trainer.evaluate that needs no policy run."""

import pytest

from trainer.evaluate import parse_outcomes, summarize


def test_parse_outcomes() -> None:
    assert parse_outcomes(None) == ()
    assert parse_outcomes("") == ()
    assert parse_outcomes("timeout, out_of_bounds") == ("timeout", "out_of_bounds")
    with pytest.raises(ValueError, match="unknown outcome.*'crash'"):
        parse_outcomes("timeout,crash")


def test_summarize_hand_computed() -> None:
    recs = [{"outcome": "success", "time_s": 60.0, "path_m": 900.0},
            {"outcome": "success", "time_s": 80.0, "path_m": 1100.0},
            {"outcome": "timeout", "time_s": 180.0, "path_m": 500.0},
            {"outcome": "collision", "time_s": 10.0, "path_m": 100.0}]
    s = summarize(recs)
    assert s["episodes"] == 4
    assert (s["success_rate"], s["timeout_rate"], s["collision_rate"], s["out_of_bounds_rate"]) == (0.5, 0.25, 0.25, 0.0)
    assert s["mean_time_s"] == 70.0 and s["mean_path_m"] == 1000.0   # over successes only


def test_wind_precision_reaches_the_server_command() -> None:
    from trainer.envs import WindLink
    from trainer.evaluate import parse_args
    from trainer.wind_process import WindServerProcess

    assert parse_args([]).wind_precision == "fp32"      # evaluation figures independent of the CPU
    cmd = WindServerProcess(WindLink("surrogate", precision="fp32").spec).command()
    assert cmd[cmd.index("--precision") + 1] == "fp32"
    assert "--precision" not in WindServerProcess(WindLink("analytic", precision="fp32").spec).command()
    assert "--precision" not in WindServerProcess(WindLink("surrogate").spec).command()
