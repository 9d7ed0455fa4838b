"""The quick run's learning check over seeds: what a new user repeating ``make up-quick`` should expect.

``python -m benchmarks.quick_spread [--quick] [--seeds 1,2,3] [--out results/quick_learning_spread.json]``

Runs the main job in its quick setting (``python -m trainer.main --quick --seed S``: the trainer ``make up-quick``
runs, the same flags, its own analytic wind server) once per seed, each into its own run directory, and reads
each run's ``learning_check.json`` (the policy alone on the same 16 still-air episodes at iterations 0 / 40 / 80 /
120). Figures: per iteration, the success rate's and the mean episode reward's min / max / mean / sd over the
seeds (``spread``), and each seed's curve, final phase and training wall time (``per_seed``). One episode is 1/16
of success, so two seeds' curves differ by steps of 0.0625. The README quotes the min-max.

There is no baseline to run beside it: the figure is the spread itself. ``--quick`` runs one seed (about 2.5 min
on 2 cores); the default, three (about 8 min). Seeded: the same seeds give the same curves on this machine (the
trainer is seeded; thread timing can still move an episode between machines, which is why the spread is given).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from benchmarks.results import write_result
from benchmarks.transfer import ROOT, _free_port


@dataclass(frozen=True)
class SpreadConfig:
    seeds: tuple[int, ...] = (1, 2, 3)
    timeout_s: float = 1200.0           # one seed's quick run, start to exit
    quick: bool = False


def spread(curves: dict[int, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per iteration: min / max / mean / sd (population; 0 for one seed) of success and mean reward over seeds.

    ``curves``: seed -> the ``curve`` of its learning_check.json (dicts with ``iteration``, ``success_rate``,
    ``mean_reward``); every seed must have the same iterations."""
    iters = [[c["iteration"] for c in cur] for cur in curves.values()]
    if not iters or any(i != iters[0] for i in iters):
        raise ValueError(f"the seeds' learning checks are at different iterations: {iters}")
    out = []
    for k, it in enumerate(iters[0]):
        row: dict[str, Any] = {"iteration": it}
        for key, name, nd in (("success_rate", "success", 4), ("mean_reward", "reward", 1)):
            vals = [float(cur[k][key]) for cur in curves.values()]
            row.update({f"{name}_min": round(min(vals), nd), f"{name}_max": round(max(vals), nd),
                        f"{name}_mean": round(statistics.fmean(vals), nd),
                        f"{name}_sd": round(statistics.pstdev(vals), nd)})
        out.append(row)
    return out


def run_seed(seed: int, run_dir: Path, timeout_s: float) -> dict[str, Any]:
    """One quick run of the main job; its learning check, final phase and wall time."""
    cmd = [sys.executable, "-m", "trainer.main", "--quick", "--seed", str(seed), "--run-dir", str(run_dir),
           "--no-progress", "--wind-endpoint", f"tcp/127.0.0.1:{_free_port()}"]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    wall = time.monotonic() - t0
    check = run_dir / "learning_check.json"
    if p.returncode != 0 or not check.is_file():
        tail = "\n".join((p.stdout + p.stderr).splitlines()[-8:])
        raise RuntimeError(f"seed {seed}: the quick run exited {p.returncode} without a learning check:\n{tail}")
    lc = json.loads(check.read_text())
    final = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return {"learning_check": lc, "final_phase": int(final[-1]["phase"]) if final else None,
            "wall_s": round(wall, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.quick_spread", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one seed (about 2.5 min)")
    ap.add_argument("--seeds", default=None, help="comma list of training seeds (default 1,2,3; --quick: 1)")
    ap.add_argument("--out", default=str(ROOT / "results" / "quick_learning_spread.json"))
    a = ap.parse_args(argv)
    try:
        seeds = tuple(int(s) for s in a.seeds.split(",")) if a.seeds else ((1,) if a.quick else (1, 2, 3))
    except ValueError:
        ap.error(f"--seeds: expected comma-separated integers, got {a.seeds!r}")
    if not seeds or min(seeds) < 0:
        ap.error(f"--seeds: expected non-negative integers, got {a.seeds!r}")
    cfg = SpreadConfig(seeds=seeds, quick=a.quick)
    per_seed: dict[int, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="windsar-spread-") as tmp:
        for s in cfg.seeds:
            per_seed[s] = run_seed(s, Path(tmp) / f"seed{s}", cfg.timeout_s)
            curve = per_seed[s]["learning_check"]["curve"]
            print(f"seed {s}: success " + " / ".join(f"{c['success_rate']:.2f}" for c in curve)
                  + f"  ({per_seed[s]['wall_s']:.0f} s)", flush=True)
    rows = spread({s: r["learning_check"]["curve"] for s, r in per_seed.items()})
    print(f"{'iteration':>9} {'success min-max':>16} {'reward min-max':>16}")
    for r in rows:
        print(f"{r['iteration']:>9} {r['success_min']:>7.2f}-{r['success_max']:<8.2f} "
              f"{r['reward_min']:>7.1f}-{r['reward_max']:<8.1f}")
    write_result({"what": "the quick run's learning check (make up-quick's setting) over seeds: the policy alone "
                          "on the same 16 still-air episodes at iterations 0 / 40 / 80 / 120; one episode is "
                          "0.0625 of success",
                  "command": "python -m trainer.main --quick --seed S (the trainer make up-quick runs)",
                  "config": asdict(cfg), "spread": rows, "per_seed": {str(s): r for s, r in per_seed.items()}},
                 a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
