"""Plots: the learning curve from a run's TensorBoard logs, and trajectories over a wind map.

CLI: ``python -m trainer.plots --logdir runs/train [--out runs/train/learning_curve.png]`` reads every event file
under ``--logdir`` (resumed chunks included; the latest value per step wins), or the shipped per-iteration
log (``--logdir checkpoints/policy_train_log.jsonl``), and draws mean reward, the
success / collision / timeout rates, the curriculum phase (shaded) and the per-iteration wind wait.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim_server.outcomes import Outcome  # noqa: E402

TAGS = ("Train/mean_reward", *(o.metric_key for o in Outcome), "Curriculum/phase",
        "Curriculum/window_success_rate", "Wind/wait_s", "Perf/total_fps")
PATH_COLOURS: dict[str, str] = {Outcome.SUCCESS: "#ff2d95", Outcome.COLLISION: "red", Outcome.TIMEOUT: "orange",
                                Outcome.OUT_OF_BOUNDS: "purple"}    # a flown path over the wind map, by outcome
OUTCOME_COLOURS = {Outcome.SUCCESS: "tab:green", Outcome.COLLISION: "tab:red", Outcome.TIMEOUT: "tab:orange",
                   Outcome.OUT_OF_BOUNDS: "tab:purple"}
PHASE_COLOURS = {1: "#e8f1fb", 2: "#eaf7ea", 3: "#fdf1e4", 4: "#f3eafa"}


def read_scalars(logdir: str | Path, tags: tuple[str, ...] = TAGS) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{tag: (steps, values)} merged over all event files under ``logdir`` (sorted by step, last write wins)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(Path(logdir).rglob("events.out.tfevents.*"), key=lambda p: p.stat().st_mtime)
    if not files:
        raise FileNotFoundError(f"no TensorBoard event files under {logdir}; train first (python -m trainer.train)")
    merged: dict[str, dict[int, float]] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        available = set(acc.Tags().get("scalars", []))
        for tag in tags:
            if tag in available:
                d = merged.setdefault(tag, {})
                for ev in acc.Scalars(tag):
                    d[int(ev.step)] = float(ev.value)
    return {t: (np.array(sorted(d)), np.array([d[k] for k in sorted(d)])) for t, d in merged.items()}


JSONL_KEYS = {"mean_reward": "Train/mean_reward", **{f"{o.value}_rate": o.metric_key for o in Outcome},
              "phase": "Curriculum/phase",
              "window_success_rate": "Curriculum/window_success_rate", "wind_wait_s": "Wind/wait_s",
              "shield": "Safety/shield"}


def read_metrics_jsonl(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Same shape as ``read_scalars`` from the trainer's per-iteration log (``metrics.jsonl``, also shipped as
    ``checkpoints/policy_train_log.jsonl``); the last line of an iteration wins (resumed runs)."""
    rows: dict[int, dict] = {}
    import json
    for line in Path(path).read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            rows[int(d["iteration"])] = d
    out = {}
    for key, tag in JSONL_KEYS.items():
        pts = [(it, d[key]) for it, d in sorted(rows.items()) if d.get(key) is not None]
        if pts:
            out[tag] = (np.array([p[0] for p in pts]), np.array([float(p[1]) for p in pts]))
    return out


def _smooth(y: np.ndarray, k: int) -> np.ndarray:
    if len(y) < 2 or k <= 1:
        return y
    k = min(k, len(y))
    c = np.cumsum(np.insert(y, 0, 0.0))
    out = np.empty_like(y, dtype=float)
    for i in range(len(y)):
        lo = max(0, i - k + 1)
        out[i] = (c[i + 1] - c[lo]) / (i + 1 - lo)
    return out


def _shade_phases(ax: Any, s: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    if "Curriculum/phase" not in s:
        return
    steps, ph = s["Curriculum/phase"]
    start = 0
    for i in range(1, len(ph) + 1):
        if i == len(ph) or ph[i] != ph[start]:
            p = int(ph[start])
            ax.axvspan(steps[start], steps[i - 1] + 1, color=PHASE_COLOURS.get(p, "#eeeeee"), zorder=0)
            if ax.get_subplotspec().is_first_row():
                ax.text((steps[start] + steps[i - 1]) / 2, 1.02, f"P{p}", transform=ax.get_xaxis_transform(),
                        ha="center", fontsize=8)
            start = i


def imitation_iterations(logdir: str | Path) -> int:
    """DAgger iterations of the run behind ``logdir`` (from the checkpoint JSON beside it; 0 when unknown):
    ``X_train_log.jsonl`` -> ``X.json``, ``metrics.jsonl`` or a run directory -> ``latest.json``."""
    import json
    p = Path(logdir)
    cands = ([p.with_name(p.name.replace("_train_log.jsonl", ".json")), p.with_name("latest.json")]
             if p.suffix == ".jsonl" else [p / "latest.json"])
    for c in cands:
        if c.is_file() and c != p:
            cfg = json.loads(c.read_text()).get("train_config", {})
            return int(cfg.get("imitation", {}).get("iterations", 0))
    return 0


def learning_curve(logdir: str | Path, out: str | Path, smooth: int = 10) -> Path:
    """Write the learning-curve PNG from a run directory (TensorBoard events) or a ``.jsonl`` metrics log.
    A dashed line marks where DAgger hands over to PPO (``imitation_iterations``)."""
    s = read_metrics_jsonl(logdir) if str(logdir).endswith(".jsonl") else read_scalars(logdir)
    n_dagger = imitation_iterations(logdir)
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax = axes[0]
    _shade_phases(ax, s)
    if "Train/mean_reward" in s:
        x, y = s["Train/mean_reward"]
        ax.plot(x, y, color="#999999", lw=0.7)
        ax.plot(x, _smooth(y, smooth), color="k", lw=1.5, label="mean episode reward")
    ax.set_ylabel("reward")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right")
    ax = axes[1]
    _shade_phases(ax, s)
    for tag, col in ((o.metric_key, c) for o, c in OUTCOME_COLOURS.items()):
        if tag in s:
            x, y = s[tag]
            ax.plot(x, _smooth(y, smooth), color=col, label=tag.split("/")[1].replace("_rate", ""))
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel(f"rate (per iteration, {smooth}-it mean)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="center right", fontsize=8)
    ax = axes[2]
    _shade_phases(ax, s)
    if "Wind/wait_s" in s:
        x, y = s["Wind/wait_s"]
        ax.plot(x, y, color="tab:blue", lw=0.8, label="wind wait per iteration (s)")
    ax.set_ylabel("s")
    ax.set_xlabel("iteration")
    ax.legend(loc="upper right", fontsize=8)
    last = max((int(v[0][-1]) for v in s.values() if len(v[0])), default=0)
    if 0 < n_dagger <= last:
        for a in axes:
            a.axvline(n_dagger, color="k", ls="--", lw=1)
        axes[0].text(n_dagger, 0.03, " DAgger | PPO ", transform=axes[0].get_xaxis_transform(), ha="center",
                     fontsize=8, bbox={"fc": "white", "ec": "none"})
    if "Safety/shield" in s:      # the first iteration trained through the safety filter (trainer/shield.py)
        x, y = s["Safety/shield"]
        on = x[y > 0.5]
        if len(on) and on[0] > 0:
            for a in axes:
                a.axvline(on[0], color="tab:gray", ls=":", lw=1.2)
            axes[0].text(on[0], 0.10, " safety filter on ", transform=axes[0].get_xaxis_transform(),
                         ha="center", fontsize=8, bbox={"fc": "white", "ec": "none"})
    method = "DAgger warm start, then PPO" if 0 < n_dagger <= last else ("DAgger" if n_dagger else "PPO")
    fig.suptitle(f"WindSAR LSTM policy training: {method} ({Path(logdir)})")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


SPEED_SCALE_MS = 25.0
"""Top of the wind-speed colour scale of every trajectory plot (a 20 m/s inlet makes ~36 m/s jets: clipped)."""


def trajectory_plot(out: str | Path, buildings_m: np.ndarray, district_size_m: float,
                    paths_m: list[np.ndarray], outcomes: list[str], targets_m: list[np.ndarray],
                    ux: np.ndarray | None = None, uy: np.ndarray | None = None, title: str = "") -> Path:
    """Top view: wind speed map (|U|, m/s) + quiver, buildings, flown paths (x, y in m), start and target."""
    fig, ax = plt.subplots(figsize=(7.5, 7))
    L = district_size_m
    if ux is not None and uy is not None:
        speed = np.hypot(ux, uy)
        im = ax.imshow(speed, origin="lower", extent=(0, L, 0, L), cmap="viridis", interpolation="nearest",
                       vmin=0.0, vmax=SPEED_SCALE_MS)   # one scale for every plot, so that they compare
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03, label=f"|U| (m/s, scale 0-{SPEED_SCALE_MS:.0f})",
                     extend="max")
        n = ux.shape[0]
        step = max(1, n // 24)
        cc = (np.arange(n) + 0.5) * (L / n)
        X, Y = np.meshgrid(cc[::step], cc[::step])
        ax.quiver(X, Y, ux[::step, ::step], uy[::step, ::step], color="white", alpha=0.6, scale_units="xy",
                  angles="xy", scale=max(float(speed.max()), 1e-3) / (L / n * step) * 1.2, width=0.002)
    for b in np.asarray(buildings_m):
        ax.add_patch(plt.Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fc="#444444", ec="k", lw=0.5))
    for p, o, t in zip(paths_m, outcomes, targets_m):
        p = np.asarray(p)
        ax.plot(p[:, 0], p[:, 1], color=PATH_COLOURS.get(o, "white"), lw=1.6)
        ax.plot(p[0, 0], p[0, 1], "o", color="white", mec="k", ms=6)
        ax.plot(t[0], t[1], "*", color="#3399ff", mec="k", ms=13)
        ax.plot(p[-1, 0], p[-1, 1], "x", color=PATH_COLOURS.get(o, "white"), ms=8, mew=2)
    handles = [plt.Line2D([], [], color=c, lw=2, label=str(k)) for k, c in PATH_COLOURS.items() if k in outcomes]
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize=8)
    ax.set_xlim(0, L)
    ax.set_ylim(0, L)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Learning-curve PNG from a training run's TensorBoard logs.")
    ap.add_argument("--logdir", default="runs/train",
                    help="run directory (TensorBoard event files, searched recursively) or a metrics .jsonl "
                         "(e.g. checkpoints/policy_train_log.jsonl, the shipped training log)")
    ap.add_argument("--out", default="runs/learning_curve.png", help="PNG to write (results/ holds only the committed figures)")
    ap.add_argument("--smooth", type=int, default=10, help="moving-average window, iterations")
    args = ap.parse_args(argv)
    try:
        path = learning_curve(args.logdir, args.out, args.smooth)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
