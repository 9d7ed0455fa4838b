"""Pair pilots of two ``benchmarks.pilots_cfd`` results flown on the same cases and seed, without flying again.

    python -m benchmarks.pair_results results/forecast_residual_probe_val.json:residual \
           results/forecast_route_probe_val.json:route [--out results/pair.json]
    python -m benchmarks.pair_results      # the README's headline: the forecast pilot against the map planner

Without arguments (and with ``--quick``, which reads the same two committed entries: nothing is flown) it pairs
``DEFAULT_A`` with ``DEFAULT_B``.

Each ``FILE:NAME`` names a pilot (``pilots``) or a map planner (``map_planners``, e.g. ``map_surrogate_plan_filter``)
of that result. The two results must hold the same ``episode_index`` (same split, cases, episodes and seed; the
command refuses otherwise). Printed and written: each one's success, collisions and time-outs, success on the
episodes the privileged planner of the FIRST file wins, and the paired success difference (first minus second)
with its 95 % bootstrap interval over cases (``benchmarks.flight.bootstrap_gap``, the unit pilots_cfd uses).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.flight import bootstrap_gap
from protocol.cli import InputError, OneLineParser

DEFAULT_A = "results/pilots_cfd_forecast.json:forecast"
DEFAULT_B = "results/pilots_cfd_forecast.json:map_surrogate_plan_filter"


def _entry(spec: str) -> tuple[dict[str, Any], dict[str, Any], str]:
    """(the whole result, the named pilot's entry, the label) of ``FILE:NAME``."""
    path, sep, name = spec.rpartition(":")
    if not sep or not path or not name:
        raise InputError(f"{spec!r}: expected FILE:NAME, e.g. results/pilots_cfd_forecast.json:forecast")
    if not Path(path).is_file():
        raise InputError(f"{spec!r}: no result file {path}; run python -m benchmarks.pilots_cfd --out {path} first")
    res = json.loads(Path(path).read_text())
    pools = {**res.get("pilots", {}), **res.get("map_planners", {})}
    if name not in pools:
        raise InputError(f"{spec!r}: {path} has no pilot {name!r}; it has {', '.join(sorted(pools))}")
    if "episode_outcomes" not in pools[name] or "episode_index" not in res:
        raise InputError(f"{spec!r}: {path} lists no per-episode outcomes (written before they were kept); fly it "
                         "again with benchmarks.pilots_cfd")
    return res, pools[name], f"{Path(path).stem}:{name}"


def _groups(index: list[list[Any]], outcomes: list[str], keep: np.ndarray) -> dict[str, list[float]]:
    """{case: [1.0 if success else 0.0, ...]} over the kept episodes (a case is the name before '@speed')."""
    g: dict[str, list[float]] = {}
    for (case, _), out, k in zip(index, outcomes, keep):
        if k:
            g.setdefault(str(case).split("@")[0], []).append(float(out == "success"))
    return g


def pair(spec_a: str, spec_b: str, n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """The paired comparison of ``FILE:NAME`` a against b (module docstring)."""
    res_a, a, name_a = _entry(spec_a)
    res_b, b, name_b = _entry(spec_b)
    if res_a["episode_index"] != res_b["episode_index"]:
        raise InputError(f"{spec_a} and {spec_b} were not flown on the same episodes (their episode_index "
                         "differs: split, cases, episodes per case or seed); fly both with the same arguments")
    index = res_a["episode_index"]
    planner = res_a.get("planner", {}).get("episode_outcomes")
    won = np.array([o == "success" for o in planner]) if planner else np.ones(len(index), bool)
    out: dict[str, Any] = {"a": spec_a, "b": spec_b, "episodes": len(index)}
    for label, entry in ((name_a, a), (name_b, b)):
        o = np.array(entry["episode_outcomes"])
        out[label] = {"success": float(np.mean(o == "success")), "collision": float(np.mean(o == "collision")),
                      "timeout": float(np.mean(o == "timeout")),
                      "success_feasible": float(np.mean(o[won] == "success")) if won.any() else float("nan")}
    all_eps = np.ones(len(index), bool)
    pt, lo, hi = bootstrap_gap(_groups(index, a["episode_outcomes"], all_eps),
                               _groups(index, b["episode_outcomes"], all_eps), n_boot, seed)
    out["success_gap"] = {"point": pt, "lo95": lo, "hi95": hi}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m benchmarks.pair_results", description=__doc__.split("\n")[0])
    ap.add_argument("a", nargs="?", default=DEFAULT_A,
                    help=f"FILE:NAME, the first pilot (the difference is first minus second); default {DEFAULT_A}")
    ap.add_argument("b", nargs="?", default=DEFAULT_B, help=f"FILE:NAME, the second pilot; default {DEFAULT_B}")
    ap.add_argument("--quick", action="store_true", help="the same pairing (it only reads files; make bench-quick)")
    ap.add_argument("--n-boot", type=int, default=2000)
    ap.add_argument("--out", default=None, help="also write the comparison as JSON here")
    args = ap.parse_args(argv)
    try:
        res = pair(args.a, args.b, args.n_boot)
    except InputError as e:
        print(f"pair_results: {e}", file=sys.stderr)
        return 2
    print(f"{'pilot':<52} {'success':>8} {'planner wins':>13} {'collisions':>11} {'time-outs':>10}")
    for k, v in res.items():
        if isinstance(v, dict) and "success" in v:
            print(f"{k:<52} {v['success']:>8.3f} {v['success_feasible']:>13.3f} {v['collision']:>11.3f} "
                  f"{v['timeout']:>10.3f}")
    g = res["success_gap"]
    print(f"paired success, first minus second, {res['episodes']} episodes: {g['point']:+.3f} "
          f"[{g['lo95']:+.3f}, {g['hi95']:+.3f}]")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
