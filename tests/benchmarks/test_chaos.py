"""The chaos benchmark's parts (benchmarks/chaos.py): the hostile-client parts run in the normal suite (seconds);
the kill loops are slow (minutes) and run under ``-m slow``; wind_kills kills the server of a real scripts/up.sh
launch."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.chaos import ChaosConfig, impostor, trainer_kills, wind_kills

QUICK = ChaosConfig.quick_config()


def test_an_impostor_replica_never_gets_a_field_accepted() -> None:
    r = impostor(QUICK)
    assert r["impostor_replies"] > 0 and r["accepted_from_impostor"] == 0 and r["valid_fields"] == r["solves"]


@pytest.mark.slow
def test_trainer_kills_resume_at_the_checkpoint(tmp_path: Path) -> None:
    r = trainer_kills(QUICK, tmp_path)
    assert r["corrupt_checkpoints"] == 0 and r["wrong_resumes"] == 0 and r["resumes"] >= 1


@pytest.mark.slow
def test_make_up_survives_three_kills_of_its_wind_server(tmp_path: Path) -> None:
    """The main job (scripts/up.sh, its supervisor, the trainer with --no-start-server): the server it started is
    SIGKILLed 3 times; the run reaches its last iteration, exits 0, and says each restart."""
    r = wind_kills(QUICK, tmp_path)
    assert QUICK.wind_kills == 3 and r["server_kills"] == 3 and len(r["kill_to_ready_s"]) == 3, r
    assert r["up_exit"] == 0 and r["iterations_done"] == r["iterations_asked"] and r["checkpoint_loads"], r
    assert r["restarts"] == 3 and r["restarts_in_server_log"] == 3 and not r["gave_up"], r
