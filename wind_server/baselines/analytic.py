"""Analytic "mathematical model" of the district wind: per-building wakes, front stagnation and corner speed-ups.

For building b (centre c, half sides hx, hy) and wind direction d = (cos t, sin t), e = (-sin t, cos t):
local coordinates s = (x - c).d (streamwise) and n = (x - c).e (crosswind); projected half-width
W = hx |sin t| + hy |cos t| and half-depth D = hx |cos t| + hy |sin t| (exact for any angle, not only the
parallel/perpendicular winds of the paper's earlier model). Per building, with a = max(s - D, 0):

* wake deficit (s > -D):  w = A exp(-(n / sigma)^2) / (1 + a / (lam W)),   sigma = W (1 + k a / W)
* front stagnation (s < -D):  f = F exp(-(n / W)^2) exp((s + D) / (phi W))
* corner speed-up (beside the building, |n| > W):  g = B exp(-((|n| - W) / (beta W))^2) exp(-(s / (D + W))^2)

The speed is  |U| = U_in (1 + sum_b g_b) prod_b (1 - w_b) (1 - f_b), clipped to [0, 2 U_in]; plus the bypass
stream along the district sides parallel to the wind (the 2D district blocks the flow, which squeezes past it):
a factor 1 + E (1 - |d.n_side|) exp(-dist_side / (delta L)). The direction is the free stream's; 0 in solid.
Fully vectorised over (buildings, cells): ~10 ms for 49 buildings on 128^2.

The constants are fitted to training cases by random search on the mean velocity relative L2:
``python -m wind_server.baselines.analytic fit`` writes ``analytic_params.json`` beside this file, which
DEFAULT_PARAMS loads (the dataclass defaults, hand-set, apply when the file is absent).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition, cell_centres_m
from protocol.schemas import WindField
from wind_server.geometry import solid_mask


@dataclass(frozen=True)
class AnalyticParams:
    A: float = 0.6        # wake deficit at the building's rear face
    lam: float = 3.0      # wake recovery length / W
    k: float = 0.15       # wake spreading rate
    F: float = 0.5        # front stagnation deficit
    phi: float = 0.5      # stagnation decay length / W
    B: float = 0.3        # corner speed-up
    beta: float = 0.5     # corner speed-up width / W
    E: float = 0.5        # side bypass speed-up
    delta: float = 0.03   # side bypass width / L


PARAMS_PATH = Path(__file__).with_name("analytic_params.json")


def load_params(path: Path = PARAMS_PATH) -> AnalyticParams:
    """The fitted constants (``fit`` command), or the hand-set defaults when no fit was saved."""
    if not path.is_file():
        return AnalyticParams()
    return AnalyticParams(**json.loads(path.read_text())["params"])


DEFAULT_PARAMS = load_params()


def speed_factor(layout: Layout, wind: WindCondition, n: int = DEFAULT_GRID_N,
                 params: AnalyticParams = DEFAULT_PARAMS) -> np.ndarray:
    """(n, n) float32 |U| / U_in before masking solid cells."""
    P = params
    L = layout.district_size_m
    c = cell_centres_m(n, L).astype(np.float32)
    X, Y = c[None, :], c[:, None]
    th = np.deg2rad(wind.angle_deg)
    ct, st = np.float32(np.cos(th)), np.float32(np.sin(th))
    fac = np.ones((n, n), dtype=np.float32)
    b = layout.buildings_m.astype(np.float32)
    if b.shape[0]:
        cx, cy = (0.5 * (b[:, 0] + b[:, 2]))[:, None, None], (0.5 * (b[:, 1] + b[:, 3]))[:, None, None]
        hx, hy = (0.5 * (b[:, 2] - b[:, 0]))[:, None, None], (0.5 * (b[:, 3] - b[:, 1]))[:, None, None]
        W = hx * abs(st) + hy * abs(ct)
        D = hx * abs(ct) + hy * abs(st)
        s = (X - cx) * ct + (Y - cy) * st
        nn_ = -(X - cx) * st + (Y - cy) * ct
        a = np.maximum(s - D, 0.0)
        sigma = W * (1.0 + P.k * a / W)
        wake = np.where(s > -D, P.A * np.exp(-(nn_ / sigma) ** 2) / (1.0 + a / (P.lam * W)), 0.0)
        front = np.where(s < -D, P.F * np.exp(-(nn_ / W) ** 2) * np.exp(np.minimum(s + D, 0.0) / (P.phi * W)), 0.0)
        an = np.abs(nn_)
        corner = np.where(an > W, P.B * np.exp(-((an - W) / (P.beta * W)) ** 2) * np.exp(-(s / (D + W)) ** 2), 0.0)
        keep = np.clip((1.0 - wake) * (1.0 - front), 0.0, 1.0)
        fac = (1.0 + corner.sum(axis=0)) * np.prod(keep, axis=0)
    for dist, nrm in ((X, (-1, 0)), (L - X, (1, 0)), (Y, (0, -1)), (L - Y, (0, 1))):
        para = 1.0 - abs(ct * nrm[0] + st * nrm[1])
        fac = fac * (1.0 + P.E * para * np.exp(-dist / (P.delta * L)))
    return np.clip(fac, 0.0, 2.0).astype(np.float32)


def analytic_field(layout: Layout, wind: WindCondition, n: int = DEFAULT_GRID_N,
                   params: AnalyticParams = DEFAULT_PARAMS) -> WindField:
    """The analytic wind field (m/s, [iy, ix], 0 in solid cells); model "analytic"."""
    t0 = time.perf_counter()
    fac = speed_factor(layout, wind, n, params) * (solid_mask(layout, n) == 0)
    u = wind.velocity_ms()
    return WindField(ux=(fac * u[0]).astype(np.float32), uy=(fac * u[1]).astype(np.float32),
                     dx_m=layout.district_size_m / n, p=None, wind=wind, model="analytic",
                     compute_ms=(time.perf_counter() - t0) * 1e3)


def rel_l2(field_ux: np.ndarray, field_uy: np.ndarray, ux: np.ndarray, uy: np.ndarray, air: np.ndarray) -> float:
    """Relative L2 of a velocity field against the truth over air cells."""
    e = np.hypot(field_ux - ux, field_uy - uy)[air]
    return float(np.linalg.norm(e) / max(float(np.linalg.norm(np.hypot(ux, uy)[air])), 1e-12))


def fit(cases: list, iters: int = 300, seed: int = 0) -> tuple[AnalyticParams, float]:
    """Random search (log-normal perturbations around the best so far) of the parameters on ``cases``
    (``wind_server.data.cases.Case``, fields in U/U_in); returns the best parameters and their mean rel L2."""
    from tqdm import tqdm
    rng = np.random.default_rng(seed)

    def score(p: AnalyticParams) -> float:
        errs = []
        for c in cases:
            f = speed_factor(c.layout, WindCondition(c.wind.angle_deg, 1.0), c.solid.shape[0], p)
            d = WindCondition(c.wind.angle_deg, 1.0).unit_vector()
            errs.append(rel_l2(f * d[0], f * d[1], c.ux, c.uy, c.solid == 0))
        return float(np.mean(errs))

    best, best_s = DEFAULT_PARAMS, score(DEFAULT_PARAMS)
    names = [f.name for f in fields(AnalyticParams)]
    for i in tqdm(range(iters), desc="fit analytic", unit="trial"):
        scale = 0.5 if i < iters // 2 else 0.2
        cand = replace(best, **{k: float(getattr(best, k) * np.exp(rng.normal(0, scale)))
                                for k in names if rng.random() < 0.5})
        if cand.A >= 1.0 or cand.F >= 1.0:
            continue
        sc = score(cand)
        if sc < best_s:
            best, best_s = cand, sc
    return best, best_s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wind_server.baselines.analytic",
                                 description="fit the analytic model's constants on the training layouts")
    ap.add_argument("command", choices=["fit"])
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--cases", type=int, default=12, help="training cases used (first N)")
    a = ap.parse_args(argv)
    from wind_server.data.splits import assign_split
    from wind_server.data.store import load_all_cases
    train = [c for c in load_all_cases() if assign_split(c.layout_key) == "train"][:a.cases]
    p, s = fit(train, a.iters)
    res = {"params": asdict(p), "train_rel_l2_mean": s, "cases": [c.name for c in train], "iters": a.iters}
    PARAMS_PATH.write_text(json.dumps(res, indent=1))
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
