"""Fig. 12's figure: the two runs' learning curves (mean reward, success per iteration, phases shaded) and each
pilot's success in the OpenFOAM truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

COLOURS = {"analytic": "#1f77b4", "surrogate": "#d62728"}


def _smooth(y: np.ndarray, k: int = 10) -> np.ndarray:
    if y.size < k:
        return y
    return np.convolve(np.nan_to_num(y, nan=np.nanmean(y)), np.ones(k) / k, mode="valid")


def fig12_figure(path: Path, curves: dict[str, list[dict[str, Any]]], flights: dict[str, Any]) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    for model, rows in curves.items():
        if not rows:
            continue
        it = np.array([r["iteration"] for r in rows])
        for ax, key in ((axes[0], "mean_reward"), (axes[1], "window_success_rate")):
            y = np.array([np.nan if r.get(key) is None else r[key] for r in rows], dtype=float)
            ys = _smooth(y)
            ax.plot(it[len(it) - len(ys):], ys, color=COLOURS[model], label=f"{model} wind")
        phases = np.array([r["phase"] for r in rows])
        for ph in (3, 4):
            hit = np.flatnonzero(phases >= ph)
            if hit.size:
                for ax in axes[:2]:
                    ax.axvline(it[hit[0]], color="grey", ls=":", lw=1)
                    ax.text(it[hit[0]], ax.get_ylim()[1], f" phase {ph}", va="top", fontsize=8, color="grey")
    axes[0].set(title="mean episode reward (10-iteration mean)", xlabel="iteration", ylabel="reward")
    axes[1].set(title="success over the curriculum window", xlabel="iteration", ylabel="success rate")
    for ax in axes[:2]:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    names = [k for k, v in flights.items() if isinstance(v, dict) and "success_cfd" in v]
    x = np.arange(len(names))
    axes[2].bar(x - 0.2, [flights[n]["success_cfd"] for n in names], 0.4, label="test layouts (OpenFOAM)",
                color="#555555")
    axes[2].bar(x + 0.2, [flights[n]["manhattan_success_cfd"] for n in names], 0.4, label="Manhattan (OpenFOAM)",
                color="#bbbbbb")
    axes[2].set_xticks(x, [n.replace("_", "\n") for n in names], fontsize=8)
    ci = flights.get("surrogate_minus_analytic_success_cfd_ci95", [np.nan, np.nan])
    axes[2].set(title=f"success in OpenFOAM wind; surrogate - analytic = "
                      f"{flights.get('surrogate_minus_analytic_success_cfd', np.nan):+.3f} "
                      f"[{ci[0]:+.3f}, {ci[1]:+.3f}]", ylim=(0, 1))
    axes[2].title.set_fontsize(9)
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
