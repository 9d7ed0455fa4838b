"""Bounds of config fields, declared on the fields and checked by one function, and the flag parsers made of them.

    @dataclass(frozen=True)
    class RunConfig:
        num_envs: int = field(default=64, metadata=bounded(ge=1, help="envs simulated in parallel"))
        lr: float = field(default=1e-3, metadata=bounded(gt=0))
        speeds_ms: tuple[float, ...] = field(default=(3.0,), metadata=bounded(ge=0, lengths=(1, 2)))

        def __post_init__(self) -> None:
            check_fields(self)        # raises BoundError("RunConfig.num_envs = -3: expected an integer >= 1")

``check_fields`` also checks the types of ``int`` / ``float`` / ``bool`` fields (and tuples of them; NaN is no
number) whether or not they carry bounds, so a config built from a flag, a JSON file or a resumed checkpoint is
checked alike. ``flag_parser(cls, name)`` is the matching ``argparse`` ``type=``: a bad value becomes one argparse
error naming the flag, the value and what is expected. Imports only the standard library.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import numbers
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

BOUNDS_KEY = "bounds"


@dataclass(frozen=True)
class Bounds:
    """What a field's value (each item, for a tuple) may be. ``lengths``: the tuple lengths allowed.
    ``check(value) -> None | str``: an extra test, returning ``expect`` (or its own text) when the value fails."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None
    lengths: tuple[int, ...] | None = None
    nonempty: bool = False
    check: Callable[[Any], str | None] | None = None
    expect: str = ""

    def range_text(self) -> str:
        lo = (f"[{_num(self.ge)}" if self.ge is not None else f"({_num(self.gt)}" if self.gt is not None else None)
        hi = (f"{_num(self.le)}]" if self.le is not None else f"{_num(self.lt)})" if self.lt is not None else None)
        if lo and hi:
            return f"in {lo}, {hi}"
        if lo:
            return (">= " if lo[0] == "[" else "> ") + lo[1:]
        if hi:
            return ("<= " if hi[-1] == "]" else "< ") + hi[:-1]
        return ""

    def in_range(self, x: float) -> bool:
        return ((self.ge is None or x >= self.ge) and (self.gt is None or x > self.gt)
                and (self.le is None or x <= self.le) and (self.lt is None or x < self.lt))


NO_BOUNDS = Bounds()


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _counts(lengths: tuple[int, ...]) -> str:
    ns = sorted(set(lengths))
    if len(ns) > 2 and ns == list(range(ns[0], ns[-1] + 1)):
        return f"{ns[0]} to {ns[-1]}"
    return " or ".join(str(n) for n in ns)


def bounded(help: str = "", **kw: Any) -> dict[str, Any]:
    """Field metadata: ``field(default=..., metadata=bounded(ge=1, help="..."))``."""
    if "choices" in kw and kw["choices"] is not None:
        kw["choices"] = tuple(kw["choices"])
    return {BOUNDS_KEY: Bounds(**kw), "help": help}


class BoundError(ValueError):
    """A field's value is out of its bounds or of the wrong type: ``owner.name = value: expected ...``."""

    def __init__(self, owner: str, name: str, value: Any, expected: str) -> None:
        self.owner, self.name, self.value, self.expected = owner, name, value, expected
        super().__init__(f"{owner}.{name} = {value!r}: expected {expected}")


@dataclass(frozen=True)
class Kind:
    """A field type as the checker sees it: ``base`` int | float | bool | str | other, ``tuple`` (of ``base``
    items), ``optional`` (``X | None``)."""

    base: str
    tuple: bool = False
    optional: bool = False
    size: int | None = None      # fixed tuple length (tuple[float, float]); None: any (tuple[float, ...])


def kind_of(tp: Any) -> Kind:
    optional = False
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) != 1:
            return Kind("other")
        tp, optional = args[0], True
    names = {int: "int", float: "float", bool: "bool", str: "str"}
    if tp in names:
        return Kind(names[tp], optional=optional)
    if typing.get_origin(tp) is tuple:
        items = typing.get_args(tp)
        variadic = len(items) == 2 and items[1] is Ellipsis
        if items and len(set(items[:1] if variadic else items)) == 1 and items[0] in names:
            return Kind(names[items[0]], tuple=True, optional=optional, size=None if variadic else len(items))
    return Kind("other", optional=optional)


@functools.lru_cache(maxsize=None)
def field_kinds(cls: type) -> dict[str, tuple[Kind, Bounds]]:
    hints = typing.get_type_hints(cls)
    return {f.name: (kind_of(hints[f.name]), f.metadata.get(BOUNDS_KEY, NO_BOUNDS)) for f in dataclasses.fields(cls)}


_NOUN = {"int": ("an integer", "integers"), "float": ("a number", "numbers"), "bool": ("true or false", "booleans"),
         "str": ("a string", "strings")}


def expected_text(kind: Kind, b: Bounds, cli: bool = False) -> str:
    """'an integer >= 1', 'one of 'a', 'b'', '3 numbers in [0, 1]' ('3 comma-separated numbers ...' for a flag,
    ``cli``), 'none or ...'."""
    if b.expect:
        text = b.expect
    elif b.choices is not None:
        text = "one of " + ", ".join(repr(c) for c in b.choices)
    else:
        one, many = _NOUN.get(kind.base, ("a value", "values"))
        rng = b.range_text()
        if kind.tuple:
            lengths = b.lengths or ((kind.size,) if kind.size else None)
            count = _counts(lengths) if lengths else "any number of"
            text = f"{count} {'comma-separated ' if cli else ''}{many}" + (f" {rng}" if rng else "")
        else:
            text = one + (f" {rng}" if rng else "") + (" (not empty)" if b.nonempty else "")
    return f"none or {text}" if kind.optional else text


def _scalar_ok(base: str, b: Bounds, v: Any) -> bool:
    if base == "bool":
        return isinstance(v, bool)
    if base == "int":
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            return False
    elif base == "float":
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(float(v)):
            return False
    elif base == "str":
        if not isinstance(v, str) or (b.nonempty and not v.strip()):
            return False
    if b.choices is not None and v not in b.choices:
        return False
    return not (base in ("int", "float") and not b.in_range(float(v)))


def value_problem(kind: Kind, b: Bounds, value: Any, cli: bool = False) -> str | None:
    """None when ``value`` fits, else what was expected."""
    if value is None and kind.optional:
        return None
    if kind.base == "other" and not kind.tuple:
        ok = True
    elif kind.tuple:
        ok = isinstance(value, (tuple, list)) and all(_scalar_ok(kind.base, b, v) for v in value)
        lengths = b.lengths or ((kind.size,) if kind.size else None)
        ok = ok and (lengths is None or len(value) in lengths)
    else:
        ok = _scalar_ok(kind.base, b, value)
    if ok and b.check is not None:
        msg = b.check(value)
        if msg:
            return msg
    return None if ok else expected_text(kind, b, cli)


def check_fields(obj: Any) -> None:
    """Raise :class:`BoundError` for the first field of dataclass instance ``obj`` that breaks its bounds or type."""
    cls: Any = type(obj)
    for name, (kind, b) in field_kinds(cls).items():
        problem = value_problem(kind, b, getattr(obj, name))
        if problem is not None:
            raise BoundError(cls.__name__, name, getattr(obj, name), problem)


def parse_text(kind: Kind, text: str) -> Any:
    """The value of a flag's text for a field of this kind (raises ValueError)."""
    if kind.optional and text.strip().lower() == "none":
        return None
    conv: Callable[[str], Any] = {"int": int, "float": float, "str": str}.get(kind.base, str)
    if kind.base == "bool":
        low = text.strip().lower()
        if low not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
            raise ValueError(text)
        return low in ("true", "1", "yes", "on")
    if kind.tuple:
        return tuple(conv(v) for v in text.split(",") if v.strip())
    return conv(text)


def flag_parser(cls: type, name: str, none: bool = False, **override: Any) -> FlagParser:
    """``argparse`` ``type=`` for field ``name`` of dataclass ``cls``: parses the text and checks the field's
    bounds (``override``: replaced bounds attributes, e.g. ``lengths=(3,)`` for a flag that needs all three).
    ``none``: an ``X | None`` field also takes the text ``none`` (else a flag left out is what means None)."""
    kind, b = field_kinds(cls)[name]
    if not none:
        kind = dataclasses.replace(kind, optional=False)
    if override:
        b = dataclasses.replace(b, **override)
    return text_parser(kind, b)


class FlagParser:
    """``argparse`` ``type=`` for a value of ``kind`` within ``bounds``; a bad value raises ``ArgumentTypeError``
    'expected <what>, got <text>' (argparse adds the flag). ``kind`` and ``bounds`` stay readable, e.g. for a test
    that makes a bad value for every flag."""

    def __init__(self, kind: Kind, bounds: Bounds = NO_BOUNDS) -> None:
        self.kind, self.bounds = kind, bounds
        self.__name__ = kind.base

    def __call__(self, text: str) -> Any:
        try:
            value = parse_text(self.kind, text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected_text(self.kind, self.bounds, True)}, got {text!r}"
                                             ) from None
        problem = value_problem(self.kind, self.bounds, value, cli=True)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"expected {problem}, got {text!r}")
        return value


def text_parser(kind: Kind, b: Bounds = NO_BOUNDS) -> FlagParser:
    return FlagParser(kind, b)


def number(base: str = "int", **kw: Any) -> FlagParser:
    """``argparse`` ``type=`` for a plain number flag: ``type=number("int", ge=1)``, ``number("float", gt=0)``."""
    return text_parser(Kind(base), Bounds(**kw))


def setting(default: Any, help: str = "", **bounds: Any) -> Any:
    """A dataclass field with a default, a help text and bounds: ``num_envs: int = setting(64, ge=1)``."""
    return dataclasses.field(default=default, metadata=bounded(help, **bounds))
