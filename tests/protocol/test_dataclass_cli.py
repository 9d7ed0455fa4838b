"""Flags derived from a config dataclass: types, defaults, bools, tuples, optionals, choices, bad input."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest

from protocol.dataclass_cli import add_dataclass_args, dataclass_from_args


@dataclass(frozen=True)
class Demo:
    epochs: int = 3
    lr: float = 1e-3
    loss: str = "rel_l2"
    shield: bool = True
    speeds_ms: tuple[float, ...] = (3.0, 10.5)
    height_range_m: tuple[float, float] = (61.0, 122.0)
    limit_s: float | None = None
    note: str = field(default="", metadata={"help": "free text"})


def _parse(argv: list[str], **kw) -> Demo:
    ap = argparse.ArgumentParser()
    names = add_dataclass_args(ap, Demo, **kw)
    return dataclass_from_args(Demo, ap.parse_args(argv), names)


def test_defaults_round_trip() -> None:
    assert _parse([]) == Demo()


def test_every_kind_of_field_parses() -> None:
    got = _parse(["--epochs", "7", "--lr", "0.5", "--no-shield", "--speeds-ms", "1,2,3", "--height-range-m",
                  "50,60", "--limit-s", "12.5", "--loss", "mse", "--note", "hi"], choices={"loss": ("rel_l2", "mse")})
    assert got == Demo(7, 0.5, "mse", False, (1.0, 2.0, 3.0), (50.0, 60.0), 12.5, "hi")
    assert _parse(["--limit-s", "none"]).limit_s is None


@pytest.mark.parametrize("argv", [["--epochs", "x"], ["--height-range-m", "1,2,3"], ["--loss", "l1"]])
def test_bad_values_are_argparse_errors(argv: list[str]) -> None:
    with pytest.raises(SystemExit):
        _parse(argv, choices={"loss": ("rel_l2", "mse")})


def test_only_and_exclude_and_unknown_fields() -> None:
    ap = argparse.ArgumentParser()
    assert add_dataclass_args(ap, Demo, only=("epochs",)) == ["epochs"]
    assert "note" not in add_dataclass_args(argparse.ArgumentParser(), Demo, exclude=("note",))
    with pytest.raises(TypeError, match="no field"):
        add_dataclass_args(argparse.ArgumentParser(), Demo, only=("nope",))
