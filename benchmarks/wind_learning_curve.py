"""How the surrogate's error falls with the number of CFD training layouts (a learning curve).

    python -m benchmarks.wind_learning_curve [--sizes 24 48 96] [--epochs 30] [--quick]
    python -m benchmarks.wind_learning_curve --recipe lowfi     # the v0.5/v0.6 class

Trains the shipped recipe (``wind_server.surrogate.train`` defaults: GroupNorm U-Net, base 12, relative-L2
loss, 8 symmetries, one-cycle AdamW) from scratch on nested random subsets of the training layouts (the split of
``wind_server.data.splits``), the same number of epochs for each size, and scores every run on the same
validation and test layouts under all 8 symmetries (velocity relative L2 over air cells; the validation best
selects the epoch). A power law ``err = a * N**b`` fitted to the test errors gives the error expected at 300
layouts (the data-set target) and the layouts that a 0.10 error would need if the trend held.

``--recipe lowfi`` trains the class of surrogates v0.5 / v0.6 instead: the same network with fidelity heads, the
139 steady districts of ``data/wind_steady_f16.npz`` x 8 symmetries beside each URANS subset (the same for
every size: only the OpenFOAM URANS layouts vary, nested as before) and the strong-zone loss; its runs live in
``runs/wind_learning_curve_lowfi/`` and its JSON is ``results/wind_learning_curve_lowfi.json``. ``--recipe
spectral``: the URANS recipe with global Fourier filter blocks after the decoder's levels 1 and 2
(``wind_server.surrogate.model.SpectralMix``, 12 modes), in ``runs/wind_learning_curve_spectral/``.

The case list is loaded once, so CFD cases finished while it runs do not enter it. Resumable: each size's run
lives in ``runs/wind_learning_curve/N<size>/`` and a finished one is not trained again. Writes
``results/wind_learning_curve.json`` (``test_rel_l2_by_layouts``, ``val_rel_l2_by_layouts``,
``train_rel_l2_by_layouts`` (each model on its own training layouts), ``power_law_exponent``, ``predicted_test_rel_l2_at_300``,
``layouts_for_test_rel_l2_0_10``) and a PNG beside it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class CurveConfig:
    sizes: tuple[int, ...] = (24, 48, 96)
    epochs: int = 30
    seed: int = 0
    threads: int = 1
    chunk_minutes: float = 30.0
    runs_dir: str = "runs/wind_learning_curve"
    recipe: str = "urans"             # "urans" (the URANS cases alone), "lowfi" or "spectral" (RECIPES)
    quick: bool = False
    target_layouts: int = 300
    target_rel_l2: float = 0.10


# recipe -> (TrainConfig overrides, ModelConfig overrides)
RECIPES: dict[str, tuple[dict, dict]] = {
    "urans": ({}, {}),
    "lowfi": ({"pseudo": "data/wind_steady_f16.npz", "pseudo_symmetries": 8, "loss": "rel_l2_strong"},
              {"fidelity_heads": True}),
    "spectral": ({}, {"spectral_levels": (1, 2), "spectral_modes": 12}),   # URANS only + global Fourier filters
}


def power_law(sizes: list[int], errors: list[float]) -> tuple[float, float]:
    """(a, b) of the least-squares fit of log(err) = log(a) + b log(N)."""
    if len(sizes) < 2:
        raise ValueError(f"a power-law fit needs >= 2 sizes, got {len(sizes)}")
    b, log_a = np.polyfit(np.log(np.asarray(sizes, float)), np.log(np.asarray(errors, float)), 1)
    return float(math.exp(log_a)), float(b)


def layouts_for(a: float, b: float, err: float) -> float:
    """N with a * N**b == err (inf when the curve does not fall)."""
    return float((err / a) ** (1.0 / b)) if b < 0 else float("inf")


def _score(ckpt: Path, cases: list, threads: int) -> float:
    """Mean velocity relative L2 of a checkpoint over ``cases`` x 8 symmetries."""
    import torch

    from wind_server.data.dataset import build_tensors
    from wind_server.surrogate.model import ModelConfig, SurrogateNet
    from wind_server.surrogate.train import evaluate

    torch.set_num_threads(threads)
    blob = torch.load(ckpt, weights_only=True)
    net = SurrogateNet(ModelConfig.from_json_dict(blob["model_config"]))
    net.load_state_dict(blob["state_dict"])
    x, y, air = build_tensors(cases, channels=net.net.cfg.channels)
    return float(evaluate(net, x, y, air).mean())


def run_size(n: int, cfg: CurveConfig, cases: list) -> dict:
    """Train (or resume, or reuse) the run on ``n`` layouts; returns its figures."""
    from wind_server.surrogate.model import ModelConfig
    from wind_server.surrogate.train import TrainConfig, train

    d = ROOT / cfg.runs_dir / f"N{n}"
    ckpt, state = d / "surrogate.pt", d / "state.pt"
    t_over, m_over = RECIPES[cfg.recipe]
    tcfg = TrainConfig(epochs=cfg.epochs, seed=cfg.seed, threads=cfg.threads, chunk_minutes=cfg.chunk_minutes,
                       train_layouts=n, **t_over)
    info_path = ckpt.with_suffix(".json")
    if info_path.is_file():
        old = json.loads(info_path.read_text())["train_config"]
        mine = asdict(tcfg)
        diff = {k: (old.get(k), mine[k]) for k in ("epochs", "seed", "train_layouts", "pseudo", "loss")
                if old.get(k, TrainConfig.__dataclass_fields__[k].default) != mine[k]}
        if diff:
            raise ValueError(f"{d} holds a run with other settings {diff} (saved, requested); delete the folder "
                             "or pass another --runs-dir")
    while True:
        done = info_path.is_file() and json.loads(info_path.read_text()).get("finished")
        if done:
            break
        train(tcfg, ModelConfig(**m_over), state.is_file(), ckpt, state, cases=cases)
    info = json.loads(info_path.read_text())
    hist = info["history"]
    best = min(hist, key=lambda h: h["val_rel_l2"])
    return {"layouts": n, "val_rel_l2": info["best_val_rel_l2"], "best_epoch": best["epoch"],
            "train_loss_at_best": best["loss"], "train_seconds": info["train_seconds"],
            "samples_per_epoch": info["samples_per_epoch"], "checkpoint": str(ckpt.relative_to(ROOT)),
            "train_cases": info["cases"]["train"]}


def plot(path: Path, rows: list[dict], a: float, b: float, cfg: CurveConfig) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["layouts"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.loglog(n, [r["test_rel_l2"] for r in rows], "o-", label="test (8 symmetries)")
    ax.loglog(n, [r["val_rel_l2"] for r in rows], "s--", label="validation (best epoch)")
    ax.loglog(n, [r["train_rel_l2"] for r in rows], "^:", label="its own training layouts (8 symmetries)")
    grid = np.geomspace(n.min(), max(cfg.target_layouts * 2, n.max()), 50)
    ax.loglog(grid, a * grid ** b, color="grey", lw=1, label=f"fit: {a:.2f} N^{b:.3f}")
    ax.axhline(cfg.target_rel_l2, color="red", lw=1, ls="--", label=f"target {cfg.target_rel_l2}")
    ax.axvline(cfg.target_layouts, color="black", lw=0.8, ls=":", label=f"{cfg.target_layouts} layouts")
    from matplotlib.ticker import NullFormatter, ScalarFormatter
    ticks = sorted(set([int(v) for v in n] + [cfg.target_layouts]))
    ax.set_xticks(ticks)
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_yticks([0.1, 0.2, 0.3, 0.4, 0.5])
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("CFD training layouts N")
    ax.set_ylabel("velocity relative L2")
    ax.set_title(f"surrogate learning curve, recipe {cfg.recipe} ({cfg.epochs} epochs each, from scratch)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.wind_learning_curve", description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(CurveConfig.sizes))
    ap.add_argument("--epochs", type=int, default=CurveConfig.epochs)
    ap.add_argument("--threads", type=int, default=CurveConfig.threads)
    ap.add_argument("--runs-dir", default=None, help="default runs/wind_learning_curve[_lowfi]")
    ap.add_argument("--recipe", choices=tuple(RECIPES), default=CurveConfig.recipe,
                    help="urans: the URANS cases alone; lowfi: + fidelity heads, 139 steady districts, strong-zone loss")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: sizes 2 4, 1 epoch, 4 test layouts, in runs/wind_learning_curve_quick/")
    ap.add_argument("--out", default=None, help="JSON path (default results/wind_learning_curve.json; with "
                                                "--quick the quick run's folder); the PNG goes beside it")
    a = ap.parse_args(argv)
    sizes = (2, 4) if a.quick else tuple(sorted(set(a.sizes)))
    suffix = "" if a.recipe == "urans" else f"_{a.recipe}"
    runs_dir = a.runs_dir or CurveConfig.runs_dir + suffix + ("_quick" if a.quick else "")
    cfg = CurveConfig(sizes=sizes, epochs=1 if a.quick else a.epochs, threads=a.threads, runs_dir=runs_dir,
                      recipe=a.recipe, quick=a.quick)
    if a.out is None:
        a.out = str(ROOT / (f"{runs_dir}/wind_learning_curve.json" if a.quick else
                            f"results/wind_learning_curve{suffix}.json"))
    if any(s < 1 for s in cfg.sizes) or cfg.epochs < 1:
        ap.error(f"--sizes must be >= 1 and --epochs >= 1, got {list(cfg.sizes)}, {cfg.epochs}")

    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases

    cases = load_all_cases()
    test = [c for c in cases if assign_split(c.layout_key) == "test"]
    n_train = len({c.layout_key for c in cases if assign_split(c.layout_key) == "train"})
    if cfg.quick:
        test = test[:4]
    if max(cfg.sizes) > n_train:
        ap.error(f"--sizes up to {max(cfg.sizes)} but the data set has {n_train} training layouts")
    rows = []
    for n in cfg.sizes:
        r = run_size(n, cfg, cases)
        r["test_rel_l2"] = _score(ROOT / r["checkpoint"], test, cfg.threads)
        trained = {tuple(x) for x in r.pop("train_cases")}          # the run's own list (its checkpoint JSON)
        r["train_rel_l2"] = _score(ROOT / r["checkpoint"], [c for c in cases if (c.name, c.wind.speed_ms) in trained],
                                   cfg.threads)
        rows.append(r)
        print(f"N={n:>4}  val {r['val_rel_l2']:.4f}  test {r['test_rel_l2']:.4f}  "
              f"train {r['train_rel_l2']:.4f}  ({r['train_seconds'] / 60:.1f} min)", flush=True)
    a_, b_ = power_law([r["layouts"] for r in rows], [r["test_rel_l2"] for r in rows])
    out = {"test_rel_l2_by_layouts": {str(r["layouts"]): r["test_rel_l2"] for r in rows},
           "val_rel_l2_by_layouts": {str(r["layouts"]): r["val_rel_l2"] for r in rows},
           "train_rel_l2_by_layouts": {str(r["layouts"]): r["train_rel_l2"] for r in rows},
           "power_law_prefactor": a_, "power_law_exponent": b_,
           "predicted_test_rel_l2_at_300": a_ * cfg.target_layouts ** b_,
           "layouts_for_test_rel_l2_0_10": layouts_for(a_, b_, cfg.target_rel_l2),
           "training_layouts_available": n_train, "test_layouts": len({c.layout_key for c in test}),
           "test_cases": len(test), "rows": rows, "config": asdict(cfg)}
    print(f"{'layouts':>8}{'train':>9}{'val':>9}{'test':>9}")
    for r in rows:
        print(f"{r['layouts']:>8}{r['train_rel_l2']:>9.4f}{r['val_rel_l2']:>9.4f}{r['test_rel_l2']:>9.4f}")
    print(f"fit: test rel L2 = {a_:.3f} N^{b_:.3f} -> {out['predicted_test_rel_l2_at_300']:.3f} at "
          f"{cfg.target_layouts} layouts; 0.10 would need ~{out['layouts_for_test_rel_l2_0_10']:.3g} layouts")
    out_path = Path(a.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=1))
    plot(out_path.with_suffix(".png"), rows, a_, b_, cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
