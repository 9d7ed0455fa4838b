"""Command-line flags derived from a frozen config dataclass, so a CLI does not re-list its fields.

    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_dataclass_args(ap, TrainConfig, only=("epochs", "lr"), helps={"lr": "peak learning rate"})
    cfg = dataclass_from_args(TrainConfig, ap.parse_args())

Each field ``name`` becomes ``--name`` (underscores as dashes) with the field's type and default; ``bool``
fields become ``--name`` / ``--no-name``; ``tuple[float, ...]`` / ``tuple[float, float]`` take a comma list; a field
typed ``X | None`` accepts ``none``. ``choices`` and help texts may be given per field (``field(metadata={"help":
...})`` is read too). Only plain types are supported; any other field must be listed in ``exclude`` (or left out
of ``only``), and an unsupported one raises ``TypeError`` naming it.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any

_SCALARS: dict[Any, Callable[[str], Any]] = {int: int, float: float, str: str}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parser_of(tp: Any, name: str) -> tuple[Callable[[str], Any] | None, bool]:
    """(string -> value, optional) for a field type; ``None`` parser for bool."""
    optional = False
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) != 1 or len(typing.get_args(tp)) != 2:
            raise TypeError(f"add_dataclass_args: field {name!r} has an unsupported union type {tp}")
        tp, optional = args[0], True
        origin = typing.get_origin(tp)
    if tp is bool:
        return None, optional
    if tp in _SCALARS:
        base = _SCALARS[tp]
    elif origin is tuple:
        items = typing.get_args(tp)
        variadic = len(items) == 2 and items[1] is Ellipsis
        elems = set(items[:1] if variadic else items)
        if len(elems) != 1 or not elems <= {int, float, str}:
            raise TypeError(f"add_dataclass_args: field {name!r}: only tuple[T, ...] or tuple[T, T, ...] of one "
                            f"of int, float, str is supported, got {tp}")
        conv = _SCALARS[items[0]]
        size = None if variadic else len(items)

        def base(text: str, conv: Callable[[str], Any] = conv, size: int | None = size) -> tuple[Any, ...]:
            out = tuple(conv(v) for v in text.split(",") if v.strip())
            if size is not None and len(out) != size:
                raise argparse.ArgumentTypeError(f"expected {size} comma-separated values, got {text!r}")
            return out
    else:
        raise TypeError(f"add_dataclass_args: field {name!r} has an unsupported type {tp}; exclude it and add "
                        "the flag by hand")
    if not optional:
        return base, False

    def opt(text: str, base: Callable[[str], Any] = base) -> Any:
        return None if text.lower() == "none" else base(text)
    return opt, True


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type, *, only: Iterable[str] | None = None,
                       exclude: Iterable[str] = (), helps: dict[str, str] | None = None,
                       choices: dict[str, Iterable[Any]] | None = None, defaults: Any = None,
                       types: dict[str, Callable[[str], Any]] | None = None) -> list[str]:
    """Add one flag per field of dataclass ``cls`` (``only`` these / not ``exclude``); defaults from
    ``defaults`` (an instance) or the class; ``types``: a field's own argparse ``type=`` (a parser that checks
    the value, e.g. ``protocol.device.parse_device``). Returns the field names added (for
    ``dataclass_from_args``)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"add_dataclass_args: {cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = list(only) if only is not None else [n for n in fields if n not in set(exclude)]
    unknown = [n for n in names if n not in fields]
    if unknown:
        raise TypeError(f"add_dataclass_args: {cls.__name__} has no field(s) {unknown}")
    base = defaults if defaults is not None else cls()
    helps, choices = helps or {}, choices or {}
    for n in names:
        f = fields[n]
        conv, _ = _parser_of(hints[n], n)
        default = getattr(base, n)
        text = helps.get(n) or f.metadata.get("help") or f"{cls.__name__}.{n}"
        if conv is None:
            parser.add_argument(_flag(n), dest=n, action=argparse.BooleanOptionalAction, default=default, help=text)
        else:
            kw: dict[str, Any] = {"type": (types or {}).get(n, conv), "default": default, "dest": n, "help": text}
            if n in choices:
                kw["choices"] = list(choices[n])
            parser.add_argument(_flag(n), **kw)
    return names


def dataclass_from_args(cls: type, ns: argparse.Namespace, names: Iterable[str] | None = None,
                        base: Any = None, **overrides: Any) -> Any:
    """An instance of ``cls``: ``base`` (default: the class defaults) with the parsed values of ``names`` (default:
    every field present in ``ns``) and ``overrides``."""
    fields = [f.name for f in dataclasses.fields(cls)]
    picked = list(names) if names is not None else [n for n in fields if hasattr(ns, n)]
    values = {n: getattr(ns, n) for n in picked}
    values.update(overrides)
    start = base if base is not None else cls()
    return dataclasses.replace(start, **values)
