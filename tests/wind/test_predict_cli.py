"""The batch CLI `python -m wind_server.predict IN_DIR OUT_DIR --checkpoint PATH` (docs/DESIGN.md)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from protocol.layout import WindCondition, random_layout

ROOT = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wind_server.predict", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def test_predict_two_layouts(tmp_path: Path, tiny_checkpoint: Path) -> None:
    inp, out = tmp_path / "in", tmp_path / "out"
    inp.mkdir()
    for i, (seed, angle) in enumerate([(1, 30.0), (2, 200.0)]):
        d = random_layout(seed).to_json_dict(WindCondition(angle, 9.0))
        (inp / f"case{i}.json").write_text(json.dumps(d))
    r = _run(str(inp), str(out), "--checkpoint", str(tiny_checkpoint))
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last["cases"] == 2 and last["ms_per_case"] > 0
    for i in range(2):
        with np.load(out / f"case{i}.npz") as z:
            assert z["Ux"].shape == (128, 128) and z["Ux"].dtype == np.float32 and z["Uy"].dtype == np.float32
            assert float(z["dx_m"]) == 914.4 / 128


def test_predict_bad_input_exits_nonzero(tmp_path: Path, tiny_checkpoint: Path) -> None:
    inp = tmp_path / "in"
    inp.mkdir()
    d = random_layout(1).to_json_dict(WindCondition(30.0, 9.0))
    d["buildings"][3] = [500.0, 10.0, 400.0, 20.0]          # xmin >= xmax
    (inp / "bad.json").write_text(json.dumps(d))
    r = _run(str(inp), str(tmp_path / "out"), "--checkpoint", str(tiny_checkpoint))
    assert r.returncode != 0
    assert "buildings[3]" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    nowind = random_layout(1).to_json_dict()
    (inp / "bad.json").write_text(json.dumps(nowind))
    r = _run(str(inp), str(tmp_path / "out"), "--checkpoint", str(tiny_checkpoint))
    assert r.returncode != 0 and "wind" in r.stderr
    r = _run(str(tmp_path / "missing"), str(tmp_path / "out"), "--checkpoint", str(tiny_checkpoint))
    assert r.returncode != 0 and "IN_DIR" in r.stderr
