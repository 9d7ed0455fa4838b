"""Every flag of the training, wind-server and CFD command lines, given a bad value of its kind, fails the same way:
exit status 2, at most 2 lines on stderr, no traceback, the flag named; the training check needs no torch.

The walk is generated from each parser's actions: a value parsed against bounds (``protocol.bounds.FlagParser``)
gets values outside them, a choice gets a value outside the choices, and every other flag must have its bad
values listed in ``EXTRA`` (a path: missing, of the wrong kind), so a new flag cannot escape the walk.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from protocol.bounds import FlagParser

REPO = Path(__file__).resolve().parents[2]
LAYOUT = str(REPO / "tests/fixtures/layout_seed1000_ft.json")
NO_VALUE = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse.BooleanOptionalAction,
            argparse._HelpAction, argparse._SubParsersAction)


def bounds_values(p: FlagParser) -> list[str]:
    """Values a FlagParser must refuse: not of its type, below / above its range, a wrong count."""
    k, b = p.kind, p.bounds
    out: list[str] = []
    if b.choices is not None:
        return ["bogus-choice"]
    if b.check is not None:
        return ["nonsense", "tcp/127.0.0.1:0", "tcp/127.0.0.1:70000"]
    if k.base in ("int", "float"):
        out.append("x,1" if k.tuple else "abc")
        step = 1 if k.base == "int" else 0.5
        edges = [b.ge - step if b.ge is not None else None, b.gt, b.le + step if b.le is not None else None, b.lt]
        for v in edges:
            if v is not None:
                text = str(int(v)) if k.base == "int" else str(v)
                out.append(",".join([text] * (max(b.lengths or (k.size or 1,)) or 1)) if k.tuple else text)
        if k.base == "float" and not k.tuple:
            out.append("nan")
        if k.tuple:
            ok = str(b.ge if b.ge is not None else (b.gt or 0) + 1)
            lengths = b.lengths or ((k.size,) if k.size else ())
            if lengths:
                out.append(",".join([ok] * (max(lengths) + 1)))
    return out


def walk(parser: argparse.ArgumentParser, extra: dict[str, list[str]]) -> list[tuple[str, str]]:
    """(flag, bad value) for every action of ``parser``; fails on a flag with no rule."""
    cases: list[tuple[str, str]] = []
    for a in parser._actions:
        if isinstance(a, NO_VALUE):
            continue
        flag = a.option_strings[0] if a.option_strings else a.dest
        values = list(extra.get(flag, []))
        if isinstance(a.type, FlagParser):
            values += bounds_values(a.type)
        elif a.choices is not None:
            values += ["99" if a.type is int else "bogus-choice"] + (["abc"] if a.type is int else [])
        assert values, f"{parser.prog} {flag}: no bad values; give it a bounded type or list them in EXTRA"
        cases += [(flag, v) for v in values]
    return cases


def _files(tmp: Path) -> dict[str, str]:
    (tmp / "notes.txt").write_text("not what was asked for")
    (tmp / "empty.pt").write_bytes(b"")
    (tmp / "adir").mkdir()
    (tmp / "bad.json").write_text('{"buildings": [[10, 10, 5, 20]]}')
    with zipfile.ZipFile(tmp / "foreign.pt", "w") as z:
        z.writestr("foreign/data.pkl", b"not a pickle")
    np.savez(tmp / "case.npz", Ux=np.zeros((4, 4)), Uy=np.zeros((4, 4)))
    return {k: str(tmp / v) for k, v in {"missing": "missing.x", "text": "notes.txt", "empty": "empty.pt",
                                         "dir": "adir", "bad_json": "bad.json", "foreign": "foreign.pt",
                                         "npz": "case.npz", "under_file": "notes.txt/run"}.items()}


def _gpu_here() -> bool:
    import torch

    return bool(torch.cuda.is_available())


def _check(flag: str, value: str, rc: int, err: str) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, (flag, value, rc, err)
    assert 1 <= len(lines) <= 2 and "Traceback" not in err, (flag, value, err)
    assert flag in lines[0] and lines[0].startswith("error: "), (flag, value, err)


def _run_in_process(main: Callable[[list[str]], int], argv: list[str], capsys: Any) -> tuple[int, str]:
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as e:                 # a CLI must return its status, but count an exit as one too
        rc = int(e.code) if isinstance(e.code, int) else 1
    return rc, capsys.readouterr().err


# ---- trainer.main ----------------------------------------------------------------------------------------------

def test_every_training_flag_refuses_a_bad_value(tmp_path: Path, capsys) -> None:
    from trainer.main import PROG, main
    from trainer.train_cli import build_parser

    f = _files(tmp_path)
    extra = {"--resume-from": [f["missing"], f["dir"], f["text"], f["empty"], f["foreign"], f["npz"]],
             "--run-dir": [f["text"], f["under_file"]],
             "--layout": [f["missing"], f["dir"], f["text"], f["bad_json"], f["npz"]],
             "--cfd-pool": [f["missing"], f["dir"], f["text"], f["npz"], LAYOUT],
             "--num-envs": ["6"],              # 6 envs do not split into the 4 PPO mini-batches (a config rule)
             "--forecast-error": ["10", "x,1", "200,5", "5,100", "10,15"]}   # the last: no forecast is read
    cases = walk(build_parser(PROG), extra)
    assert len(cases) > 60
    for flag, value in cases:
        argv = ["--check-args", "--run-dir", str(tmp_path / "run"), flag, value]
        rc, err = _run_in_process(main, argv, capsys)
        _check(flag, value, rc, err)
    # flags without a value that are wrong together, and a resume of a run that has no checkpoint
    for argv, flag in ((["--resume"], "--resume"), (["--cfd-pool-fraction", "0.5"], "--cfd-pool-fraction"),
                       (["--cfd-pool", f["npz"], "--layout", LAYOUT], "--cfd-pool")):
        rc, err = _run_in_process(main, ["--check-args", "--run-dir", str(tmp_path / "run"), *argv], capsys)
        _check(flag, " ".join(argv), rc, err)
    assert main(["--check-args", "--quick", "--run-dir", str(tmp_path / "run"), "--layout", LAYOUT]) == 0


def test_a_resumed_checkpoint_with_a_bad_config_is_refused_naming_it(tmp_path: Path, capsys) -> None:
    """The same bounds hold for a config read from a checkpoint (torch-free reader) as for the flags."""
    import pickle

    from trainer.config import TrainConfig
    from trainer.main import main

    bad = TrainConfig().to_json_dict()
    bad["ppo"]["num_learning_epochs"] = 0
    ck = tmp_path / "old.pt"
    with zipfile.ZipFile(ck, "w") as z:
        z.writestr("old/data.pkl", pickle.dumps({"iter": 5, "infos": {"train_config": bad, "curriculum": {}}},
                                                protocol=2))
    rc, err = _run_in_process(main, ["--check-args", "--resume-from", str(ck), "--run-dir", str(tmp_path / "r")],
                              capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"--resume-from {ck}: its train_config: PPOConfig.num_learning_epochs = 0: expected an integer >= 1" in err
    bad["ppo"]["num_learning_epochs"] = 2
    with zipfile.ZipFile(ck, "w") as z:
        z.writestr("old/data.pkl", pickle.dumps({"iter": 5, "infos": {"train_config": bad, "curriculum": {}}},
                                                protocol=2))
    assert main(["--check-args", "--resume-from", str(ck), "--run-dir", str(tmp_path / "r")]) == 0


# ---- python -m wind_server serve|health ------------------------------------------------------------------------

def test_every_wind_server_flag_refuses_a_bad_value(tmp_path: Path, capsys, monkeypatch) -> None:
    import wind_server.__main__ as ws

    def never(args: argparse.Namespace) -> int:
        raise AssertionError(f"a bad value was accepted: {args}")
    monkeypatch.setattr(ws, "_serve", never)
    monkeypatch.setattr(ws, "_health", never)
    f = _files(tmp_path)
    zenoh = {"--zenoh-listen": ["nonsense", "tcp/127.0.0.1:0", "udp/host", "foo/x:1"],
             "--zenoh-connect": ["nonsense", "tcp/127.0.0.1:70000"]}
    subs = next(a for a in ws.build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    n = 0
    devices = ["gpu", "cuda:x", "cuda:-1"] + ([] if _gpu_here() else ["cuda"])
    for cmd, extra in (("serve", {"--checkpoint": [f["missing"], f["dir"], f["text"]], "--replica-id": ["a/b"],
                                  "--device": devices, **zenoh}), ("health", zenoh)):
        for flag, value in walk(subs[cmd], extra):
            rc, err = _run_in_process(ws.main, [cmd, flag, value], capsys)
            _check(flag, value, rc, err)
            n += 1
    assert n > 25
    rc, err = _run_in_process(ws.main, ["serve", "--bogus"], capsys)
    _check("--bogus", "", rc, err)
    assert "--help" in err


# ---- python -m wind_server.cfd generate|reproduce|layout ------------------------------------------------------

def test_every_cfd_flag_refuses_a_bad_value(tmp_path: Path, capsys, monkeypatch) -> None:
    import wind_server.cfd.__main__ as cfd

    def never() -> None:
        raise AssertionError("a bad value was accepted")
    monkeypatch.setattr(cfd, "check_openfoam", never)
    f = _files(tmp_path)
    out = str(tmp_path / "out")
    dirs = {"--work-dir": [f["text"]], "--out": [f["text"]]}
    base = {"generate": ["--out", out, "--seeds", "2000:2001"], "reproduce": [f["npz"]], "layout": [LAYOUT, "--out", out]}
    extra = {"generate": {**dirs, "--seeds": ["a", "5:3", "1:x"], "--tag": [""], "--slurm-partition": ["a b", "p;q"],
                          "--submitit-dir": [f["text"]]},
             "reproduce": {"--work-dir": [f["text"]], "cases": [f["missing"], f["text"], f["dir"]],
                           "--results": [f["dir"]], "--save-dir": [f["text"]]},
             "layout": {**dirs, "layout": [f["missing"], f["text"], f["bad_json"], f["dir"]], "--cases": [","],
                        "--tag": [""]}}
    subs = next(a for a in cfd.build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    n = 0
    for cmd, ex in extra.items():
        for flag, value in walk(subs[cmd], ex):
            if flag.startswith("--"):
                argv = [cmd, *base[cmd], flag, value]
            else:                                   # the positional replaces the base one
                argv = [cmd, value, *base[cmd][1:]]
            rc, err = _run_in_process(cfd.main, argv, capsys)
            _check(flag, value, rc, err)
            n += 1
    assert n > 40


# ---- as processes: the time it takes, and no torch before the check has passed -------------------------------

def _timed(cmd: list[str]) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    return res, time.monotonic() - t0


@pytest.mark.parametrize("argv", [["--num-envs", "0"], ["--layout", "/nonexistent.json"], ["--iterations", "abc"],
                                  ["--wind-endpoint", "nonsense"]])
def test_a_bad_training_flag_fails_within_2_s_as_a_process(argv: list[str], tmp_path: Path) -> None:
    res, wall = _timed([sys.executable, "-m", "trainer.main", "--quick", "--no-start-server", "--iterations", "1",
                        "--run-dir", str(tmp_path / "run"), *argv])
    _check(argv[0], argv[1], res.returncode, res.stderr)
    assert wall < 2.0, wall
    assert not (tmp_path / "run").exists()      # nothing was written


def test_the_check_imports_no_torch() -> None:
    code = ("import sys, json; from trainer.main import main; bad = main(['--num-envs', '-3', '--check-args']); "
            "good = main(['--quick', '--check-args', '--run-dir', '/tmp/windsar-never-made/run']); "
            "print(json.dumps([bad, good, 'torch' in sys.modules]))")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert json.loads(res.stdout.strip().splitlines()[-1]) == [2, 0, False], res.stderr


def test_up_sh_checks_the_trainer_flags_before_it_starts_the_wind_server(tmp_path: Path) -> None:
    env = {"PATH": "/usr/bin:/bin", "WINDSAR_PYTHON": sys.executable, "WIND_MODEL": "analytic",
           "WINDSAR_STATE_DIR": str(tmp_path / "state"), "WINDSAR_LOG_DIR": str(tmp_path / "logs"),
           "ZENOH_ENDPOINT": "tcp/127.0.0.1:1"}
    t0 = time.monotonic()
    res = subprocess.run(["bash", "scripts/up.sh", "--quick", "--num-envs", "-3"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    wall = time.monotonic() - t0
    _check("--num-envs", "-3", res.returncode, res.stderr)
    assert wall < 3.0, wall
    assert not (tmp_path / "logs" / "wind_server.log").exists()     # the server never started
