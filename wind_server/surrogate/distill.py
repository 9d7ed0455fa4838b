"""Pseudo-labelled districts for distilling a symmetry-averaged teacher into one fast surrogate.

Why: the shipped model is trained with the 8 symmetries of the square as augmentation but is not exactly
equivariant, so its 8 views of one case make partly independent errors. Averaging them (test-time augmentation,
"TTA8": predict in each of the 8 frames, map back, average) cut the validation relative L2 from 0.359 to 0.313
(measured, ``wind_server/surrogate/README.md``), but costs 8 forward passes. Random districts are free (only the
CFD label is expensive), so the teacher labels many of them and a single student network is trained on the
real CFD cases plus these (``python -m wind_server.surrogate.train --pseudo PATH``): one forward pass at inference.

    python -m wind_server.surrogate.distill --n 1500 [--teacher checkpoints/wind_surrogate.pt [MORE.pt ...]] \
        [--out runs/pseudo/pseudo_f16.npz] [--seed0 700000000]

Districts: ``protocol.layout.random_layout(seed0 + i)`` (the paper's generator, like every data set here), wind
direction uniform in [0, 360) from ``default_rng((seed0, i))``; none may equal a layout of the CFD data (checked).
Written with :func:`wind_server.data.store.save_store` (float16, ``source`` = "pseudo"); regenerable by the
command above (deterministic), so not committed (~40 MB for 1500).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence, cast

import numpy as np
import torch

from protocol.layout import Layout, WindCondition, random_layout
from wind_server.data.augment import (
    N_SYMMETRIES,
    inverse_symmetry,
    transform_layout,
    transform_scalar,
    transform_vector,
    transform_wind,
)
from wind_server.data.cases import Case, layout_key
from wind_server.geometry import solid_mask
from wind_server.surrogate.inference import DEFAULT_CHECKPOINT, Surrogate

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "runs" / "pseudo" / "pseudo_f16.npz"
SEED0 = 700_000_000
"""Layout seeds of pseudo districts: far from the CFD seeds (1000-2400) and the evaluation seeds (1e9 + ...)."""


def predict_tta(model: Surrogate, layout: Layout, wind: WindCondition,
                symmetries: Sequence[int] = tuple(range(N_SYMMETRIES))) -> np.ndarray:
    """(3, N, N) u_x/U_in, u_y/U_in, p/U_in^2 in the district frame: the model's prediction in each symmetry's
    frame, mapped back and averaged (one batch of ``len(symmetries)``)."""
    unit = WindCondition(wind.angle_deg, 1.0)
    lays = [transform_layout(layout, s) for s in symmetries]
    winds = [WindCondition(transform_wind(unit, s).angle_deg, 1.0) for s in symmetries]
    out, _ = model.predict_world_normalised(lays, winds)
    acc = np.zeros_like(out[0], dtype=np.float64)
    for k, s in enumerate(symmetries):
        inv = inverse_symmetry(s)
        ux, uy = transform_vector(out[k, 0], out[k, 1], inv)
        acc[0] += ux
        acc[1] += uy
        acc[2] += transform_scalar(out[k, 2], inv)
    acc /= len(symmetries)
    solid = solid_mask(layout, out.shape[-1])
    acc[:, solid > 0] = 0.0
    return acc.astype(np.float32)


def predict_ensemble_tta(models: Sequence[Surrogate], layout: Layout, wind: WindCondition) -> np.ndarray:
    """(3, N, N): the mean of :func:`predict_tta` over ``models`` (an ensemble of symmetry-averaged teachers)."""
    if not models:
        raise ValueError("predict_ensemble_tta needs at least one model")
    return (cast(np.ndarray, sum(predict_tta(m, layout, wind).astype(np.float64) for m in models))
            / len(models)).astype(np.float32)


def pseudo_cases(model: Surrogate | Sequence[Surrogate], n: int, seed0: int = SEED0,
                 exclude_keys: set[str] | None = None, progress: bool = True) -> list[Case]:
    """``n`` random districts labelled by :func:`predict_tta` of ``model`` (or the mean over several models:
    :func:`predict_ensemble_tta`), as ``Case`` objects (source "pseudo"). Raises ValueError if one equals a
    layout in ``exclude_keys`` (the CFD data's)."""
    from tqdm import tqdm
    models = [model] if isinstance(model, Surrogate) else list(model)
    cases = []
    for i in tqdm(range(n), desc="pseudo labels (TTA8)", unit="case", disable=not progress):
        seed = seed0 + i
        full = random_layout(seed)
        layout = Layout(buildings_m=full.buildings_m, district_size_m=full.district_size_m)   # 2D: no heights
        key = layout_key(layout)
        if exclude_keys and key in exclude_keys:
            raise ValueError(f"pseudo district of seed {seed} equals a CFD layout ({key}); choose another --seed0")
        angle = round(float(np.random.default_rng((seed0, i)).uniform(0.0, 360.0)), 3) % 360.0
        y = predict_ensemble_tta(models, layout, WindCondition(angle, 1.0))
        cases.append(Case(name=f"pseudo_{seed}", seed=seed, layout=layout, wind=WindCondition(angle, 1.0),
                          solid=solid_mask(layout, y.shape[-1]).astype(np.uint8), ux=y[0], uy=y[1], p=y[2],
                          source="pseudo"))
    return cases


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wind_server.surrogate.distill", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1500, help="pseudo-labelled districts")
    ap.add_argument("--teacher", type=Path, nargs="+", default=[DEFAULT_CHECKPOINT],
                    help="one checkpoint, or several: their symmetry-averaged predictions are averaged")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--seed0", type=int, default=SEED0)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    if a.n < 1:
        ap.error(f"--n must be >= 1, got {a.n}")
    for t in a.teacher:
        if not t.is_file():
            ap.error(f"--teacher {t}: no such checkpoint")
    from wind_server.data.store import load_all_cases, save_store
    torch.set_num_threads(a.threads)
    teachers = [Surrogate.load(t, threads=a.threads, precision="fp32") for t in a.teacher]   # full precision
    real = {c.layout_key for c in load_all_cases()}
    cases = pseudo_cases(teachers, a.n, a.seed0, real)
    save_store(cases, a.out)
    a.out.with_suffix(".json").write_text(json.dumps({
        "teacher": [str(t) for t in a.teacher], "n": a.n, "seed0": a.seed0, "symmetries": N_SYMMETRIES,
        "command": "python -m wind_server.surrogate.distill " + " ".join(argv if argv is not None else sys.argv[1:])},
        indent=1))
    print(json.dumps({"out": str(a.out), "cases": len(cases), "bytes": a.out.stat().st_size}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
