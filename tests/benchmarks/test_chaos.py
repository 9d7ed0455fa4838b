"""The chaos benchmark's parts (benchmarks/chaos.py): the hostile-client parts run in the normal suite (seconds);
the kill loops are slow (minutes) and run under ``-m slow``."""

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
def test_training_survives_wind_server_kills(tmp_path: Path) -> None:
    r = wind_kills(QUICK, tmp_path)
    assert r["crashes"] == 0 and r["iterations_done"] == r["iterations_asked"] and r["server_kills"] >= 1
