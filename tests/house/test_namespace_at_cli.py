"""An argparse Namespace stays in the command-line modules: past them, every function takes a typed config
(``EvalConfig``, ``TrainPlan``, ...), so that a benchmark, a test or another tool calls it without building argv.

A command-line module is one named ``*_cli.py`` or ``__main__.py``, the training CLI's input checks
(``trainer/train_checks.py``), or the zenoh flags' adapter (``protocol/config.py``'s ``from_cli``); a script
module that defines ``main()`` may keep private helpers (``_setup(args)``) that take its own Namespace."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("protocol", "sim_server", "wind_server", "trainer", "flight", "benchmarks")
CLI_MODULES = {"trainer/train_checks.py"}
CLI_FUNCTIONS = {("protocol/config.py", "from_cli")}


def _takes_namespace(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    params = fn.args.posonlyargs + fn.args.args + fn.args.kwonlyargs
    return any("Namespace" in ast.unparse(a.annotation) if a.annotation is not None else a.arg == "args"
               for a in params)


def test_no_function_past_the_command_line_takes_a_namespace() -> None:
    hits = []
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            if path.name == "__main__.py" or path.name.endswith("_cli.py") or rel in CLI_MODULES:
                continue
            tree = ast.parse(path.read_text(encoding="utf-8"))
            has_main = any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)
            for node in ast.walk(tree):
                if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or not _takes_namespace(node):
                    continue
                if (rel, node.name) in CLI_FUNCTIONS or (has_main and node.name.startswith("_")):
                    continue
                hits.append(f"{rel}:{node.lineno} {node.name}")
    assert not hits, "take a typed config, not the argparse Namespace:\n" + "\n".join(hits)
