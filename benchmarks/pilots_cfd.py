"""Pilots side by side in OpenFOAM wind: several policy checkpoints and the privileged planner fly the same test
cases (layouts never trained on, each in its own OpenFOAM time-mean at its own direction), episode for episode.

    python -m benchmarks.pilots_cfd --pilot shipped=checkpoints/policy.pt --pilot cfd=runs/cfd_finetune/cfd/latest.pt
           [--episodes 10] [--speeds 3,10.5,18] [--manhattan-episodes 25] [--out results/pilots_cfd.json]
    python -m benchmarks.pilots_cfd --map-planner surrogate --map-planner still   # + the map-informed planner
    python -m benchmarks.pilots_cfd --pilot shipped=checkpoints/policy.pt --pilot escape=checkpoints/policy.pt \
           --escape escape          # the same policy with the stuck recovery (trainer/escape.py) beside it
           [--escape 'short=window_s:6,detour_s:6']   # ... or with other recovery settings (ShieldConfig.escape_*)

The cases and seeds are ``benchmarks.validation``'s (so ``policy_success_cfd`` there is the first pilot's
``success_cfd`` here when it is the shipped policy). Per pilot: success / collisions / time-outs in OpenFOAM wind,
``success_feasible_cfd`` (success on the episodes the planner wins in the same field), by inlet speed, the four
Manhattan cases, and its paired difference to the FIRST pilot (the baseline) with a 95 % bootstrap interval over
layouts, and how its outcomes moved episode by episode (``outcomes_vs_baseline``: "timeout->success": n, ...);
``episode_outcomes`` lists every episode's outcome in the order of the top-level ``episode_index`` (case, episode),
so that runs flown on the same cases and seed can be paired later without flying again.
``--map-planner FIELD[:LOCAL][:filter]`` also flies the planner as a non-privileged, map-informed pilot: it plans
in the wind server's prediction of each case (or the analytic model's, the inlet wind everywhere, still air) and
corrects for the drift it measures or for its own field, while the drone flies in the OpenFOAM truth
(``map_planners`` in the JSON, paired against the baseline pilot too); ``--hybrid NAME`` flies a policy that hands
a stuck drone to such a planner (trainer/hybrid.py); ``--map-filter NAME[=K]`` gives pilot NAME's safety filter
the K nearest footprints of the district's map beside what the drone perceives (trainer/shield.py).
Writes the JSON and a PNG beside it (success by inlet speed).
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

from benchmarks.flight import FlightCase, cfd_field, escape_settings, fly_cases, json_safe, paired_gap, rates
from benchmarks.pilot_specs import (
    escape_spec,
    parse_escape,
    parse_forecast_error,
    parse_map_filter,
    parse_map_planner,
    plan_fields,
)
from benchmarks.validation import ROOT, ValidationConfig, manhattan_cases, test_cases
from trainer.pilots import trained_forecast


@dataclass(frozen=True)
class PilotsConfig:
    pilots: tuple[tuple[str, str], ...] = (("shipped", "checkpoints/policy.pt"),)   # (name, checkpoint); first = baseline
    escape_pilots: tuple[str, ...] = ()   # names of the pilots flown with the stuck recovery (trainer/escape.py)
    escape_overrides: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()   # (name, ((key, value), ...)):
                                          # that pilot's ShieldConfig.escape_<key> settings, the defaults elsewhere
    speeds_ms: tuple[float, ...] = (3.0, 10.5, 18.0)
    episodes: int = 10
    manhattan_episodes: int = 25
    seed: int = 11                    # benchmarks.validation's
    split: str = "test"               # "test" (report) or "val" (the surrogate's validation layouts: to choose)
    map_planners: tuple[str, ...] = ()   # map-informed planners, "FIELD[:LOCAL][:filter]": FIELD "surrogate" or
                                      # "still" (the planning field), LOCAL the wind it corrects for: "drift"
                                      # (measured, default) or "plan" (its own field at its position); "filter":
                                      # through the safety filter
    surrogate_checkpoint: str = "checkpoints/wind_surrogate.pt"
    hybrid_pilots: tuple[str, ...] = ()   # names of the pilots flown as trainer/hybrid.py (stuck -> map planner)
    hybrid_planner: str = "surrogate"     # the hybrid's map-informed planner, FIELD[:LOCAL] as map_planners
    map_filter_pilots: tuple[tuple[str, int], ...] = ()   # (name, K): that pilot's filter also respects the K
                                          # nearest footprints of the district's map (ShieldConfig.map_keep)
    forecast_error: tuple[float, float] = (0.0, 0.0)   # (deg, %): the weather report's inlet error that every
                                      # forecast-reading pilot (map planners, hybrids) plans with
    n_boot: int = 2000
    quick: bool = False


def feasible_records(records: list[dict[str, Any]], planner: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The pilot's records of the episodes the planner wins (paired by env index: same cases, same seed)."""
    wins = {r["env"] for r in planner if r["outcome"] == "success"}
    return [r for r in records if r["env"] in wins]


def outcome_transitions(records: list[dict[str, Any]], base: list[dict[str, Any]]) -> dict[str, int]:
    """Paired episodes (by env index) counted by "baseline outcome->this outcome", changed outcomes only."""
    before = {r["env"]: r["outcome"] for r in base}
    out: dict[str, int] = {}
    for r in records:
        b = before.get(r["env"])
        if b is not None and b != r["outcome"]:
            key = f"{b}->{r['outcome']}"
            out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def pilot_summary(recs: list[dict[str, Any]], planner: list[dict[str, Any]], speeds: tuple[float, ...]
                  ) -> dict[str, Any]:
    r, f = rates(recs), rates(feasible_records(recs, planner))
    out: dict[str, Any] = {"success_cfd": r["success_rate"], "collision_cfd": r["collision_rate"],
                           "timeout_cfd": r["timeout_rate"], "success_feasible_cfd": f["success_rate"],
                           "episodes": len(recs), "by_speed": {},
                           "episode_outcomes": [x["outcome"] for x in recs]}   # in the order of episode_index
    for s in speeds:
        sub = [x for x in recs if x["case_speed_ms"] == s]
        sub_p = [x for x in planner if x["case_speed_ms"] == s]
        out["by_speed"][f"{s:g}"] = {"success_cfd": rates(sub)["success_rate"],
                                     "success_feasible_cfd": rates(feasible_records(sub, sub_p))["success_rate"],
                                     "episodes": len(sub)}
    return out


def run(cfg: PilotsConfig, out_path: Path) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    t0 = time.monotonic()
    vcfg = ValidationConfig(speeds_ms=cfg.speeds_ms, episodes=cfg.episodes, seed=cfg.seed, quick=cfg.quick,
                            split=cfg.split)
    items = [(FlightCase(f"{c.name}@{s:g}", c.name, lay, c.wind.angle_deg, s), c)
             for c, lay in test_cases(vcfg) for s in cfg.speeds_ms]
    man = [(FlightCase(f"manhattan_{c.name}", "manhattan", lay, c.wind.angle_deg, c.wind.speed_ms), c)
           for c, lay in manhattan_cases(vcfg)]
    fields = [cfd_field(fc, c) for fc, c in items]
    man_fields = [cfd_field(fc, c) for fc, c in man]
    cases, man_cases = [fc for fc, _ in items], [fc for fc, _ in man]
    first_ckpt = cfg.pilots[0][1]
    planner = fly_cases("expert", cases, fields, cfg.episodes, cfg.seed, first_ckpt, desc="planner in cfd")
    planner_man = fly_cases("expert", man_cases, man_fields, cfg.manhattan_episodes, cfg.seed, first_ckpt,
                            desc="planner manhattan")
    out: dict[str, Any] = {"planner": pilot_summary(planner.records, planner.records, cfg.speeds_ms), "pilots": {}}
    out["planner"]["manhattan"] = {fc.name.removeprefix("manhattan_"): rates(
        [r for r in planner_man.records if r["case"] == fc.name])["success_rate"] for fc in man_cases}
    base: list[dict[str, Any]] | None = None
    cache: dict[tuple[str, bool], list[Any]] = {}

    def plans(src: str, manhattan: bool) -> list[Any]:
        """The planning fields of the test (or Manhattan) cases, computed once per source."""
        if (src, manhattan) not in cache:
            cache[(src, manhattan)] = (
                plan_fields(src, man_cases, man, cfg.surrogate_checkpoint, cfg.forecast_error, cfg.seed + 1)
                if manhattan else plan_fields(src, cases, items, cfg.surrogate_checkpoint, cfg.forecast_error,
                                              cfg.seed))
        return cache[(src, manhattan)]

    maps, maps_man = {}, {}
    for spec in cfg.map_planners:
        src, local, filt = parse_map_planner(spec)
        res = fly_cases("expert", cases, fields, cfg.episodes, cfg.seed, first_ckpt, desc=f"map planner ({spec})",
                        plan_fields=plans(src, False), local_wind=local, planner_filter=filt)
        _check_paired(f"map planner {spec}", res, planner)
        maps[spec] = res.records
        maps_man[spec] = fly_cases("expert", man_cases, man_fields, cfg.manhattan_episodes, cfg.seed, first_ckpt,
                                   desc=f"map planner ({spec}) manhattan", plan_fields=plans(src, True),
                                   local_wind=local, planner_filter=filt).records
    for name, ckpt in cfg.pilots:
        over = dict(dict(cfg.escape_overrides).get(name, ()))
        esc: bool | dict[str, float] = over if over else name in cfg.escape_pilots
        hyb: dict[str, Any] = {}
        if name in cfg.hybrid_pilots:
            src, local, _ = parse_map_planner(cfg.hybrid_planner)
            hyb = {"plan_fields": plans(src, False), "local_wind": local}
        kind = "hybrid" if hyb else "policy"
        reads_forecast = trained_forecast(ckpt).enabled
        if reads_forecast:     # its forecast: the surrogate's field of the weather report, as the map planner's
            if hyb:
                raise ValueError(f"--hybrid {name}: a forecast-reading pilot flies alone")
            hyb = {"plan_fields": plans("surrogate", False)}
        hyb["map_keep"] = dict(cfg.map_filter_pilots).get(name, 0)
        res = fly_cases(kind, cases, fields, cfg.episodes, cfg.seed, ckpt, desc=f"{name} in cfd", escape=esc, **hyb)
        _check_paired(name, res, planner)
        if kind == "hybrid":
            hyb["plan_fields"] = plans(parse_map_planner(cfg.hybrid_planner)[0], True)
        elif reads_forecast:
            hyb["plan_fields"] = plans("surrogate", True)
        man_res = fly_cases(kind, man_cases, man_fields, cfg.manhattan_episodes, cfg.seed, ckpt,
                            desc=f"{name} manhattan", escape=esc, **hyb)
        s = pilot_summary(res.records, planner.records, cfg.speeds_ms)
        s["checkpoint"], s["escape"], s["map_keep"] = ckpt, esc is not False, hyb["map_keep"]
        s["observation"] = "forecast" if reads_forecast else "paper87"
        if kind == "hybrid":
            s["hybrid_planner"] = cfg.hybrid_planner
        if over:
            s["escape_settings"] = escape_settings(over)
        s["manhattan"] = {fc.name.removeprefix("manhattan_"): rates(
            [r for r in man_res.records if r["case"] == fc.name])["success_rate"] for fc in man_cases}
        if base is None:
            base = res.records
        else:
            pt, lo, hi = paired_gap(res.records, base, "success", cfg.n_boot, cfg.seed)
            s["success_gap_vs_baseline"], s["success_gap_vs_baseline_ci95"] = pt, [lo, hi]
            fpt, flo, fhi = paired_gap(feasible_records(res.records, planner.records),
                                       feasible_records(base, planner.records), "success", cfg.n_boot, cfg.seed)
            s["feasible_gap_vs_baseline"], s["feasible_gap_vs_baseline_ci95"] = fpt, [flo, fhi]
            s["outcomes_vs_baseline"] = outcome_transitions(res.records, base)
        out["pilots"][name] = s
    out["map_planners"] = {}
    for spec, recs in maps.items():
        src, local, filt = parse_map_planner(spec)
        s = pilot_summary(recs, planner.records, cfg.speeds_ms)
        assert base is not None
        pt, lo, hi = paired_gap(recs, base, "success", cfg.n_boot, cfg.seed)
        s.update({"planning_field": src, "local_wind": local, "safety_filter": filt, "success_gap_vs_baseline": pt,
                  "success_gap_vs_baseline_ci95": [lo, hi], "outcomes_vs_baseline": outcome_transitions(recs, base),
                  "manhattan": {fc.name.removeprefix("manhattan_"): rates(
                      [r for r in maps_man[spec] if r["case"] == fc.name])["success_rate"] for fc in man_cases}})
        out["map_planners"][f"map_{src}" + ("" if local == "drift" else f"_{local}") + ("_filter" if filt else "")] = s
    out["episode_index"] = [[r["case"], r["episode"]] for r in planner.records]   # (case, episode) per outcome
    out.update({"baseline": cfg.pilots[0][0], "split": cfg.split, "test_layouts": len({fc.group for fc in cases}),
                "episodes_per_pilot": len(cases) * cfg.episodes, "config": asdict(cfg),
                "wall_s": time.monotonic() - t0,
                "command": "python -m benchmarks.pilots_cfd " + " ".join(f"--pilot {n}={c}" for n, c in cfg.pilots)
                + "".join(f" --escape {escape_spec(n, cfg.escape_overrides)}" for n in cfg.escape_pilots)
                + "".join(f" --map-filter {n}={k}" for n, k in cfg.map_filter_pilots)
                + "".join(f" --map-planner {m}" for m in cfg.map_planners)
                + "".join(f" --hybrid {n}" for n in cfg.hybrid_pilots)
                + (f" --hybrid-planner {cfg.hybrid_planner}" if cfg.hybrid_pilots else "")
                + f" --split {cfg.split} --seed {cfg.seed}"
                + (" --forecast-error {:g},{:g}".format(*cfg.forecast_error) if any(cfg.forecast_error) else "")})
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(json_safe(out), indent=1))
    tmp.replace(out_path)
    _plot(out, out_path.with_suffix(".png"))
    return out


def _check_paired(name: str, res: Any, planner: Any) -> None:
    if not (np.array_equal(res.starts_m, planner.starts_m) and np.array_equal(res.targets_m, planner.targets_m)):
        raise RuntimeError(f"pilots_cfd: {name}'s start/target pairs differ from the planner's; not paired")


def table(out: dict[str, Any]) -> str:
    speeds = list(out["planner"]["by_speed"])
    head = f"{'pilot':<14}{'success':>9}{'feasible':>10}{'coll.':>7}" + "".join(f"{'@' + s:>8}" for s in speeds)
    head += f"{'  vs ' + out['baseline'] + ' [95% CI]':>28}"
    lines = [head]
    for name, s in [("planner", out["planner"])] + list(out["pilots"].items()) + list(out["map_planners"].items()):
        row = (f"{name:<14}{s['success_cfd']:>9.3f}{s['success_feasible_cfd']:>10.3f}{s['collision_cfd']:>7.3f}"
               + "".join(f"{s['by_speed'][k]['success_cfd']:>8.3f}" for k in speeds))
        if "success_gap_vs_baseline" in s:
            lo, hi = s["success_gap_vs_baseline_ci95"]
            row += f"{s['success_gap_vs_baseline']:>+12.3f} [{lo:+.3f}, {hi:+.3f}]"
        lines.append(row)
    return "\n".join(lines)


def _plot(out: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = list(out["planner"]["by_speed"])
    names = ["planner"] + list(out["pilots"]) + list(out.get("map_planners", {}))
    rows = [out["planner"]] + list(out["pilots"].values()) + list(out.get("map_planners", {}).values())
    fig, ax = plt.subplots(figsize=(7.5 + (2.5 if len(names) > 4 else 0.0), 3.8))
    w = 0.8 / len(names)
    x = np.arange(len(speeds) + 1)
    for k, (name, s) in enumerate(zip(names, rows)):
        vals = [s["by_speed"][sp]["success_cfd"] for sp in speeds] + [s["success_cfd"]]
        ax.bar(x + (k - (len(names) - 1) / 2) * w, vals, w, label=name, color="0.6" if k == 0 else None)
    ax.set_xticks(x, [f"inlet {sp} m/s" for sp in speeds] + ["all"])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success in OpenFOAM wind")
    ax.set_title(f"{out['test_layouts']} unseen test layouts, {out['episodes_per_pilot']} paired episodes per pilot")
    if len(names) > 4:    # many pilots: the legend beside the axes, not over the bars
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.pilots_cfd", description=__doc__.split("\n")[0])
    ap.add_argument("--pilot", action="append", default=None, metavar="NAME=CHECKPOINT",
                    help="a policy to fly (repeat; the first is the baseline); default shipped=checkpoints/policy.pt")
    ap.add_argument("--episodes", type=int, default=None, help="per (test layout, speed) (default 10; quick 2)")
    ap.add_argument("--manhattan-episodes", type=int, default=None, help="per Manhattan case (default 25; quick 2)")
    ap.add_argument("--speeds", default=None, help="comma list, m/s (default 3,10.5,18; quick 10.5)")
    ap.add_argument("--escape", action="append", default=[], metavar="NAME[=key:value,...]",
                    help="fly pilot NAME with the stuck recovery (trainer/escape.py) on (repeat for several); "
                         "settings after '=' replace ShieldConfig.escape_<key> for that pilot (e.g. detour_s:6)")
    ap.add_argument("--split", choices=("test", "val"), default=PilotsConfig.split,
                    help="test: the layouts to report on; val: the surrogate's validation layouts, to choose settings")
    ap.add_argument("--map-planner", action="append", default=[], metavar="FIELD[:LOCAL]",
                    help="also fly the map-informed planner (repeat for several): FIELD surrogate (it plans in the "
                         "wind server's prediction), analytic, uniform (the inlet wind everywhere), still or truth (the "
                         "flown field: a privileged reference); it flies in the OpenFOAM truth and "
                         "corrects for LOCAL: drift (the drift it measures, default) or plan (its field); a third "
                         "part 'filter' flies it through the safety filter")
    ap.add_argument("--hybrid", action="append", default=[], metavar="NAME",
                    help="fly pilot NAME as the hybrid (trainer/hybrid.py): a stuck drone is handed to the "
                         "map-informed planner for the rest of its episode (repeat for several)")
    ap.add_argument("--hybrid-planner", default=PilotsConfig.hybrid_planner, metavar="FIELD[:LOCAL]",
                    help="the hybrid's planner, as --map-planner (it always flies through the policy's filter)")
    ap.add_argument("--map-filter", action="append", default=[], metavar="NAME[=K]",
                    help="pilot NAME's safety filter also respects the K (default 4) nearest building footprints "
                         "of the district's map (ShieldConfig.map_keep), not only what the drone perceives")
    ap.add_argument("--surrogate-checkpoint", default=PilotsConfig.surrogate_checkpoint,
                    help="the wind server's model for --map-planner surrogate")
    ap.add_argument("--seed", type=int, default=PilotsConfig.seed,
                    help="sim seed of the start/target pairs (default: benchmarks.validation's)")
    ap.add_argument("--forecast-error", default="0,0", metavar="DEG,PCT",
                    help="the weather report's inlet error for every pilot that reads a forecast (map planners, "
                         "hybrids): direction off by DEG deg and speed by PCT %%, signs drawn per case (e.g. 10,15)")
    ap.add_argument("--quick", action="store_true", help="one test layout, one Manhattan case (CI)")
    ap.add_argument("--out", default=str(ROOT / "results" / "pilots_cfd.json"))
    a = ap.parse_args(argv)
    pilots = []
    for spec in a.pilot or ["shipped=checkpoints/policy.pt"]:
        name, sep, ckpt = spec.partition("=")
        if not sep or not name or not ckpt:
            print(f"error: --pilot {spec!r}: expected NAME=CHECKPOINT", file=sys.stderr)
            return 2
        if not Path(ckpt).is_file():
            print(f"error: --pilot {name}: no checkpoint at {ckpt}", file=sys.stderr)
            return 2
        pilots.append((name, ckpt))
    if len({n for n, _ in pilots}) != len(pilots):
        print("error: --pilot names must differ", file=sys.stderr)
        return 2
    try:
        forecast_error = parse_forecast_error(a.forecast_error)
        escapes = [parse_escape(spec) for spec in a.escape]
        map_filters = [parse_map_filter(spec) for spec in a.map_filter]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    unknown = sorted(({n for n, _ in escapes + map_filters} | set(a.hybrid)) - {n for n, _ in pilots})
    if unknown:
        print(f"error: --escape / --hybrid / --map-filter {unknown}: no --pilot of that name", file=sys.stderr)
        return 2
    speeds = tuple(float(v) for v in a.speeds.split(",")) if a.speeds else ((10.5,) if a.quick else
                                                                            PilotsConfig.speeds_ms)
    cfg = PilotsConfig(pilots=tuple(pilots), escape_pilots=tuple(n for n, _ in escapes),
                       escape_overrides=tuple((n, o) for n, o in escapes if o), speeds_ms=speeds,
                       episodes=a.episodes or (2 if a.quick else PilotsConfig.episodes),
                       manhattan_episodes=a.manhattan_episodes or (2 if a.quick else PilotsConfig.manhattan_episodes),
                       split=a.split, quick=a.quick, seed=a.seed, map_planners=tuple(dict.fromkeys(a.map_planner)),
                       surrogate_checkpoint=a.surrogate_checkpoint, hybrid_pilots=tuple(dict.fromkeys(a.hybrid)),
                       hybrid_planner=a.hybrid_planner, map_filter_pilots=tuple(dict(map_filters).items()),
                       forecast_error=forecast_error)
    both = sorted(set(cfg.hybrid_pilots) & set(cfg.escape_pilots))
    if both:
        print(f"error: {both}: a pilot flies either --escape or --hybrid, not both", file=sys.stderr)
        return 2
    try:
        srcs = {parse_map_planner(m)[0] for m in cfg.map_planners}
        if cfg.hybrid_pilots:
            srcs.add(parse_map_planner(cfg.hybrid_planner)[0])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if "surrogate" in srcs and not Path(cfg.surrogate_checkpoint).is_file():
        print(f"error: --surrogate-checkpoint {cfg.surrogate_checkpoint}: no such file", file=sys.stderr)
        return 2
    try:
        out = run(cfg, Path(a.out))
    except (FileNotFoundError, RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
