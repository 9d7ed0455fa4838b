"""What each training lever of the forecast pilot buys at equal wall-clock, flown in OpenFOAM wind on the
validation layouts, paired episode by episode.

    python -m experiments.forecast_levers [--minutes 17] [--levers residual teacher_forecast aux_wind ppo_critic]

Each lever is a set of ``trainer.main`` flags on top of ``--observation forecast`` (``LEVERS``); each trains from
seed 1 for ``--minutes`` of wall-clock (``--max-minutes``), one after the other (never two at once), into
``runs/forecast_levers/NAME``, then ``benchmarks.pilots_cfd --split val`` flies it (the first lever beside the map
planner through the filter) into ``results/forecast_levers/NAME.json``. Resumable: a lever whose run finished
(``done.json``) is not trained again and one whose result exists (committed) is neither trained nor flown again. Every lever is then paired
with the first and the first with the map planner (``benchmarks.pair_results``): ``results/forecast_levers.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from benchmarks.pair_results import pair

LEVERS: dict[str, tuple[str, ...]] = {
    # the map planner's command + the learned correction; DAgger from the privileged planner
    "residual": ("--residual-command",),
    # DAgger's planner plans in the forecast the student reads and corrects for the true local wind
    "teacher_forecast": ("--residual-command", "--teacher", "forecast"),
    # the pilot's memory also predicts the true wind at the drone
    "aux_wind": ("--residual-command", "--aux-wind", "0.5"),
    # 120 DAgger iterations, then PPO on the paper's reward with a critic that reads the field flown
    "ppo_critic": ("--residual-command", "--privileged-critic", "--imitation-iterations", "120"),
}
MAP_PLANNER = "map_surrogate_plan_filter"


def train_cmd(name: str, minutes: float, seed: int, runs: Path) -> list[str]:
    """The ``trainer.main`` command of lever ``name``."""
    return [sys.executable, "-m", "trainer.main", "--observation", "forecast", *LEVERS[name], "--run-dir",
            str(runs / name), "--max-minutes", f"{minutes:g}", "--seed", str(seed), "--no-progress"]


def fly_cmd(name: str, runs: Path, out: Path, first: bool) -> list[str]:
    """The ``benchmarks.pilots_cfd`` command that flies lever ``name`` on the validation layouts."""
    extra = ["--map-planner", "surrogate:plan:filter"] if first else []
    return [sys.executable, "-m", "benchmarks.pilots_cfd", "--pilot", f"{name}={runs / name / 'latest.pt'}",
            *extra, "--split", "val", "--out", str(out / f"{name}.json")]


def summary(levers: list[str], out: Path) -> dict[str, Any]:
    """Each lever's figures and its paired gap to the first lever; the first's to the map planner."""
    first = levers[0]
    rows: dict[str, Any] = {}
    for name in levers:
        res = pair(f"{out / name}.json:{name}", f"{out / first}.json:{first}")
        rows[name] = {**res[f"{name}:{name}"], "vs_first": res["success_gap"]}
    base = pair(f"{out / first}.json:{first}", f"{out / first}.json:{MAP_PLANNER}")
    return {"levers": rows, "first": first, "map_planner": base[f"{first}:{MAP_PLANNER}"],
            "first_vs_map_planner": base["success_gap"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.forecast_levers", description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=17.0, help="wall-clock training minutes per lever")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--levers", nargs="+", default=list(LEVERS), choices=list(LEVERS))
    ap.add_argument("--runs", default="runs/forecast_levers")
    ap.add_argument("--out", default="results/forecast_levers")
    args = ap.parse_args(argv)
    runs, out = Path(args.runs), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(args.levers):
        done, result = runs / name / "done.json", out / f"{name}.json"
        if not done.exists() and not result.exists():
            subprocess.run(train_cmd(name, args.minutes, args.seed, runs), check=True)
            done.write_text(json.dumps({"flags": LEVERS[name], "minutes": args.minutes, "seed": args.seed}) + "\n")
        if not result.exists():
            subprocess.run(fly_cmd(name, runs, out, first=k == 0), check=True)
    res = summary(args.levers, out)
    res["config"] = {"minutes": args.minutes, "seed": args.seed, "levers": {n: LEVERS[n] for n in args.levers}}
    path = out.with_suffix(".json")
    path.write_text(json.dumps(res, indent=2) + "\n")
    print(f"{'lever':<18} {'success':>8} {'planner wins':>13} {'collisions':>11}  vs {res['first']} [95 %]")
    for name, r in res["levers"].items():
        g = r["vs_first"]
        print(f"{name:<18} {r['success']:>8.3f} {r['success_feasible']:>13.3f} {r['collision']:>11.3f}  "
              f"{g['point']:+.3f} [{g['lo95']:+.3f}, {g['hi95']:+.3f}]")
    m, g = res["map_planner"], res["first_vs_map_planner"]
    print(f"{'map planner':<18} {m['success']:>8.3f} {m['success_feasible']:>13.3f} {m['collision']:>11.3f}  "
          f"({res['first']} minus it: {g['point']:+.3f} [{g['lo95']:+.3f}, {g['hi95']:+.3f}])")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
