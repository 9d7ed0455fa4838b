"""The package graph runs one way: protocol at the bottom; wind_server and sim_server beside each other on top of
it; trainer above sim_server and protocol; benchmarks on top. Read from every module's import statements
(module level and inside functions alike), so a late import cannot hide a back edge."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ALLOWED = {
    "protocol": set(),
    "wind_server": {"protocol"},
    "sim_server": {"protocol"},
    "trainer": {"protocol", "sim_server"},
    "benchmarks": {"protocol", "sim_server", "wind_server", "trainer"},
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


def test_the_trainer_starts_the_wind_server_as_a_process_not_an_import() -> None:
    """trainer/ never imports wind_server (it runs `python -m wind_server serve`)."""
    text = "\n".join(p.read_text(encoding="utf-8") for p in (REPO / "trainer").rglob("*.py"))
    assert "-m\", \"wind_server\"" in text or "'wind_server'" in text or '"wind_server"' in text
