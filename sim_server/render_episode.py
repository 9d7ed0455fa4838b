"""Picture of one episode (paper Figs. 8-10): the district over its wind speed map, the drone's path, and the
3D boxes the drone perceives at a few points along it.

    python -m sim_server.render_episode --out results/sim_episode.png \\
        [--case data/cfd/openfoam-urans-128/case_0002000.npz --wind-scale 3] \\
        [--layout FILE.json --wind-field FILE.npz] [--perception oracle|camera] [--seed S]

``--case`` takes an OpenFOAM case npz (``layout_json`` + ``Ux``/``Uy``); ``--wind-scale`` multiplies its field
(the shared cases have a 5 m/s inlet; a linear scaling is an approximation used only to show strong-wind zones).
Without a case or field, a random layout (``--seed``) in a uniform wind is used. The drone is flown by a scripted
goal-seeking controller with repulsion from the perceived boxes (NOT a learned policy; use trainer.evaluate for
that). Writes the PNG and a JSON beside it (config, outcome).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from protocol.layout import Layout, WindCondition
from protocol.schemas import WindField
from sim_server.config import PerceptionConfig, SimConfig, TaskConfig
from sim_server.core import OUTCOME_FLAGS, DistrictCore
from sim_server.wind import FieldFileWind, UniformWind, WindSource


class ScriptedPilot:
    """Goal seeking with repulsion from the perceived boxes; when no progress is made for ``patience`` steps it
    detours sideways (alternating sides) for as long. Not a learned policy: only for pictures and smoke tests."""

    def __init__(self, patience: int = 25) -> None:
        self.patience = patience
        self.best = np.inf
        self.since = 0
        self.detour = 0
        self.side = 1.0

    def __call__(self, core: DistrictCore, i: int = 0) -> np.ndarray:
        dis = float(np.linalg.norm(core.target[i] - core.pos[i]))
        if dis < self.best - 5.0:
            self.best, self.since = dis, 0
        else:
            self.since += 1
        if self.since > self.patience and self.detour == 0:
            self.detour, self.side, self.since = self.patience, -self.side, 0
        a = scripted_action(core, i)
        if self.detour > 0:
            self.detour -= 1
            d = core.target[i, :2] - core.pos[i, :2]
            perp = self.side * np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-6)
            a[:2] = 0.3 * a[:2] + perp
            a[:2] /= max(1.0, float(np.linalg.norm(a[:2])))
        return a


def scripted_action(core: DistrictCore, i: int = 0, influence_m: float = 70.0) -> np.ndarray:
    """Unit step towards the target plus repulsion (and a sideways slide) from the perceived boxes."""
    pos, tgt = core.pos[i], core.target[i]
    d = tgt - pos
    a = d / max(np.linalg.norm(d), 1e-6)
    if core.last_boxes is not None:
        _, verts, ok = core.last_boxes
        for k in np.nonzero(ok[i])[0]:
            v = verts[i, k]
            lo, hi = v[:, :2].min(0), v[:, :2].max(0)
            near = np.clip(pos[:2], lo, hi)
            off = pos[:2] - near
            dist = max(float(np.linalg.norm(off)), 1e-3)
            if dist < influence_m:
                push = off / dist * (influence_m / dist - 1.0)
                side = np.array([-off[1], off[0]]) / dist
                if side @ d[:2] < 0:
                    side = -side
                a[:2] += 0.8 * push + 0.6 * side * min(1.0, influence_m / dist - 1.0)
    n = np.linalg.norm(a[:2])
    if n > 1:
        a[:2] /= n
    # wanted ground velocity (slower near boxes) minus the wind estimate (the drift observation) -> airspeed command
    v_top = core.cfg.drone.top_airspeed_ms
    slow = 0.6 if core.last_boxes is not None and near_any(core, i, 40.0) else 0.9
    a[:2] = (a[:2] * slow * v_top - core.drift[i, :2]) / v_top
    n = np.linalg.norm(a[:2])
    if n > 1:
        a[:2] /= n
    return a


def near_any(core: DistrictCore, i: int, radius_m: float) -> bool:
    if core.last_boxes is None:
        raise RuntimeError("near_any: call core.perceive() (or step) first: no boxes perceived yet")
    _, verts, ok = core.last_boxes
    for k in np.nonzero(ok[i])[0]:
        lo, hi = verts[i, k, :, :2].min(0), verts[i, k, :, :2].max(0)
        if np.linalg.norm(core.pos[i, :2] - np.clip(core.pos[i, :2], lo, hi)) < radius_m:
            return True
    return False


DEFAULT_CASE = Path(__file__).resolve().parents[1] / "data/cfd/openfoam-urans-128/case_0002000.npz"  # committed


def _setup(args: argparse.Namespace) -> tuple[SimConfig, WindSource, str, list[Layout] | None]:
    """(config, wind source, what is flown, the case's layout for the env or None)."""
    if args.layout or args.case in ("", "none"):
        args.case = None
    if args.case:
        with np.load(args.case, allow_pickle=False) as z:
            layout, _ = Layout.from_json_dict(json.loads(str(z["layout_json"])))
            meta = json.loads(str(z["meta_json"])) if "meta_json" in z.files else {}
            ux, uy = z["Ux"].astype(np.float32), z["Uy"].astype(np.float32)
        wind = WindCondition(float(meta.get("angle_deg", 0.0)), float(meta.get("speed_ms", 5.0)) * args.wind_scale)
        field = WindField(ux=ux * args.wind_scale, uy=uy * args.wind_scale, dx_m=layout.district_size_m / ux.shape[0],
                          wind=wind, model="openfoam")
        if layout.heights_m is None:
            layout = Layout(layout.buildings_m, 61.0 + (np.arange(layout.n_buildings) * 37 % 61), layout.district_size_m)
        return SimConfig(num_envs=1, seed=args.seed), FieldFileWind(field), f"case {args.case}", [layout]
    if args.layout:
        src = FieldFileWind(args.wind_field) if args.wind_field else UniformWind()
        return SimConfig(num_envs=1, seed=args.seed, layout_file=args.layout), src, f"layout {args.layout}", None
    return SimConfig(num_envs=1, seed=args.seed), UniformWind(), f"random layout, seed {args.seed}", None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Render one simulated episode to a PNG (paper Figs. 8-10).")
    ap.add_argument("--out", default="results/sim_episode.png")
    ap.add_argument("--case", default=str(DEFAULT_CASE) if DEFAULT_CASE.is_file() else None,
                    help=f"OpenFOAM case npz with layout_json, Ux, Uy (default {DEFAULT_CASE} when present)")
    ap.add_argument("--wind-scale", type=float, default=2.5, help="factor on the case's field (default 2.5)")
    ap.add_argument("--layout", help="layout JSON (DESIGN.md format)")
    ap.add_argument("--wind-field", help="npz with Ux, Uy, dx_m for --layout")
    ap.add_argument("--perception", choices=("oracle", "camera"), default="camera")
    ap.add_argument("--seed", type=int, default=3, help="spawn/target draw (default 3: a successful scripted "
                    "flight on the default case; the heuristic pilot crashes or times out on some seeds)")
    ap.add_argument("--max-s", type=float, default=240.0)
    ap.add_argument("--snapshots", type=int, default=4)
    args = ap.parse_args(argv)
    if args.wind_field and not args.layout:
        print("render_episode: --wind-field needs --layout (the field's district)", file=sys.stderr)
        return 2
    try:
        cfg, source, what, layouts = _setup(args)
        cfg = replace(cfg, perception=PerceptionConfig(mode=args.perception),
                      task=TaskConfig(wind_mode="random", speed_range_ms=(8.0, 14.0), max_episode_s=args.max_s))
        core = DistrictCore(cfg, wind=source, layouts=layouts)
    except (OSError, ValueError, KeyError) as e:
        print(f"render_episode: cannot load the input: {e}", file=sys.stderr)
        return 2
    try:
        core.reset([0])
        path = [core.pos[0].copy()]
        snaps: list[tuple[np.ndarray, float, np.ndarray, np.ndarray]] = []
        info: dict[str, np.ndarray] = {}
        core.perceive()
        n_max = cfg.max_episode_steps()
        every = max(1, int(n_max / 40))
        pilot = ScriptedPilot()
        for t in range(n_max):
            if t % every == 0 and len(snaps) < 64 and core.last_boxes is not None:
                boxes = core.last_boxes
                snaps.append((core.pos[0].copy(), float(core.yaw[0]), boxes[1][0].copy(), boxes[2][0].copy()))
            _, term, trunc, info = core.step(pilot(core)[None])
            path.append(core.pos[0].copy())
            core.perceive()
            if term[0] or trunc[0]:
                break
        outcome = next((o.value for o, flag in OUTCOME_FLAGS.items() if info[flag][0]), "running")
        _plot(core, np.array(path), snaps, args, what, outcome)
        meta = {"outcome": outcome, "steps": len(path) - 1, "time_s": (len(path) - 1) * cfg.dt_control_s,
                "input": what, "wind": asdict(core.winds[0]) if core.winds[0] else None,
                "controller": "scripted goal seeking + box repulsion", "config": asdict(cfg),
                "episode_reward_terms": {k: float(v[0]) for k, v in core.ep_terms.items()}}
        Path(args.out).with_suffix(".json").write_text(json.dumps(meta, indent=2, default=str))
        print(json.dumps({"out": args.out, "outcome": outcome, "time_s": meta["time_s"]}))
    finally:
        core.close()
    return 0


def _plot(core: DistrictCore, path: np.ndarray, snaps: list, args: argparse.Namespace, what: str,
          outcome: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    L = float(core.size_m[0])
    fig, ax = plt.subplots(figsize=(9, 8))
    g = core.grid
    speed = np.hypot(g.ux[0], g.uy[0])
    im = ax.imshow(speed, origin="lower", extent=(0, L, 0, L), cmap="viridis", vmin=0)
    fig.colorbar(im, ax=ax, label="wind speed |U| (m/s)", shrink=0.8)
    ax.contour(np.linspace(0, L, g.g), np.linspace(0, L, g.g), speed, levels=[core.strong_thr], colors="orange",
               linewidths=0.8)
    step = max(1, g.g // 24)
    c = (np.arange(0, g.g, step) + 0.5) * (L / g.g)
    ax.quiver(c, c, g.ux[0][::step, ::step], g.uy[0][::step, ::step], color="white", alpha=0.6, width=0.002)
    for (x0, y0, x1, y1) in core.rects[0, core.valid[0]]:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="0.55", edgecolor="0.2", lw=0.5))
    ax.plot(path[:, 0], path[:, 1], color="magenta", lw=2, label="drone path")
    ax.plot(*core.start[0, :2], "o", color="lime", ms=9, label="start")
    ax.plot(*core.target[0, :2], "o", color="deepskyblue", ms=11, label="target")
    pick: list[int] = (np.linspace(0, len(snaps) - 1, min(args.snapshots, len(snaps))).round().astype(int).tolist()
                       if snaps else [])
    half = np.deg2rad(core.cfg.perception.hfov_deg) / 2
    rng_m = 120.0
    for j, k in enumerate(pick):
        pos, yaw, verts, ok = snaps[k]
        for s in (-half, half):
            ax.plot([pos[0], pos[0] + rng_m * np.cos(yaw + s)], [pos[1], pos[1] + rng_m * np.sin(yaw + s)],
                    color="red", lw=0.7, ls=":")
        for b in np.nonzero(ok)[0]:
            lo, hi = verts[b, :, :2].min(0), verts[b, :, :2].max(0)
            ax.add_patch(Rectangle(lo, *(hi - lo), fill=False, edgecolor="red", lw=1.5,
                                   label="perceived 3D boxes (footprints)" if (j == 0 and b == 0) else None))
        ax.plot(*pos[:2], "s", color="red", ms=5)
    ax.set_xlim(0, L)
    ax.set_ylim(0, L)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    w = core.winds[0] or WindCondition(0.0, 0.0)
    ax.set_title(f"WindSAR episode ({what}; {core.cfg.perception.mode} perception)\n"
                 f"inlet {w.speed_ms:.1f} m/s towards {w.angle_deg:.0f} deg; orange: strong wind "
                 f"(>= {core.strong_thr:.1f} m/s); outcome: {outcome}", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
