"""Validation in CFD wind: the shipped policy and the privileged planner, each flown in the OpenFOAM truth and in
the surrogate's own prediction of the same case, side by side (the paper's Sec. 5.3, and the flight gap).

    python -m benchmarks.validation [--quick] [--episodes 10] [--manhattan-episodes 25] [--out results/validation.json]
    python -m benchmarks.validation --split val ...   # the surrogate's validation layouts: for choosing between models

Cases: every layout of the test split (``data/wind_split.json``: never trained on by the surrogate; 3 of them,
seeds 1012, 1014, 1017, lie in the policy's training pool of seeds 0-1023) in its own OpenFOAM case, at its own direction, at ``--speeds`` (default 3, 10.5, 18 m/s:
the truth is the stored time-mean scaled by U/U_in, Reynolds-independent to 0.14 %, data README), and the four
Manhattan cases (``data/manhattan``: the paper's NW / SE winds at 5 and 10 m/s, from the project's own
generator). Each (pilot, field) pair flies the same cases with the same sim seed, hence the same start/target
pairs episode for episode (checked). Outcomes per episode; ``success_gap`` = success in the surrogate's field minus
success in OpenFOAM's, over the test layouts, with a 95 % bootstrap interval resampling layouts.
``--split val`` flies the 44 layouts of the surrogate's validation split instead, so that a choice between
surrogates (training seeds, losses) is made there and the test split only reports (the keys keep their
``test_`` names; ``split`` says which). ``--quick``: one test layout at 10.5 m/s and one Manhattan case, 3 episodes each (CI).
Writes ``results/validation.json`` and ``results/validation.png`` (episodes drawn over both fields).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.flight import FlightCase, cfd_field, fly_cases, json_safe, paired_gap, rates
from protocol.layout import Layout, WindCondition, load_layout_file
from protocol.schemas import WindField
from wind_server.data.pool import sim_layout

ROOT = Path(__file__).resolve().parents[1]
MANHATTAN_DIR = ROOT / "data" / "manhattan"
PILOTS = ("policy", "expert")
FIELDS = ("cfd", "surrogate")


@dataclass(frozen=True)
class ValidationConfig:
    checkpoint: str = "checkpoints/policy.pt"
    surrogate_checkpoint: str = "checkpoints/wind_surrogate.pt"
    speeds_ms: tuple[float, ...] = (3.0, 10.5, 18.0)
    episodes: int = 10                # per (test case, speed)
    manhattan_episodes: int = 25      # per Manhattan case
    seed: int = 11
    split: str = "test"               # "test" (report) or "val" (choose)
    quick: bool = False
    n_boot: int = 2000
    surrogate_precision: str = "fp32"  # the same figures on every CPU
    max_episode_s: float | None = None  # None: the training time limit (180 s)


def test_cases(cfg: ValidationConfig) -> list[tuple[Any, Layout]]:
    """(Case, layout flown in the sim) for ``cfg.split`` (test or val); --quick: the first one."""
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases

    if cfg.split not in ("test", "val"):
        raise ValueError(f"validation: split {cfg.split!r} unknown; use test (to report) or val (to choose)")
    test = sorted((c for c in load_all_cases() if assign_split(c.layout_key) == cfg.split), key=lambda c: c.name)
    if not test:
        raise RuntimeError(f"validation: no {cfg.split}-split case in the data (data/wind_dataset_f16.npz); rebuild it: "
                           "python -m wind_server.data.store build")
    if cfg.quick:
        test = test[:1]
    return [(c, sim_layout(c.layout, c.seed)) for c in test]


def manhattan_cases(cfg: ValidationConfig) -> list[tuple[Any, Layout]]:
    from wind_server.data.cases import load_case

    layout, _ = load_layout_file(MANHATTAN_DIR / "manhattan.json")
    names = json.loads((MANHATTAN_DIR / "manhattan.json").read_text())["validation_cases"]
    keys = list(names)[:1] if cfg.quick else list(names)
    missing = [k for k in keys if not (MANHATTAN_DIR / "cfd" / f"{k}.npz").is_file()]
    if missing:
        raise RuntimeError(f"validation: Manhattan cases {missing} missing; make them: python -m wind_server.cfd "
                           "layout data/manhattan/manhattan.json --out data/manhattan/cfd")
    return [(load_case(MANHATTAN_DIR / "cfd" / f"{k}.npz", "manhattan"), layout) for k in keys]


def _fields(items: list[tuple[FlightCase, Any]], model: Any) -> dict[str, list[WindField]]:
    """OpenFOAM truth and the surrogate's prediction, in m/s, for each (FlightCase, CFD Case)."""
    out: dict[str, list[WindField]] = {"cfd": [], "surrogate": []}
    for fc, c in items:
        out["cfd"].append(cfd_field(fc, c))
        out["surrogate"].append(model.predict([c.layout], [WindCondition(fc.angle_deg, fc.speed_ms)])[0])
    return out


def rel_l2(a: WindField, b: WindField) -> float:
    e = np.hypot(a.ux - b.ux, a.uy - b.uy)
    return float(np.linalg.norm(e) / max(float(np.linalg.norm(np.hypot(b.ux, b.uy))), 1e-9))


def fly_all(items: list[tuple[FlightCase, Any]], fields: dict[str, list[WindField]], episodes: int,
            cfg: ValidationConfig, tag: str, plot_envs: set[int]) -> dict[tuple[str, str], Any]:
    """Every (pilot, field) pair over the same cases and seed; checks that the start/target pairs agree."""
    cases = [fc for fc, _ in items]
    res: dict[tuple[str, str], Any] = {}
    for pilot in PILOTS:
        for fk in FIELDS:
            res[pilot, fk] = fly_cases(pilot, cases, fields[fk], episodes, cfg.seed, cfg.checkpoint,
                                       cfg.max_episode_s, plot_envs, desc=f"{tag} {pilot} in {fk}")
    ref = res[PILOTS[0], FIELDS[0]]
    for key, r in res.items():
        if not (np.array_equal(r.starts_m, ref.starts_m) and np.array_equal(r.targets_m, ref.targets_m)):
            raise RuntimeError(f"validation: start/target pairs of {key} differ from {PILOTS[0], FIELDS[0]}; the "
                               "comparison would not be paired")
    return res


def summarize(res: dict[tuple[str, str], Any], cfg: ValidationConfig, bootstrap: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pilot, name in (("policy", "policy"), ("expert", "planner")):
        recs = {fk: res[pilot, fk].records for fk in FIELDS}
        for fk in FIELDS:
            r = rates(recs[fk])
            out[f"{name}_success_{fk}"] = r["success_rate"]
            out[f"{name}_collision_{fk}"] = r["collision_rate"]
            out[f"{name}_timeout_{fk}"] = r["timeout_rate"]
        gap_name = "success_gap" if pilot == "policy" else "planner_success_gap"
        col_name = "collision_gap" if pilot == "policy" else "planner_collision_gap"
        for metric, key in (("success", gap_name), ("collision", col_name)):
            point, lo, hi = paired_gap(recs["surrogate"], recs["cfd"], metric, cfg.n_boot if bootstrap else 0,
                                       cfg.seed)
            out[key] = point
            out[key + "_ci95"] = [lo, hi]
    return out


def case_rows(items: list[tuple[FlightCase, Any]], fields: dict[str, list[WindField]],
              res: dict[tuple[str, str], Any]) -> list[dict[str, Any]]:
    rows = []
    for k, (fc, _) in enumerate(items):
        row: dict[str, Any] = {"case": fc.name, "layout": fc.group, "angle_deg": fc.angle_deg,
                               "speed_ms": fc.speed_ms,
                               "surrogate_rel_l2": rel_l2(fields["surrogate"][k], fields["cfd"][k])}
        for pilot, name in (("policy", "policy"), ("expert", "planner")):
            for fk in FIELDS:
                rr = [r for r in res[pilot, fk].records if r["case"] == fc.name]
                row[f"{name}_success_{fk}"] = rates(rr)["success_rate"]
                row[f"{name}_collision_{fk}"] = rates(rr)["collision_rate"]
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.validation", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--checkpoint", default=ValidationConfig.checkpoint)
    ap.add_argument("--surrogate-checkpoint", default=ValidationConfig.surrogate_checkpoint)
    ap.add_argument("--episodes", type=int, default=None, help="episodes per (test case, speed) (default 10; quick 3)")
    ap.add_argument("--manhattan-episodes", type=int, default=None, help="per Manhattan case (default 25; quick 3)")
    ap.add_argument("--speeds", default=None, help="comma list of inlet speeds m/s (default 3,10.5,18; quick 10.5)")
    ap.add_argument("--seed", type=int, default=ValidationConfig.seed)
    ap.add_argument("--split", choices=("test", "val"), default=ValidationConfig.split,
                    help="layouts flown: test (report) or the surrogate's val split (choose between models)")
    ap.add_argument("--out", default=str(ROOT / "results" / "validation.json"), help="JSON; the PNG goes beside it")
    a = ap.parse_args(argv)
    speeds = tuple(float(v) for v in a.speeds.split(",")) if a.speeds else ((10.5,) if a.quick else
                                                                            ValidationConfig.speeds_ms)
    cfg = ValidationConfig(checkpoint=a.checkpoint, surrogate_checkpoint=a.surrogate_checkpoint, speeds_ms=speeds,
                           episodes=a.episodes or (3 if a.quick else ValidationConfig.episodes),
                           manhattan_episodes=a.manhattan_episodes or (3 if a.quick else
                                                                       ValidationConfig.manhattan_episodes),
                           seed=a.seed, split=a.split, quick=a.quick)
    try:
        return run(cfg, Path(a.out))
    except (FileNotFoundError, RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def run(cfg: ValidationConfig, out_path: Path) -> int:
    import torch

    from benchmarks.validation_plot import validation_figure
    from wind_server.surrogate.inference import Surrogate

    torch.set_num_threads(1)
    t0 = time.monotonic()
    sur_path = Path(cfg.surrogate_checkpoint)
    model = Surrogate.load(sur_path if sur_path.is_absolute() else ROOT / sur_path, threads=1,
                           precision=cfg.surrogate_precision)
    test_items = [(FlightCase(f"{c.name}@{s:g}", c.name, lay, c.wind.angle_deg, s), c)
                  for c, lay in test_cases(cfg) for s in cfg.speeds_ms]
    man_items = [(FlightCase(f"manhattan_{c.name}", "manhattan", lay, c.wind.angle_deg, c.wind.speed_ms), c)
                 for c, lay in manhattan_cases(cfg)]
    test_fields, man_fields = _fields(test_items, model), _fields(man_items, model)
    # plots: the first 3 episodes of two test cases (middle speed) and of the first Manhattan case
    mid = [k for k, (fc, _) in enumerate(test_items) if fc.speed_ms == cfg.speeds_ms[len(cfg.speeds_ms) // 2]][:2]
    test_plot = {k * cfg.episodes + e for k in mid for e in range(min(3, cfg.episodes))}
    test_res = fly_all(test_items, test_fields, cfg.episodes, cfg, "test", test_plot)
    man_res = fly_all(man_items, man_fields, cfg.manhattan_episodes, cfg, "manhattan",
                      set(range(min(3, cfg.manhattan_episodes))))
    out: dict[str, Any] = summarize(test_res, cfg, bootstrap=True)
    out["by_speed"] = {}
    for s in cfg.speeds_ms:
        sub = {key: type(r)([x for x in r.records if x["case_speed_ms"] == s], r.starts_m, r.targets_m, [])
               for key, r in test_res.items()}
        out["by_speed"][f"{s:g}"] = summarize(sub, cfg, bootstrap=True)
    man_rows = case_rows(man_items, man_fields, man_res)
    out["manhattan"] = {r["case"].removeprefix("manhattan_"): r for r in man_rows}
    out["manhattan_summary"] = summarize(man_res, cfg, bootstrap=False)
    out["cases"] = case_rows(test_items, test_fields, test_res)
    out["split"] = cfg.split
    out["test_layouts"] = len({fc.group for fc, _ in test_items})
    out["episodes_per_field"] = len(test_items) * cfg.episodes
    out["config"] = asdict(cfg)
    out["policy_checkpoint_json"] = _sidecar(cfg.checkpoint)
    out["surrogate_checkpoint_json"] = _sidecar(cfg.surrogate_checkpoint)
    out["wall_s"] = time.monotonic() - t0
    out["command"] = "python -m benchmarks.validation" + (" --quick" if cfg.quick else "") + (
        f" --split {cfg.split}" if cfg.split != "test" else "")
    _table(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(json_safe(out), indent=1))
    tmp.replace(out_path)
    validation_figure(out_path.with_suffix(".png"), test_items, test_fields, test_res, man_items, man_fields, man_res)
    return 0


def _sidecar(checkpoint: str) -> Any:
    p = Path(checkpoint)
    p = (p if p.is_absolute() else ROOT / p).with_suffix(".json")
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    return {k: d[k] for k in ("exported_from", "provenance", "version", "iteration") if k in d}


def _table(out: dict[str, Any]) -> None:
    print(f"{'':<26}{'OpenFOAM':>10}{'surrogate':>11}{'gap (sur - cfd) [95% CI]':>32}")
    for name, label in (("policy", "policy success"), ("planner", "planner success")):
        gap = out["success_gap" if name == "policy" else "planner_success_gap"]
        ci = out[("success_gap" if name == "policy" else "planner_success_gap") + "_ci95"]
        print(f"{label:<26}{out[f'{name}_success_cfd']:>10.3f}{out[f'{name}_success_surrogate']:>11.3f}"
              f"{gap:>+14.3f} [{ci[0]:+.3f}, {ci[1]:+.3f}]")
    for name, label in (("policy", "policy collisions"), ("planner", "planner collisions")):
        gap = out["collision_gap" if name == "policy" else "planner_collision_gap"]
        print(f"{label:<26}{out[f'{name}_collision_cfd']:>10.3f}{out[f'{name}_collision_surrogate']:>11.3f}"
              f"{gap:>+14.3f}")
    for s, v in out["by_speed"].items():
        print(f"  {s:>5} m/s: policy {v['policy_success_cfd']:.3f} / {v['policy_success_surrogate']:.3f}, "
              f"planner {v['planner_success_cfd']:.3f} / {v['planner_success_surrogate']:.3f}")
    for k, r in out["manhattan"].items():
        print(f"  manhattan {k:<8} policy {r['policy_success_cfd']:.3f} / {r['policy_success_surrogate']:.3f}, "
              f"planner {r['planner_success_cfd']:.3f} / {r['planner_success_surrogate']:.3f}, "
              f"surrogate rel L2 {r['surrogate_rel_l2']:.3f}")
    print(f"{out['split']} layouts {out['test_layouts']}, episodes per (pilot, field) {out['episodes_per_field']}, "
          f"{out['wall_s']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
