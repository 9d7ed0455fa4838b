"""The simulator's facts have one home: no copy of the district side (914.4 m), the drone's top airspeed
(13.4 m/s) or the observation's offsets in code outside ``sim_server/`` (``protocol/layout.py`` defines the
layout's default side, which the simulator imports). Numbers are read as Python tokens: comments, docstrings
and strings are prose and may quote them."""

from __future__ import annotations

import io
import tokenize
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("protocol", "wind_server", "trainer", "benchmarks", "scripts")
SIM_FACTS = {"914.4", "13.4"}
OBS_OFFSETS = {"72", "75", "78", "81", "84", "87"}          # box block end, velocity, position, drift, strong, size
DEFINITIONS = {("protocol/layout.py", "914.4")}             # DISTRICT_SIZE_M = 914.4


def _numbers(path: Path) -> list[tuple[int, str]]:
    toks = tokenize.generate_tokens(io.StringIO(path.read_text(encoding="utf-8")).readline)
    return [(t.start[0], t.string) for t in toks if t.type == tokenize.NUMBER]


def _hits(packages: tuple[str, ...], wanted: set[str]) -> list[str]:
    out = []
    for pkg in packages:
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            for line, num in _numbers(path):
                if num in wanted and (rel, num) not in DEFINITIONS:
                    out.append(f"{rel}:{line}: {num}")
    return out


def test_no_copy_of_simulator_constants_outside_sim_server() -> None:
    hits = _hits(PACKAGES, SIM_FACTS)
    assert not hits, ("import DISTRICT_SIZE_M (protocol.layout) / DroneConfig().top_airspeed_ms instead of "
                      "re-typing them:\n" + "\n".join(hits))


def test_no_observation_offsets_outside_sim_server() -> None:
    hits = _hits(("trainer", "benchmarks"), OBS_OFFSETS)
    assert not hits, "use the slices of sim_server.observation instead:\n" + "\n".join(hits)
