"""Malformed wind-field files and layouts fail with one named line (issue: files), in the reader every tool uses
(``WindField.from_npz``, ``load_layout_file``) and at the command line (``trainer.evaluate``, ``trainer.train``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from protocol.layout import LayoutError, load_layout_file
from protocol.schemas import FieldFileError, WindField

N = 16
ZERO = np.zeros((N, N), np.float32)
FIELDS = {
    "nan": (dict(Ux=np.full((N, N), np.nan, np.float32), Uy=ZERO), "NaN or infinite"),
    "inf": (dict(Ux=ZERO, Uy=np.full((N, N), np.inf, np.float32)), "NaN or infinite"),
    "huge": (dict(Ux=np.full((N, N), 1e30, np.float32), Uy=ZERO), "wrong units"),
    "one_cell": (dict(Ux=np.zeros((1, 1), np.float32), Uy=np.zeros((1, 1), np.float32)), "too coarse"),
    "negative_dx": (dict(Ux=ZERO, Uy=ZERO, dx_m=np.float64(-5.0)), "dx_m must be a positive"),
    "tiny_district": (dict(Ux=ZERO, Uy=ZERO, dx_m=np.float64(0.1)), "outside the sensible district range"),
    "ragged": (dict(Ux=ZERO, Uy=np.zeros((N, N + 1), np.float32)), "same N x N grid"),
}


@pytest.fixture()
def bad_field(tmp_path: Path, request) -> tuple[Path, str]:
    arrays, why = FIELDS[request.param]
    path = tmp_path / f"{request.param}.npz"
    np.savez(path, **arrays)
    return path, why


@pytest.mark.parametrize("bad_field", sorted(FIELDS), indirect=True)
def test_field_reader_names_the_file_and_the_fault(bad_field: tuple[Path, str]) -> None:
    path, why = bad_field
    with pytest.raises(FieldFileError, match=why) as e:
        WindField.from_npz(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("bad_field", sorted(FIELDS), indirect=True)
def test_evaluate_rejects_the_field_in_one_line(bad_field: tuple[Path, str], capsys) -> None:
    from trainer.evaluate import main

    path, why = bad_field
    assert main(["--wind-field", str(path), "--episodes", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"error: --wind-field {path}") and why in err


@pytest.mark.parametrize("size, ok", [(5.0, False), (1e300, False), (49.0, False), (50.0, True), (914.4, True),
                                      (20_000.0, True), (20_001.0, False)])
def test_district_sizes_outside_the_sensible_range_are_refused(tmp_path: Path, size: float, ok: bool) -> None:
    path = tmp_path / "city.json"
    path.write_text(json.dumps({"units": "m", "district_size": size, "buildings": [[1, 1, 2, 2]]}))
    if ok:
        assert load_layout_file(path)[0].district_size_m == size
    else:
        with pytest.raises(LayoutError, match="district_size"):
            load_layout_file(path)


def test_train_rejects_a_5_m_district_in_one_line(tmp_path: Path, capsys) -> None:
    from trainer.train import main

    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({"units": "m", "district_size": 5.0, "buildings": [[1, 1, 2, 2]]}))
    # one line "error: ..." on stderr, exit status 2, before anything starts
    assert main(["--layout", str(path), "--run-dir", str(tmp_path / "run"), "--iterations", "1"]) == 2
    msg = capsys.readouterr().err.strip()
    assert "\n" not in msg and msg.startswith("error: --layout") and str(path) in msg and "sensible range" in msg
