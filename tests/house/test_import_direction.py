"""The package graph runs one way: protocol at the bottom; wind_server and sim_server beside each other on top of
it; flight (scenarios, the evaluation's config, the one flight loop) on sim_server; trainer above flight, sim_server
and protocol; benchmarks above those; experiments (one-off studies) on top, and
nothing but their own tests imports experiments. Read from every module's import statements (module level and
inside functions alike), so a late import cannot hide a back edge."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ALLOWED = {
    "protocol": set(),
    "wind_server": {"protocol"},
    "sim_server": {"protocol"},
    "flight": {"protocol", "sim_server"},
    "trainer": {"protocol", "sim_server", "flight"},
    "benchmarks": {"protocol", "sim_server", "wind_server", "flight", "trainer"},
    "experiments": {"protocol", "sim_server", "wind_server", "flight", "trainer", "benchmarks"},
}


def _imported_packages(path: Path) -> set[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {(a.name.split(".")[0], node.lineno) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add((node.module.split(".")[0], node.lineno))
    return out


def test_imports_run_one_way() -> None:
    bad = []
    for pkg, allowed in ALLOWED.items():
        for path in sorted((REPO / pkg).rglob("*.py")):
            for name, line in _imported_packages(path):
                if name in ALLOWED and name != pkg and name not in allowed:
                    bad.append(f"{path.relative_to(REPO)}:{line} imports {name} ({pkg} may import {sorted(allowed)})")
    assert not bad, "\n".join(bad)


def test_nothing_but_its_own_tests_imports_experiments() -> None:
    """experiments/ is a leaf: no package module, script or test outside tests/experiments imports it."""
    skip = {".venv", ".git", "runs", "data", "results", "experiments"}
    tops = [p for p in REPO.iterdir() if p.is_dir() and p.name not in skip]
    paths = [*REPO.glob("*.py"), *(p for top in tops for p in top.rglob("*.py"))]
    bad = []
    for path in sorted(paths):
        rel = path.relative_to(REPO)
        if rel.parts[:2] == ("tests", "experiments"):
            continue
        bad += [f"{rel}:{line} imports experiments" for name, line in _imported_packages(path) if name == "experiments"]
    assert not bad, "\n".join(bad)


def test_the_trainer_starts_the_wind_server_as_a_process_not_an_import() -> None:
    """trainer/ never imports wind_server (it runs `python -m wind_server serve`)."""
    text = "\n".join(p.read_text(encoding="utf-8") for p in (REPO / "trainer").rglob("*.py"))
    assert "-m\", \"wind_server\"" in text or "'wind_server'" in text or '"wind_server"' in text


def _module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imported_modules(path: Path, known: set[str]) -> set[str]:
    """The project modules ``path`` imports (``from a.b import c`` counts a.b.c when that is a module, else a.b)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            subs = {f"{node.module}.{a.name}" for a in node.names} & known
            out |= subs or ({node.module} & known)
    return out


def test_no_module_import_cycle() -> None:
    """No two modules of the packages import each other, directly or round a longer circle (late imports
    inside functions included): a circle means the layering inside a package is not one way either."""
    paths = [p for pkg in ALLOWED for p in sorted((REPO / pkg).rglob("*.py"))]
    known = {_module_name(p) for p in paths}
    graph = {_module_name(p): _imported_modules(p, known) - {_module_name(p)} for p in paths}
    for mod in list(graph):          # a package's __init__ is not an edge back from its own modules
        graph[mod] = {m for m in graph[mod] if not mod.startswith(m + ".")}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:          # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, "modules importing each other in a circle: " + "; ".join(" <-> ".join(c) for c in cycles)
