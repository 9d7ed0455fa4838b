"""OpenFOAM sweep throughput: ``--workers 2`` against ``--workers 1`` on this machine, the same cases.

``python -m benchmarks.cfd_sweep [--quick] [--out results/cfd_sweep.json]``

Runs ``python -m wind_server.cfd generate`` (the command users run, ``--executor local``) over the same
``cases`` layout seeds twice into fresh folders, once per worker count, and reports cases per hour and the
throughput ratio against one worker (the baseline, measured in the same run). The cases are shortened
(``steps_scale``) on a coarser grid than the data set's, so the benchmark takes minutes; the ratio is what
transfers: each case is one single-core OpenFOAM run, so on a machine with C free cores the ratio approaches
min(workers, C). ``--quick``: 32-cell cases. Seeded by the layout seeds; wall times vary with the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from benchmarks.results import write_result

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class SweepBenchConfig:
    first_seed: int = 3000          # outside the shared set (1000-1044) and the data set's generated seeds
    cases: int = 4
    n: int = 64
    steps_scale: float = 0.3
    workers: tuple[int, ...] = (1, 2)
    quick: bool = False

    @staticmethod
    def quick_config() -> "SweepBenchConfig":
        return SweepBenchConfig(cases=4, n=32, steps_scale=0.2, quick=True)


def run(cfg: SweepBenchConfig, workers: int, tmp: Path) -> dict[str, Any]:
    out, work = tmp / f"out_w{workers}", tmp / f"work_w{workers}"
    cmd = [sys.executable, "-m", "wind_server.cfd", "generate", "--out", str(out), "--seeds",
           f"{cfg.first_seed}:{cfg.first_seed + cfg.cases}", "--n", str(cfg.n), "--steps-scale", str(cfg.steps_scale),
           "--workers", str(workers), "--work-dir", str(work)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"--workers {workers}: generate exited {p.returncode}: {p.stderr.strip()[-800:]}")
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    case_s = [json.loads(line)["wall_s"] for line in (out / "sweep_log.jsonl").read_text().splitlines()]
    return {"workers": workers, "wall_s": round(wall, 1), "cases_done": summary["generated_now"],
            "cases_per_hour": round(3600.0 * summary["generated_now"] / wall, 1),
            "mean_case_wall_s": round(sum(case_s) / len(case_s), 1) if case_s else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cfd_sweep", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="32-cell cases (about a minute)")
    ap.add_argument("--out", default=str(ROOT / "results" / "cfd_sweep.json"))
    a = ap.parse_args(argv)
    from wind_server.cfd.runner import OpenFoamMissingError, check_openfoam

    try:
        check_openfoam()
    except OpenFoamMissingError as e:
        ap.error(str(e))
    cfg = SweepBenchConfig.quick_config() if a.quick else SweepBenchConfig()
    rows = []
    with tempfile.TemporaryDirectory(prefix="windsar-cfd-sweep-") as tmp:
        for w in cfg.workers:
            rows.append(run(cfg, w, Path(tmp)))
            print(json.dumps(rows[-1]), flush=True)
    base = rows[0]["cases_per_hour"]
    for r in rows:
        r["throughput_vs_1_worker"] = round(r["cases_per_hour"] / base, 3) if base else None
    print(f"{'workers':>7} {'wall s':>8} {'cases/h':>8} {'case s':>7} {'vs 1':>6}")
    for r in rows:
        print(f"{r['workers']:>7} {r['wall_s']:>8.1f} {r['cases_per_hour']:>8.1f} {r['mean_case_wall_s']:>7.1f} "
              f"{r['throughput_vs_1_worker']:>6.2f}")
    write_result({"config": asdict(cfg), "cores": len(os.sched_getaffinity(0)), "rows": rows,
                  "throughput_ratio_2_vs_1": next((r["throughput_vs_1_worker"] for r in rows if r["workers"] == 2),
                                                  None)}, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
