"""benchmarks/ holds what `make bench` runs: every module there is either in the Makefile's BENCHES (a command with a
``--quick`` form, run by `make bench` and `make bench-quick`) or in BENCH_HELPERS (imported by the benchmarks, no
command of its own). One-off studies belong in experiments/, whose index names every module it holds."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _make_list(name: str) -> list[str]:
    text = (REPO / "Makefile").read_text(encoding="utf-8").replace("\\\n", " ")
    m = re.search(rf"^{name}\s*:=(.*)$", text, flags=re.M)
    assert m, f"Makefile has no {name} := ..."
    return m.group(1).split()


def _modules(pkg: str) -> set[str]:
    return {p.stem for p in (REPO / pkg).glob("*.py") if p.stem != "__init__"}


def test_every_benchmark_module_is_run_by_make_bench_or_is_a_named_helper() -> None:
    benches, helpers = _make_list("BENCHES"), _make_list("BENCH_HELPERS")
    assert len(set(benches)) == len(benches) and not set(benches) & set(helpers)
    listed, present = set(benches) | set(helpers), _modules("benchmarks")
    assert present - listed == set(), f"benchmarks/ modules in neither BENCHES nor BENCH_HELPERS: {present - listed}"
    assert listed - present == set(), f"listed in the Makefile but not in benchmarks/: {listed - present}"


def test_benches_are_commands_with_a_quick_form_and_helpers_are_not_commands() -> None:
    for name in _make_list("BENCHES"):
        text = (REPO / "benchmarks" / f"{name}.py").read_text(encoding="utf-8")
        assert 'if __name__ == "__main__":' in text, f"benchmarks.{name} has no command"
        assert '"--quick"' in text, f"benchmarks.{name} has no --quick form for `make bench-quick`"
    for name in _make_list("BENCH_HELPERS"):
        text = (REPO / "benchmarks" / f"{name}.py").read_text(encoding="utf-8")
        assert "__main__" not in text, f"benchmarks.{name} is listed as a helper but runs as a command"


def test_the_experiments_index_names_every_experiment() -> None:
    index = (REPO / "experiments" / "README.md").read_text(encoding="utf-8")
    missing = sorted(m for m in _modules("experiments") if f"experiments.{m}`" not in index)
    assert not missing, f"experiments/README.md has no line for {missing}"
