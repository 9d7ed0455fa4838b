"""The validation benchmark's figure: episodes flown in the OpenFOAM truth (left) and in the surrogate's
prediction of the same case (right), same start/target pairs; policy solid, planner dashed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from trainer.plots import PATH_COLOURS as COLOURS


def _rows(items: list, fields: dict, res: dict) -> list[tuple[Any, dict, dict]]:
    """(FlightCase, {field kind: WindField}, {(pilot, kind): [trajectory]}) for the cases that have trajectories."""
    rows = []
    e_of: dict[int, None] = {}
    for t in res["policy", "cfd"].trajectories:
        e_of.setdefault(t["env"], None)
    per_case = max(1, len(res["policy", "cfd"].records) // max(len(items), 1))
    cases = sorted({env // per_case for env in e_of})
    for k in cases:
        trajs = {key: [t for t in r.trajectories if t["env"] // per_case == k] for key, r in res.items()}
        rows.append((items[k][0], {fk: fields[fk][k] for fk in fields}, trajs))
    return rows


def validation_figure(path: Path, test_items: list, test_fields: dict, test_res: dict, man_items: list,
                      man_fields: dict, man_res: dict) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _rows(test_items, test_fields, test_res) + _rows(man_items, man_fields, man_res)
    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 5.2 * len(rows)), squeeze=False)
    for r, (fc, flds, trajs) in enumerate(rows):
        vmax = max(float(np.hypot(f.ux, f.uy).max()) for f in flds.values())
        L = fc.layout.district_size_m
        for c, fk in enumerate(("cfd", "surrogate")):
            ax = axes[r, c]
            f = flds[fk]
            im = ax.imshow(np.hypot(f.ux, f.uy), origin="lower", extent=(0, L, 0, L), cmap="viridis", vmin=0,
                           vmax=vmax, interpolation="nearest")
            for b in fc.layout.buildings_m:
                ax.add_patch(plt.Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fc="#444444", ec="k", lw=0.4))
            for pilot, ls in (("policy", "-"), ("expert", "--")):
                for t in trajs[pilot, fk]:
                    p = np.asarray(t["path"])
                    ax.plot(p[:, 0], p[:, 1], ls, color=COLOURS.get(t["outcome"], "white"), lw=1.5)
                    ax.plot(p[0, 0], p[0, 1], "o", color="white", mec="k", ms=5)
                    ax.plot(t["target"][0], t["target"][1], "*", color="#3399ff", mec="k", ms=12)
            d = np.array([np.cos(np.radians(fc.angle_deg)), np.sin(np.radians(fc.angle_deg))])
            ax.annotate("", xy=(L / 2 + 0.2 * L * d[0], L / 2 + 0.2 * L * d[1]), xytext=(L / 2, L / 2),
                        arrowprops=dict(arrowstyle="->", color="w", lw=2))
            title = "OpenFOAM truth" if fk == "cfd" else "surrogate prediction"
            ax.set_title(f"{fc.name}: {title}, wind to {fc.angle_deg:.0f} deg at {fc.speed_ms:g} m/s", fontsize=9)
            ax.set_xlim(0, L)
            ax.set_ylim(0, L)
            ax.set_aspect("equal")
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02, label="|U| (m/s)")
    handles = [plt.Line2D([], [], color=col, lw=2, label=k) for k, col in COLOURS.items()]
    handles += [plt.Line2D([], [], color="k", ls="-", label="policy"),
                plt.Line2D([], [], color="k", ls="--", label="planner")]
    fig.legend(handles=handles, loc="upper center", ncol=6, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
