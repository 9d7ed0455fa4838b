"""Each simulator fact has one definition: the inlet speed range (``protocol.layout.INLET_SPEED_RANGE_MS``), the
wind grid's cells per side (``protocol.layout.DEFAULT_GRID_N``), the control step (``SimConfig.control_hz``) and
the outcome names (``sim_server.outcomes.Outcome``). A second definition anywhere in the packages fails here.
Read from the syntax tree, so prose (comments, docstrings) may quote the numbers."""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("protocol", "sim_server", "wind_server", "flight", "trainer", "benchmarks", "experiments", "scripts")
GRID_NAMES = re.compile(r"^(n|grid_n|wind_grid_n|n_cells|GRID_N|DEFAULT_GRID_N|--n|--grid-n)$")
GRID_ALWAYS = re.compile(r"grid", re.IGNORECASE)         # a grid-named value: any literal; a plain n: only 128


def _grid_copy(name: str, node: ast.AST | None) -> bool:
    v = _num(node)
    return bool(GRID_NAMES.match(name)) and v is not None and (bool(GRID_ALWAYS.search(name)) or v == 128)
OUTCOME_HOMES = {"sim_server/outcomes.py", "sim_server/core.py"}   # the enum; the step's own flags behind it


def _modules() -> list[tuple[str, ast.Module]]:
    out = []
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            out.append((path.relative_to(REPO).as_posix(), ast.parse(path.read_text(encoding="utf-8"))))
    return out


def _num(node: ast.AST | None) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    return None


def test_the_inlet_speed_range_is_defined_once() -> None:
    hits = []
    for rel, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.Tuple) and len(node.elts) == 2 and _num(node.elts[0]) == 1.3:
                if rel != "protocol/layout.py":
                    hits.append(f"{rel}:{node.lineno}")
            if isinstance(node, ast.Call) and any(_num(a) == 1.3 for a in node.args) and \
                    any(_num(a) == 20.0 for a in node.args):
                hits.append(f"{rel}:{node.lineno}")
    assert not hits, "import INLET_SPEED_RANGE_MS (protocol.layout) instead of (1.3, 20.0):\n" + "\n".join(hits)


def test_the_grid_size_is_defined_once() -> None:
    hits = []
    for rel, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                args = node.args.args + node.args.kwonlyargs
                defaults = [None] * (len(node.args.args) - len(node.args.defaults)) + list(node.args.defaults) \
                    + list(node.args.kw_defaults)
                hits += [f"{rel}:{node.lineno} {a.arg}={_num(d):g}" for a, d in zip(args, defaults)
                         if _grid_copy(a.arg, d)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) \
                    and _grid_copy(node.target.id, node.value):
                hits.append(f"{rel}:{node.lineno} {node.target.id}")
            elif isinstance(node, ast.Assign):
                hits += [f"{rel}:{node.lineno} {t.id}" for t in node.targets
                         if isinstance(t, ast.Name) and _grid_copy(t.id, node.value)
                         and not (rel == "protocol/layout.py" and t.id == "DEFAULT_GRID_N")]
            elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):
                hits += [f"{rel}:{node.lineno} {node.args[0].value}" for k in node.keywords
                         if k.arg == "default" and _grid_copy(node.args[0].value, k.value)]
    assert not hits, "use protocol.layout.DEFAULT_GRID_N (or the config's field) for the grid size:\n" + "\n".join(hits)


def test_the_control_step_is_defined_once() -> None:
    hits = []
    for rel, tree in _modules():
        src = (REPO / rel).read_text(encoding="utf-8")
        for node in ast.walk(tree):
            if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Mult, ast.Div)):
                for const, other in ((node.left, node.right), (node.right, node.left)):
                    text = ast.get_source_segment(src, other) or ""
                    if _num(const) in (0.2, 5.0) and re.search(r"step|len\(|path", text):
                        hits.append(f"{rel}:{node.lineno} {ast.get_source_segment(src, node)}")
            if isinstance(node, ast.keyword) and node.arg in ("control_hz", "physics_hz") \
                    and _num(node.value) is not None:
                hits.append(f"{rel}:{node.value.lineno} {node.arg}=")
    assert not hits, "use SimConfig.dt_control_s / control_hz instead of a copy of the step:\n" + "\n".join(hits)


def test_the_outcome_names_are_defined_once() -> None:
    hits = []
    for rel, tree in _modules():
        if rel in OUTCOME_HOMES:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                    node.value == "out_of_bounds" or re.fullmatch(r"Metrics/(success|collision|timeout|out_of_bounds)"
                                                                  r"_rate", node.value)):
                hits.append(f"{rel}:{node.lineno} {node.value!r}")
    assert not hits, "use sim_server.outcomes (Outcome, OUTCOMES, metric_key):\n" + "\n".join(hits)


def test_one_flight_loop() -> None:
    """Only flight/loop.py flies pilots through counted episodes (reads the outcome of each finished one)."""
    hits = []
    for rel, _tree in _modules():
        src = (REPO / rel).read_text(encoding="utf-8")
        if rel == "flight/loop.py" or rel.startswith("sim_server/"):
            continue
        if "outcome_of(" in src or ("while (done_count < quota)" in src):
            hits.append(rel)
    assert not hits, "fly through flight.loop.fly_episodes (trainer.fly) instead of a loop of its own:\n" + \
        "\n".join(hits)
