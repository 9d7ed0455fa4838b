"""Two surrogates (or two pilots) compared PAIRED BY CASE on the validation benchmark's own episodes.

    python -m experiments.validation_compare --baseline results/validation.json --candidate runs/x/validation.json
    python -m experiments.validation_compare --baseline a11.json,a12.json --candidate b11.json,b12.json   # seeds pooled

Each JSON is one ``python -m benchmarks.validation`` run. Files at the same position in the two lists must be the
same flights but for what is compared: same seed, episodes, speeds and test cases (checked), hence the same
start/target pairs episode for episode. For every test case the per-case figure (e.g. the policy's success in the
surrogate's field minus in OpenFOAM's: the flight gap) of the candidate minus the baseline's is weighted by its
episodes; the 95 % interval resamples LAYOUTS with replacement (the cases of a layout, every speed and every
pooled seed, move together), as ``benchmarks.validation`` does for the gap itself. Writes a JSON with named
figures (``--out``) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.flight import bootstrap_gap

ROOT = Path(__file__).resolve().parents[1]
# (name, how a case row gives it); "gap" figures are surrogate minus OpenFOAM of the same pilot
FIGURES: dict[str, tuple[str, str]] = {
    "success_gap": ("policy_success_surrogate", "policy_success_cfd"),
    "policy_success_cfd": ("policy_success_cfd", ""),
    "policy_success_surrogate": ("policy_success_surrogate", ""),
    "planner_success_gap": ("planner_success_surrogate", "planner_success_cfd"),
    "surrogate_rel_l2": ("surrogate_rel_l2", ""),
}
MUST_MATCH = ("seed", "episodes", "speeds_ms", "max_episode_s", "quick", "split")  # what may differ: either checkpoint


def case_value(row: dict[str, Any], figure: str) -> float:
    """One figure of one case row of a validation JSON (``FIGURES``)."""
    plus, minus = FIGURES[figure]
    return float(row[plus]) - (float(row[minus]) if minus else 0.0)


def load_run(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"validation_compare: {path} not found; make it with python -m benchmarks.validation "
                                "--out <file>")
    d = json.loads(path.read_text())
    if "cases" not in d or "config" not in d:
        raise ValueError(f"validation_compare: {path} is not a benchmarks.validation JSON (no 'cases'/'config')")
    return d


def check_pair(base: dict[str, Any], cand: dict[str, Any], label: str) -> list[str]:
    """Raises when the two runs are not the same flights; returns the config keys that differ (what is compared)."""
    bc, cc = ({"split": "test", **r["config"]} for r in (base, cand))   # runs before --split flew the test split
    bad = [k for k in MUST_MATCH if k in bc and k in cc and bc[k] != cc[k]]
    if bad:
        raise ValueError(f"validation_compare: {label}: the runs differ in {bad} ({[bc[k] for k in bad]} vs "
                         f"{[cc[k] for k in bad]}); pair runs of the same seed, episodes, speeds and split")
    if [r["case"] for r in base["cases"]] != [r["case"] for r in cand["cases"]]:
        raise ValueError(f"validation_compare: {label}: the runs flew different test cases; re-run both on the "
                         "same data")
    return sorted(k for k in set(bc) | set(cc) if bc.get(k) != cc.get(k))


def compare(pairs: list[tuple[dict[str, Any], dict[str, Any]]], n_boot: int = 4000, seed: int = 0) -> dict[str, Any]:
    """Candidate minus baseline, per figure: point (episode-weighted over all cases of all pairs), the 95 %
    interval over layouts, and each side's own value."""
    differs: set[str] = set()
    for k, (b, c) in enumerate(pairs):
        differs |= set(check_pair(b, c, f"pair {k}"))
    out: dict[str, Any] = {"pairs": len(pairs), "config_differs": sorted(differs), "figures": {}}
    for fig in FIGURES:
        cand: dict[str, list[float]] = {}
        base: dict[str, list[float]] = {}
        for b, c in pairs:
            eps = int(b["config"]["episodes"])
            for rb, rc in zip(b["cases"], c["cases"], strict=True):
                cand.setdefault(rb["layout"], []).extend([case_value(rc, fig)] * eps)
                base.setdefault(rb["layout"], []).extend([case_value(rb, fig)] * eps)
        point, lo, hi = bootstrap_gap(cand, base, n_boot, seed) if len(cand) > 1 else (
            float(np.mean(sum(cand.values(), [])) - np.mean(sum(base.values(), []))), float("nan"), float("nan"))
        out["figures"][fig] = {"baseline": float(np.mean(sum(base.values(), []))),
                               "candidate": float(np.mean(sum(cand.values(), []))),
                               "candidate_minus_baseline": point, "ci95": [lo, hi]}
    out["layouts"] = len({r["layout"] for b, _ in pairs for r in b["cases"]})
    out["episodes_per_side"] = sum(len(b["cases"]) * int(b["config"]["episodes"]) for b, _ in pairs)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.validation_compare", description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="comma list of validation JSONs")
    ap.add_argument("--candidate", required=True, help="comma list, same length and order (same seeds)")
    ap.add_argument("--n-boot", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    ap.add_argument("--out", default=None, help="JSON of the comparison (default: none)")
    a = ap.parse_args(argv)
    try:
        bl, cl = [Path(p) for p in a.baseline.split(",")], [Path(p) for p in a.candidate.split(",")]
        if len(bl) != len(cl):
            raise ValueError(f"validation_compare: {len(bl)} baseline files but {len(cl)} candidate files; give one "
                             "candidate per baseline, in the same order")
        out = compare([(load_run(b), load_run(c)) for b, c in zip(bl, cl, strict=True)], a.n_boot, a.seed)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out["baseline_files"], out["candidate_files"] = [str(p) for p in bl], [str(p) for p in cl]
    out["command"] = "python -m experiments.validation_compare " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"{'figure':<26}{'baseline':>10}{'candidate':>11}{'cand - base [95% CI over layouts]':>38}")
    for fig, v in out["figures"].items():
        print(f"{fig:<26}{v['baseline']:>10.4f}{v['candidate']:>11.4f}{v['candidate_minus_baseline']:>+14.4f} "
              f"[{v['ci95'][0]:+.4f}, {v['ci95'][1]:+.4f}]")
    print(f"{out['pairs']} run pair(s), {out['layouts']} layouts, {out['episodes_per_side']} episodes a side; "
          f"the runs differ in {out['config_differs'] or 'nothing'}")
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
