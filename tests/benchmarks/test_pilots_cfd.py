"""benchmarks.pilots_cfd: the feasible share by hand, the CLI's refusals, and the quick run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.pilots_cfd import (
    feasible_records,
    main,
    outcome_transitions,
    parse_escape,
    parse_map_filter,
    pilot_summary,
)

REPO = Path(__file__).resolve().parents[2]


def _recs(outcomes: str, speed: float = 10.5) -> list[dict]:
    names = {"s": "success", "t": "timeout", "c": "collision"}
    return [{"env": k, "outcome": names[o], "case_speed_ms": speed} for k, o in enumerate(outcomes)]


def test_the_feasible_share_counts_only_the_planners_wins() -> None:
    """Planner wins envs 0, 1, 3; the pilot wins 0 and 2 and collides at 3: success 2/5, feasible 1/3."""
    planner, pilot = _recs("sstst"), _recs("stsct")
    assert [r["env"] for r in feasible_records(pilot, planner)] == [0, 1, 3]
    s = pilot_summary(pilot, planner, (10.5,))
    assert s["success_cfd"] == pytest.approx(2 / 5)
    assert s["success_feasible_cfd"] == pytest.approx(1 / 3)
    assert s["collision_cfd"] == pytest.approx(1 / 5)
    assert s["by_speed"]["10.5"]["success_feasible_cfd"] == pytest.approx(1 / 3)


def test_outcome_transitions_count_changed_episodes_only() -> None:
    """Baseline s t t c, pilot s s o c: one timeout -> success, one timeout -> out of bounds; unchanged ones not
    counted."""
    base = _recs("sttc")
    pilot = _recs("sstc")
    pilot[2]["outcome"] = "out_of_bounds"
    assert outcome_transitions(pilot, base) == {"timeout->success": 1, "timeout->out_of_bounds": 1}


def test_escape_specs_parse_and_refuse() -> None:
    assert parse_escape("esc") == ("esc", ())
    assert parse_escape("g1=growth:1,window_s:6") == ("g1", (("growth", 1.0), ("window_s", 6.0)))
    for bad, msg in (("x=speed:1", "unknown"), ("x=growth", "key:value"), ("x=", "no settings"),
                     ("x=growth:fast", "must be a number")):
        with pytest.raises(ValueError, match=msg):
            parse_escape(bad)


def test_map_filter_specs_parse_and_refuse() -> None:
    assert parse_map_filter("cam") == ("cam", 4)
    assert parse_map_filter("cam=6") == ("cam", 6)
    for bad in ("cam=0", "cam=four", "=3"):
        with pytest.raises(ValueError, match="--map-filter"):
            parse_map_filter(bad)


@pytest.mark.parametrize("argv, msg", [
    (["--pilot", "nocheckpoint"], "NAME=CHECKPOINT"),
    (["--pilot", "a=/nonexistent.pt"], "no checkpoint"),
    (["--pilot", "a=checkpoints/policy.pt", "--pilot", "a=checkpoints/policy.pt"], "must differ"),
    (["--pilot", "a=checkpoints/policy.pt", "--escape", "b"], "no --pilot of that name"),
    (["--pilot", "a=checkpoints/policy.pt", "--escape", "a=bogus:1"], "unknown"),
    (["--pilot", "a=checkpoints/policy.pt", "--hybrid", "b"], "no --pilot of that name"),
    (["--pilot", "a=checkpoints/policy.pt", "--hybrid", "a", "--escape", "a"], "not both"),
    (["--pilot", "a=checkpoints/policy.pt", "--hybrid", "a", "--hybrid-planner", "x"], "FIELD[:LOCAL]"),
    (["--pilot", "a=checkpoints/policy.pt", "--map-filter", "b"], "no --pilot of that name"),
    (["--pilot", "a=checkpoints/policy.pt", "--map-filter", "a=-1"], "K >= 1"),
    (["--map-planner", "gps"], "FIELD[:LOCAL]"),
    (["--map-planner", "still:plan:fast"], "FIELD[:LOCAL]"),
    (["--map-planner", "surrogate:gps"], "FIELD[:LOCAL]"),
    (["--map-planner", "surrogate", "--surrogate-checkpoint", "/nonexistent.pt"], "no such file"),
])
def test_bad_pilots_are_refused(argv: list[str], msg: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert msg in capsys.readouterr().err


def test_quick_run_pairs_two_pilots_with_the_planner(tmp_path: Path) -> None:
    out = tmp_path / "p.json"
    res = subprocess.run([sys.executable, "-m", "benchmarks.pilots_cfd", "--quick", "--pilot",
                          "a=checkpoints/policy.pt", "--pilot", "b=checkpoints/policy.pt", "--map-planner", "still",
                          "--pilot", "c=checkpoints/policy.pt", "--map-filter", "c", "--out", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    d = json.loads(out.read_text())
    assert set(d["pilots"]) == {"a", "b", "c"} and d["baseline"] == "a"
    assert (d["pilots"]["a"]["map_keep"], d["pilots"]["c"]["map_keep"]) == (0, 4) and "--map-filter c=4" in d["command"]
    assert d["pilots"]["b"]["success_gap_vs_baseline"] == 0.0          # the same policy, the same episodes
    assert d["pilots"]["a"]["success_cfd"] == d["pilots"]["b"]["success_cfd"]
    assert d["pilots"]["a"]["escape"] is False
    assert len(d["episode_index"]) == d["pilots"]["a"]["episodes"] == len(d["pilots"]["b"]["episode_outcomes"])
    assert d["pilots"]["a"]["episode_outcomes"] == d["pilots"]["b"]["episode_outcomes"]
    assert 0.0 <= d["planner"]["success_cfd"] <= 1.0 and out.with_suffix(".png").is_file()
    m = d["map_planners"]["map_still"]
    assert m["planning_field"] == "still" and m["local_wind"] == "drift" and 0.0 <= m["success_cfd"] <= 1.0
    assert len(m["manhattan"]) == 1
