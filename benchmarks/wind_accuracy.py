"""Accuracy of the wind surrogate and its baselines against OpenFOAM on the test layouts.

    python -m benchmarks.wind_accuracy [--quick] [--checkpoint checkpoints/wind_surrogate.pt]

Test set: every case whose layout the split (wind_server.data.splits, data/wind_split.json) puts in "test",
under all 8 symmetries of the square (--quick: 2 cases, identity only). Models: the surrogate, the paper's
per-building superposition (the same surrogate applied to each building alone, disturbances summed), the
analytic wake model, the uniform free stream; OpenFOAM is the truth. Metrics over air cells:
* relative L2 of the velocity vector field per case: mean and 95th percentile;
* mean absolute speed error in m/s at a 10 m/s inlet (Reynolds scaling: 10 x the U/U_in error);
* strong-wind zone |U| >= 1.2 U_in: IoU and recall, pooled over all cells of all test cases.
The four Manhattan validation cases (data/manhattan/cfd, a street grid outside the training distribution; none
trained on) are scored the same way, each on its own over its 8 symmetries (``manhattan``).
``--surrogate-only``: skip the baselines (the per-building superposition is most of the run time).
Writes results/wind_accuracy.json (keys below + config) and results/wind_accuracy.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from protocol.layout import DISTRICT_SIZE_M

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class AccuracyConfig:
    checkpoint: str = "checkpoints/wind_surrogate.pt"
    quick: bool = False
    strong_factor: float = 1.2
    report_speed_ms: float = 10.0
    threads: int = 1      # 2 threads are slower beside the background CFD generator (benchmarks.wind_speed)
    seed: int = 0
    precision: str = "auto"   # the service's default (wind_server.surrogate.inference.resolve_precision)
    surrogate_only: bool = False


def symmetric_items(cases: list, syms: list[int]) -> list[tuple]:
    """(name, sym, layout, unit wind, truth ux, uy, air) for every case under every symmetry in ``syms``."""
    from protocol.layout import WindCondition
    from wind_server.data.augment import transform_layout, transform_scalar, transform_vector, transform_wind
    items = []
    for c in cases:
        for s in syms:
            ux, uy = transform_vector(c.ux, c.uy, s)
            air = transform_scalar(c.solid, s) == 0
            items.append((c.name, s, transform_layout(c.layout, s),
                          WindCondition(transform_wind(c.wind, s).angle_deg, 1.0), ux, uy, air))
    return items


def manhattan_metrics(model, cfg: "AccuracyConfig") -> dict:
    """Per Manhattan validation case (data/manhattan/cfd): the surrogate's metrics over its 8 symmetries."""
    from benchmarks.validation import ValidationConfig, manhattan_cases
    out = {}
    for c, _ in manhattan_cases(ValidationConfig()):
        items = symmetric_items([c], [0] if cfg.quick else list(range(8)))
        preds = [(f.ux, f.uy) for f in (model.predict([it[2]], [it[3]])[0] for it in items)]
        m = metrics(preds, [(it[4], it[5], it[6]) for it in items], cfg)
        out[c.name] = {k: v for k, v in m.items() if k != "per_case_rel_l2"}
    return out


def metrics(pred: list[tuple[np.ndarray, np.ndarray]], truth: list, cfg: AccuracyConfig) -> dict:
    rel, speed_err, inter, union, tp, pos = [], [], 0, 0, 0, 0
    for (ux, uy), (tx, ty, air) in zip(pred, truth):
        e = np.hypot(ux - tx, uy - ty)[air]
        rel.append(float(np.linalg.norm(e) / np.linalg.norm(np.hypot(tx, ty)[air])))
        sp, st = np.hypot(ux, uy)[air], np.hypot(tx, ty)[air]
        speed_err.append(float(np.abs(sp - st).mean() * cfg.report_speed_ms))
        ps, ts = sp >= cfg.strong_factor, st >= cfg.strong_factor
        inter += int((ps & ts).sum())
        union += int((ps | ts).sum())
        tp += int((ps & ts).sum())
        pos += int(ts.sum())
    return {"rel_l2_mean": float(np.mean(rel)), "rel_l2_p95": float(np.percentile(rel, 95)),
            "speed_mae_ms_at_10": float(np.mean(speed_err)), "strong_iou": inter / max(union, 1),
            "strong_recall": tp / max(pos, 1), "per_case_rel_l2": rel}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.wind_accuracy", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--checkpoint", default=AccuracyConfig.checkpoint)
    ap.add_argument("--out", default=str(ROOT / "results" / "wind_accuracy.json"),
                    help="JSON path; the PNG goes beside it with the same stem")
    ap.add_argument("--precision", choices=("auto", "fp32", "bf16"), default=AccuracyConfig.precision)
    ap.add_argument("--surrogate-only", action="store_true", help="skip the baselines (fast; for experiments)")
    a = ap.parse_args(argv)
    cfg = AccuracyConfig(checkpoint=a.checkpoint, quick=a.quick, precision=a.precision,
                         surrogate_only=a.surrogate_only)

    import torch
    from tqdm import tqdm

    from wind_server.baselines.analytic import analytic_field
    from wind_server.baselines.superposition import superposition_field
    from wind_server.baselines.uniform import uniform_field
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases
    from wind_server.surrogate.inference import Surrogate

    torch.manual_seed(cfg.seed)
    model = Surrogate.load(ROOT / cfg.checkpoint if not Path(cfg.checkpoint).is_absolute() else cfg.checkpoint,
                           threads=cfg.threads, precision=cfg.precision)
    test = [c for c in load_all_cases() if assign_split(c.layout_key) == "test"]
    if not test:
        print("wind_accuracy: no test layouts in the data", file=sys.stderr)
        return 1
    syms = [0] if cfg.quick else list(range(8))
    if cfg.quick:
        test = test[:2]
    items = symmetric_items(test, syms)
    truth = [(it[4], it[5], it[6]) for it in items]
    preds: dict[str, list] = {"surrogate": []} if cfg.surrogate_only else {
        "surrogate": [], "superposition": [], "analytic": [], "uniform": []}
    times: dict[str, float] = {k: 0.0 for k in preds}
    for it in tqdm(items, desc="test cases", unit="case", file=sys.stderr):
        lay, w = it[2], it[3]
        t0 = time.perf_counter()
        f = model.predict([lay], [w])[0]
        times["surrogate"] += time.perf_counter() - t0
        preds["surrogate"].append((f.ux, f.uy))
        if cfg.surrogate_only:
            continue
        t0 = time.perf_counter()
        f = superposition_field(model, lay, w)
        times["superposition"] += time.perf_counter() - t0
        preds["superposition"].append((f.ux, f.uy))
        t0 = time.perf_counter()
        f = analytic_field(lay, w)
        times["analytic"] += time.perf_counter() - t0
        preds["analytic"].append((f.ux, f.uy))
        f = uniform_field(lay, w)
        preds["uniform"].append((f.ux, f.uy))
    res = {k: metrics(v, truth, cfg) for k, v in preds.items()}
    out = {
        "surrogate_rel_l2_mean": res["surrogate"]["rel_l2_mean"],
        "surrogate_rel_l2_p95": res["surrogate"]["rel_l2_p95"],
        "surrogate_strong_iou": res["surrogate"]["strong_iou"],
        "surrogate_strong_recall": res["surrogate"]["strong_recall"],
        **({} if cfg.surrogate_only else {
            "superposition_rel_l2_mean": res["superposition"]["rel_l2_mean"],
            "uniform_rel_l2_mean": res["uniform"]["rel_l2_mean"],
            "analytic_rel_l2_mean": res["analytic"]["rel_l2_mean"]}),
        "test_layouts": len({c.layout_key for c in test}),
        "test_cases": len(items),
        "models": {k: {m: v for m, v in r.items() if m != "per_case_rel_l2"} | {"s_per_case": times.get(k, 0) / len(items)}
                   for k, r in res.items()},
        "test_case_names": sorted({c.name for c in test}),
        "config": asdict(cfg),
        "precision": model.precision,
        "checkpoint_json": json.loads((Path(model.source).with_suffix(".json")).read_text()).get("train_config"),
    }
    print(f"{'model':<15}{'relL2 mean':>11}{'relL2 p95':>10}{'|U| err m/s@10':>15}{'strong IoU':>11}{'recall':>8}")
    for k, r in res.items():
        print(f"{k:<15}{r['rel_l2_mean']:>11.4f}{r['rel_l2_p95']:>10.4f}{r['speed_mae_ms_at_10']:>15.3f}"
              f"{r['strong_iou']:>11.3f}{r['strong_recall']:>8.3f}")
    print(f"test layouts {out['test_layouts']}, cases {len(items)} (x{len(syms)} symmetries)")
    out["manhattan"] = manhattan_metrics(model, cfg)
    for k, r in out["manhattan"].items():
        print(f"{k:<18}{r['rel_l2_mean']:>8.4f}{r['rel_l2_p95']:>10.4f}{r['speed_mae_ms_at_10']:>15.3f}"
              f"{r['strong_iou']:>11.3f}{r['strong_recall']:>8.3f}")
    out_path = Path(a.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=1))
    if not cfg.surrogate_only:
        _figure(items, preds, res, out_path.with_suffix(".png"))
    return 0


def _figure(items: list, preds: dict, res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    idx = [i for i in range(len(items)) if items[i][1] == 0][:3] or list(range(min(3, len(items))))
    cols = ["OpenFOAM (truth)", "surrogate", "superposition", "analytic", "|error| surrogate"]
    fig, axes = plt.subplots(len(idx), len(cols), figsize=(3.2 * len(cols), 3.2 * len(idx)), squeeze=False)
    for r, i in enumerate(idx):
        name, s, lay, w, tx, ty, air = items[i]
        st = np.where(air, np.hypot(tx, ty), np.nan)
        maps = [st] + [np.where(air, np.hypot(*preds[k][i]), np.nan) for k in ("surrogate", "superposition", "analytic")]
        err = np.where(air, np.hypot(preds["surrogate"][i][0] - tx, preds["surrogate"][i][1] - ty), np.nan)
        for cidx, m in enumerate(maps + [err]):
            ax = axes[r, cidx]
            im = ax.imshow(m, origin="lower", cmap="magma" if cidx == 4 else "viridis",
                           vmin=0, vmax=0.6 if cidx == 4 else 1.8, extent=(0, DISTRICT_SIZE_M, 0, DISTRICT_SIZE_M))
            title = cols[cidx]
            if 1 <= cidx <= 3:
                key = ("surrogate", "superposition", "analytic")[cidx - 1]
                title += f"\nrelL2 {res[key]['per_case_rel_l2'][i]:.3f}"
            if cidx == 0:
                title += f"\n{name}, wind to {w.angle_deg:.0f} deg"
            ax.set_title(title, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.colorbar(im, ax=axes[r, 4], fraction=0.046)
    fig.suptitle("|U| / U_in on test layouts (arrow: wind direction)", fontsize=10)
    for r, i in enumerate(idx):
        d = items[i][3].unit_vector()
        axes[r, 0].annotate("", xy=(457 + 250 * d[0], 457 + 250 * d[1]), xytext=(457, 457),
                            arrowprops=dict(arrowstyle="->", color="w", lw=2))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
