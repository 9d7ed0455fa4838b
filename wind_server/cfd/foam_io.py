"""Reading OpenFOAM ASCII output: internal fields, time directories and solver-log residuals."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

_NONUNIFORM = re.compile(r"internalField\s+nonuniform\s+List<(scalar|vector)>\s*(\d+)\s*\(")
_UNIFORM = re.compile(r"internalField\s+uniform\s+(\([^)]*\)|[-+0-9.eE]+)\s*;")


def read_internal_field(path: str | Path, n_cells: int | None = None) -> np.ndarray:
    """Internal field of an ASCII volScalarField / volVectorField file.

    Returns (ncells,) for scalars or (ncells, 3) for vectors, float64. A ``uniform`` field needs ``n_cells``.
    """
    p = Path(path)
    text = p.read_text()
    m = _NONUNIFORM.search(text)
    if m is None:
        u = _UNIFORM.search(text)
        if u is None:
            raise RuntimeError(f"{p}: no ASCII internalField found (is writeFormat ascii?)")
        if n_cells is None:
            raise RuntimeError(f"{p}: uniform internalField; pass n_cells to expand it")
        vals = np.array(u.group(1).strip("()").split(), dtype=np.float64)
        return np.tile(vals, (n_cells, 1)) if vals.size > 1 else np.full(n_cells, vals[0])
    kind, count = m.group(1), int(m.group(2))
    start = m.end()
    end = text.find("\n)\n", start)
    if end < 0:  # short lists are written on one line: N(a b c)
        end = text.find(";", start) - 1
    body = text[start:end]
    if kind == "vector":
        body = body.replace("(", " ").replace(")", " ")
    vals = np.array(body.split(), dtype=np.float64)
    width = 3 if kind == "vector" else 1
    if vals.size != count * width:
        raise RuntimeError(f"{p}: internalField has {vals.size} numbers, expected {count} x {width}")
    return vals.reshape(count, 3) if width == 3 else vals


def time_dirs(case: str | Path) -> list[tuple[float, Path]]:
    """Numeric time directories of a case, sorted by time (0 included)."""
    out = []
    for d in Path(case).iterdir():
        if d.is_dir():
            try:
                out.append((float(d.name), d))
            except ValueError:
                continue
    return sorted(out)


def latest_time(case: str | Path) -> tuple[float, Path]:
    dirs = time_dirs(case)
    if not dirs:
        raise RuntimeError(f"{case}: no time directories")
    return dirs[-1]


_RESID = re.compile(r"Solving for (\w+), Initial residual = ([-+0-9.eE]+)")


def final_residuals(log_text: str) -> dict[str, float]:
    """Initial residual of the last solve of each field in a solver log (``Ux``, ``Uy``, ``p``, ``k``, ...)."""
    out: dict[str, float] = {}
    for name, val in _RESID.findall(log_text):
        out[name] = float(val)
    return out


def count_time_steps(log_text: str) -> int:
    """Number of time steps (``Time = `` lines) in a transient solver log."""
    return len(re.findall(r"^Time = ", log_text, flags=re.MULTILINE))
