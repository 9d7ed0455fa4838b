"""The OpenFOAM sweep's executors (wind_server/cfd/sweep.py) on small fast cases (32 x 32, shortened): the
submitit path in its local mode, a failed case recorded while the sweep goes on, and a case killed mid-run that
runs again on resume. Needs OpenFOAM."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.wind.openfoam_mark import OPENFOAM
from wind_server.cfd.config import CfdConfig
from wind_server.cfd.sweep import SWEEP_LOG, CaseJob, SweepConfig, run_sweep

REPO = Path(__file__).resolve().parents[2]
pytestmark = OPENFOAM

CFG = CfdConfig(n=32, steps_scale=0.2)


def _log(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / SWEEP_LOG).read_text().splitlines()]


@pytest.mark.parametrize("executor", ["submitit-local", "local"])
def test_a_failed_case_is_recorded_and_the_sweep_goes_on(tmp_path: Path, executor: str) -> None:
    pytest.importorskip("submitit")
    out, work = tmp_path / "out", tmp_path / "work"
    out.mkdir()
    done, failed = [], []
    # seed 1000 belongs to the shared set: generate_one refuses it inside the job (a ValueError), 21 runs
    run_sweep([1000, 21], CaseJob(out, CFG, work, "test"), SweepConfig(executor=executor, workers=2),
              done.append, lambda s, e: failed.append((s, str(e))))
    assert [r["seed"] for r in done] == [21] and (out / "case_0000021.npz").is_file()
    assert len(failed) == 1 and failed[0][0] == 1000 and "shared data set" in failed[0][1]
    log = {e["seed"]: e for e in _log(out)}
    assert log[21]["status"] == "done" and log[1000]["status"] == "failed" and log[21]["executor"] == executor
    assert "shared data set" in log[1000]["error"]
    if executor == "submitit-local":
        assert list((out / "submitit").iterdir()), "submitit's job folders"


def test_a_case_killed_mid_sweep_runs_again_on_resume(tmp_path: Path) -> None:
    out, work = tmp_path / "out", tmp_path / "work"
    cmd = [sys.executable, "-m", "wind_server.cfd", "generate", "--out", str(out), "--seeds", "22:23", "--n", "32",
           "--steps-scale", "0.2", "--work-dir", str(work)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and not list(work.glob("case_0000022.*/constant/polyMesh/points*")):
        time.sleep(0.2)                      # the case is meshed: OpenFOAM is at work on it
    assert p.poll() is None, "the case finished before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)        # the generator and its OpenFOAM tool, mid-case
    p.wait(timeout=10)
    assert not (out / "case_0000022.npz").exists() and not list(out.glob(".*tmp*"))
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["generated_now"] == 1 and (out / "case_0000022.npz").is_file()
    assert [e["status"] for e in _log(out)] == ["done"]
