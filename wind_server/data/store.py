"""The compact, committed copy of the training data: ``data/wind_dataset_f16.npz``.

Holds, for every case: ``ux``, ``uy`` (U / U_in), ``p`` (p / U_in^2) as float16 (M, N, N) [iy, ix]; ``solid``
bit-packed uint8; ``angle_deg``, ``speed_ms``, ``wall_time_s`` (float64, M); ``names`` and ``layouts`` (the layout
JSON in metres) as unicode arrays. float16 keeps ~3 significant digits: 1e-3 U_in, below the 1 % statistical
noise of the CFD time-mean.

Rebuild it from the case folders (the shared set and data/cfd/openfoam-urans-128)::

    python -m wind_server.data.store build            # writes data/wind_dataset_f16.npz
    python -m wind_server.data.store reynolds         # U/U_in across speeds, for layouts solved at several speeds

:func:`load_all_cases` is what training uses: the store plus every case in the folders that exist here (folder
copies win), deduplicated by (layout, angle, speed). It works in a clone without ../shared.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from protocol.layout import Layout, WindCondition
from wind_server.data.cases import GENERATED_DIR, SHARED_DIR, Case, load_cases

STORE_PATH = Path(__file__).resolve().parents[2] / "data" / "wind_dataset_f16.npz"


def save_store(cases: list[Case], path: Path = STORE_PATH) -> Path:
    if not cases:
        raise ValueError("no cases to store: the case folders are empty or missing")
    fids = sorted({c.fidelity for c in cases})
    if len(fids) > 1:
        raise ValueError(f"cases of several fidelities {fids}: never mix recipes in one store; build one store per "
                         "fidelity (--dirs of that fidelity's case folder, --out its own file)")
    n = cases[0].solid.shape[0]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(
        tmp,
        ux=np.stack([c.ux for c in cases]).astype(np.float16),
        uy=np.stack([c.uy for c in cases]).astype(np.float16),
        p=np.stack([c.p for c in cases]).astype(np.float16),
        solid=np.packbits(np.stack([c.solid for c in cases]).astype(bool), axis=-1),
        n=np.int64(n),
        angle_deg=np.array([c.wind.angle_deg for c in cases]),
        speed_ms=np.array([c.wind.speed_ms for c in cases]),
        wall_time_s=np.array([c.wall_time_s for c in cases]),
        seeds=np.array([c.seed for c in cases], dtype=np.int64),
        names=np.array([c.name for c in cases]),
        sources=np.array([c.source for c in cases]),
        layouts=np.array([json.dumps(c.layout.to_json_dict()) for c in cases]),
        fidelity=np.array(fids[0]),
    )
    tmp.replace(path)
    return path


def load_store(path: Path = STORE_PATH) -> list[Case]:
    """The cases in the compact store (float16 fields widened to float32); [] when the file is absent."""
    if not path.exists():
        return []
    with np.load(path, allow_pickle=False) as d:
        arr = {k: d[k] for k in d.files}     # each d[key] decompresses the whole member: read every one once
    n = int(arr["n"])
    fidelity = str(arr["fidelity"]) if "fidelity" in arr else "urans"   # stores written before it: URANS only
    solid = np.unpackbits(arr["solid"], axis=-1, count=n).astype(np.uint8)
    out = []
    for i in range(len(arr["names"])):
        layout, _ = Layout.from_json_dict(json.loads(str(arr["layouts"][i])))
        out.append(Case(name=str(arr["names"][i]), seed=int(arr["seeds"][i]), layout=layout,
                        wind=WindCondition(float(arr["angle_deg"][i]), float(arr["speed_ms"][i])),
                        solid=solid[i], ux=arr["ux"][i].astype(np.float32), uy=arr["uy"][i].astype(np.float32),
                        p=arr["p"][i].astype(np.float32), source=f"store:{arr['sources'][i]}",
                        wall_time_s=float(arr["wall_time_s"][i]), fidelity=fidelity))
    return out


def case_id(c: Case) -> tuple:
    """A case's identity across folders and stores: (layout key, inlet angle, inlet speed), rounded to 1e-3."""
    return (c.layout_key, round(c.wind.angle_deg, 3), round(c.wind.speed_ms, 3))


def load_all_cases(dirs: list[Path] | None = None, store: Path | None = STORE_PATH) -> list[Case]:
    """Folder cases (shared + generated, when present) plus store cases not among them, sorted by name."""
    folder = load_cases(dirs)
    seen = {case_id(c) for c in folder}
    extra = [c for c in (load_store(store) if store is not None else []) if case_id(c) not in seen]
    cases = sorted(folder + extra, key=lambda c: (c.name, c.wind.speed_ms))
    low = [c.name for c in cases if c.fidelity != "urans"]
    if dirs is None and low:
        raise ValueError(f"{len(low)} low-fidelity cases (e.g. {low[0]}) among the URANS ground truth; keep them "
                         "in their own folder and store (wind_server/surrogate/README.md)")
    if not cases:
        raise FileNotFoundError(f"no wind cases found: neither {STORE_PATH} nor case folders "
                                f"{SHARED_DIR}, {GENERATED_DIR}; run the CFD generator or restore the store")
    return cases


def reynolds_check(cases: list[Case]) -> list[dict]:
    """Relative L2 of U/U_in (air cells) between speeds, for every (layout, angle) with several speeds."""
    groups: dict[tuple, list[Case]] = {}
    for c in cases:
        groups.setdefault((c.layout_key, round(c.wind.angle_deg, 3)), []).append(c)
    rows = []
    for g in groups.values():
        if len(g) < 2:
            continue
        ref = min(g, key=lambda c: abs(c.wind.speed_ms - 5.0))
        air = ref.solid == 0
        for c in g:
            if c is ref:
                continue
            du = np.hypot(c.ux - ref.ux, c.uy - ref.uy)[air]
            rel = float(np.linalg.norm(du) / np.linalg.norm(np.hypot(ref.ux, ref.uy)[air]))
            pa, pb = ref.p[air] - ref.p[air].mean(), c.p[air] - c.p[air].mean()
            rel_p = float(np.linalg.norm(pa - pb) / max(float(np.linalg.norm(pa)), 1e-12))
            rows.append({"case": c.name, "angle_deg": c.wind.angle_deg, "speed_ms": c.wind.speed_ms,
                         "ref_speed_ms": ref.wind.speed_ms, "rel_l2_u_over_uin": rel,
                         "rel_l2_p_over_uin2_mean_removed": rel_p})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wind_server.data.store", description=__doc__.split("\n")[0])
    ap.add_argument("command", choices=["build", "reynolds", "info"])
    ap.add_argument("--dirs", nargs="*", type=Path, default=None, help="case folders (default: shared + generated)")
    ap.add_argument("--out", type=Path, default=STORE_PATH)
    ap.add_argument("--exclude", type=Path, default=None,
                    help="build: leave out the cases held in this store (e.g. a frozen training store)")
    ap.add_argument("--json", type=Path, default=None, help="reynolds: also write the rows to this JSON file")
    args = ap.parse_args(argv)
    if args.command == "build":
        cases = load_all_cases(args.dirs, store=args.out)
        if args.exclude is not None:   # e.g. the labels a shipped model was trained on, kept frozen
            used = {case_id(c) for c in load_store(args.exclude)}
            cases = [c for c in cases if case_id(c) not in used]
        path = save_store(cases, args.out)
        print(json.dumps({"cases": len(cases), "path": str(path), "bytes": path.stat().st_size}))
    elif args.command == "reynolds":
        rows = reynolds_check(load_all_cases(args.dirs, store=args.out))
        res = {"pairs": len(rows), "rows": rows, "dirs": [str(d) for d in (args.dirs or [])]}
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(res, indent=1))
        print(json.dumps(res))
    else:
        cases = load_store(args.out)
        print(json.dumps({"cases": len(cases), "path": str(args.out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
