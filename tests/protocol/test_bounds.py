"""Bounds declared on config fields: one checker for types and ranges, the flag parsers made of them, the zenoh
endpoint check and the one-line argparse errors."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import pytest

from protocol.bounds import BoundError, check_fields, flag_parser, number, setting
from protocol.cli import OneLineParser
from protocol.config import endpoint_problem


@dataclass(frozen=True)
class Demo:
    n: int = setting(4, ge=1)
    rate: float = setting(0.5, gt=0, le=1)
    mode: str = setting("a", choices=("a", "b"))
    sched: tuple[int, ...] = setting((), ge=1, lengths=(0, 3))
    pair: tuple[float, float] = (1.0, 2.0)
    limit: float | None = setting(None, gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


@pytest.mark.parametrize("kw, expected", [
    ({"n": 0}, "Demo.n = 0: expected an integer >= 1"),
    ({"n": 2.0}, "Demo.n = 2.0: expected an integer >= 1"),
    ({"n": True}, "expected an integer >= 1"),
    ({"rate": 0.0}, "Demo.rate = 0.0: expected a number in (0, 1]"),
    ({"rate": float("nan")}, "expected a number in (0, 1]"),
    ({"mode": "c"}, "expected one of 'a', 'b'"),
    ({"sched": (1, 2)}, "expected 0 or 3 integers >= 1"),
    ({"sched": (1, 0, 2)}, "expected 0 or 3 integers >= 1"),
    ({"pair": (1.0,)}, "expected 2 numbers"),
    ({"limit": -1.0}, "expected none or a number > 0"),
])
def test_a_value_out_of_its_bounds_or_type_is_named(kw: dict, expected: str) -> None:
    with pytest.raises(BoundError, match="^" + "Demo." + next(iter(kw))) as e:
        Demo(**kw)
    assert expected in str(e.value) and e.value.owner == "Demo" and e.value.name == next(iter(kw))


def test_values_inside_pass() -> None:
    assert Demo(n=1, rate=1.0, mode="b", sched=(1, 2, 3), pair=(0, 5), limit=3).sched == (1, 2, 3)


def test_flag_parsers_carry_the_field_bounds(capsys) -> None:
    ap = OneLineParser(prog="demo")
    ap.add_argument("--n", type=flag_parser(Demo, "n"))
    ap.add_argument("--sched", type=flag_parser(Demo, "sched", lengths=(3,)))
    ap.add_argument("--t", type=number("float", ge=0))
    assert ap.parse_args(["--n", "3", "--sched", "1,2,3", "--t", "0"]) == argparse.Namespace(n=3, sched=(1, 2, 3), t=0.0)
    for argv, line in ((["--n", "0"], "error: --n: expected an integer >= 1, got '0'; see demo --help"),
                       (["--sched", "1,2"], "error: --sched: expected 3 comma-separated integers >= 1, got '1,2'"),
                       (["--t", "x"], "error: --t: expected a number >= 0, got 'x'"),
                       (["--bogus"], "error: unrecognized arguments: --bogus; see demo --help")):
        with pytest.raises(SystemExit) as e:
            ap.parse_args(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.startswith(line) and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("ep, ok", [("tcp/127.0.0.1:7447", True), ("udp/[::1]:7447", True), ("tls/host.lan:443", True),
                                    ("unixsock-stream//tmp/w.sock", True), ("tcp/h:7447#iface=lo", True),
                                    ("nonsense", False), ("tcp/127.0.0.1", False), ("tcp/h:0", False),
                                    ("tcp/h:65536", False), ("tcp/:7447", False), ("http/h:80", False)])
def test_zenoh_endpoints(ep: str, ok: bool) -> None:
    assert (endpoint_problem(ep) is None) == ok
