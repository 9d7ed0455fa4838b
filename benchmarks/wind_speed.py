"""Inference speed of the wind surrogate on this machine's CPU, beside OpenFOAM's cost per case.

    python -m benchmarks.wind_speed [--quick] [--checkpoint checkpoints/wind_surrogate.pt]

Times the network alone (prepared inputs) at batch 1 and 16 with 1 and 2 torch threads, plus the end-to-end
``Surrogate.predict`` (geometry inputs included) at batch 1, in float32 and, on CPUs with AMX, in the bf16
autocast that the service then runs by default (``precision``; ``precision_vs_fp32_rel_l2`` says how far its
outputs are from float32 on the same 16 districts). OpenFOAM seconds per case: the median ``wall_time``
in meta_json of the cases the project's generator made on this machine (data/cfd/openfoam-urans-128; falls back
to the shared set, noting it). Headline keys use 1 thread and the service's default precision: ``ms_per_case_b1``,
``ms_per_case_b16``, ``openfoam_s_per_case``, ``speedup_vs_openfoam`` = OpenFOAM s / surrogate b1 s.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class SpeedConfig:
    checkpoint: str = "checkpoints/wind_surrogate.pt"
    quick: bool = False
    repeats_b1: int = 40
    repeats_b16: int = 4
    warmup: int = 3
    seed: int = 0


def _time(fn, repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def openfoam_seconds() -> tuple[float, int, str]:
    from wind_server.data.cases import GENERATED_DIR, SHARED_DIR
    for d, label in ((GENERATED_DIR, "generated here (data/cfd/openfoam-urans-128)"),
                     (SHARED_DIR, "shared set (made on another 2-core machine)")):
        walls = []
        for f in sorted(d.glob("case_*.npz")) if d.is_dir() else []:
            with np.load(f) as z:
                w = json.loads(str(z["meta_json"])).get("wall_time")
            if w:
                walls.append(float(w))
        if walls:
            return float(np.median(walls)), len(walls), label
    return float("nan"), 0, "none found"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.wind_speed", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--checkpoint", default=SpeedConfig.checkpoint)
    ap.add_argument("--out", default=str(ROOT / "results" / "wind_speed.json"), help="JSON path")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="torch thread counts to time (the headline keys need 1)")
    a = ap.parse_args(argv)
    cfg = SpeedConfig(checkpoint=a.checkpoint, quick=a.quick, repeats_b1=10 if a.quick else 40,
                      repeats_b16=2 if a.quick else 4)
    threads = sorted(set(a.threads))
    if 1 not in threads or min(threads) < 1:
        ap.error(f"--threads must include 1 (the headline figures) and be >= 1, got {a.threads}")
    import torch

    from protocol.layout import WindCondition, random_layout
    from wind_server.surrogate.inference import Surrogate, resolve_precision

    ck = Path(cfg.checkpoint)
    ck = ck if ck.is_absolute() else ROOT / ck
    default = resolve_precision("auto")       # what the service runs on this machine
    precisions = ["fp32"] + (["bf16"] if default == "bf16" else [])
    rng = np.random.default_rng(cfg.seed)
    lays = [random_layout(int(s)) for s in rng.integers(10_000, 20_000, size=16)]
    winds = [WindCondition(float(a_), 5.0) for a_ in rng.uniform(0, 360, size=16)]
    by_prec: dict[str, dict[str, dict[str, float]]] = {}
    outs = {}
    for prec in precisions:
        model = Surrogate.load(ck, precision=prec)
        x16, air16 = model.prepare(lays, winds)
        x1, air1 = x16[:1].contiguous(), air16[:1].contiguous()
        outs[prec] = model.predict_normalised(x16, air16)
        rows = {}
        for th in threads:
            torch.set_num_threads(th)
            m = model                  # the closures below run at once, inside this iteration
            b1 = _time(lambda m=m: m.predict_normalised(x1, air1), cfg.repeats_b1, cfg.warmup) * 1e3  # noqa: B023
            b16 = _time(lambda m=m: m.predict_normalised(x16, air16), cfg.repeats_b16, 1) * 1e3 / 16  # noqa: B023
            e2e = _time(lambda m=m: m.predict(lays[:1], winds[:1]), cfg.repeats_b1 // 2, 1) * 1e3
            rows[str(th)] = {"ms_per_case_b1": b1, "ms_per_case_b16": b16, "ms_end_to_end_b1": e2e}
        torch.set_num_threads(1)
        by_prec[prec] = rows
    # bf16 against fp32 on the same 16 cases: relative L2 of the (u_x, u_y) outputs
    d = outs[precisions[-1]][:, :2] - outs["fp32"][:, :2]
    prec_rel_l2 = float(np.linalg.norm(d) / np.linalg.norm(outs["fp32"][:, :2]))
    head = by_prec[default]["1"]
    of_s, of_n, of_src = openfoam_seconds()
    out = {"ms_per_case_b1": head["ms_per_case_b1"], "ms_per_case_b16": head["ms_per_case_b16"],
           "openfoam_s_per_case": of_s, "speedup_vs_openfoam": of_s * 1e3 / head["ms_per_case_b1"],
           "speedup_vs_openfoam_end_to_end": of_s * 1e3 / head["ms_end_to_end_b1"],
           "precision": default, "fp32_ms_per_case_b1": by_prec["fp32"]["1"]["ms_per_case_b1"],
           "precision_vs_fp32_rel_l2": prec_rel_l2,
           "openfoam_cases_timed": of_n, "openfoam_source": of_src,
           "by_threads": by_prec[default], "by_precision": by_prec,
           "parameters": int(sum(p.numel() for p in model.net.parameters())),
           "config": asdict(cfg)}
    print(f"{'precision':>9}{'threads':>8}{'b1 ms/case':>12}{'b16 ms/case':>13}{'end-to-end b1 ms':>18}")
    for prec, rows in by_prec.items():
        for th, r in rows.items():
            print(f"{prec:>9}{th:>8}{r['ms_per_case_b1']:>12.2f}{r['ms_per_case_b16']:>13.2f}"
                  f"{r['ms_end_to_end_b1']:>18.2f}")
    print(f"service precision here: {default} (outputs {prec_rel_l2:.4f} rel. L2 from fp32); OpenFOAM {of_s:.1f} "
          f"s/case (median of {of_n}, {of_src}); speed-up x{out['speedup_vs_openfoam']:.0f} "
          f"(network, 1 thread, batch 1), x{out['speedup_vs_openfoam_end_to_end']:.0f} end to end")
    out_path = Path(a.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
