"""Batch wind prediction: ``python -m wind_server.predict IN_DIR OUT_DIR [--checkpoint PATH]`` (docs/DESIGN.md).

For every ``IN_DIR/NAME.json`` (a layout with ``wind``, the DESIGN.md format) writes ``OUT_DIR/NAME.npz`` with
``Ux``, ``Uy`` (float32, N x N, [iy, ix], m/s, district frame), ``p`` (m^2/s^2) and ``dx_m``. Prints one JSON
line at the end, ``{"cases": n, "ms_per_case": t}`` (network time only, excluding start-up and input
preparation); progress on stderr. Every input is validated before anything is computed: bad input exits with
status 2 and a one-line reason naming the file and field.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from protocol.layout import LayoutError, load_layout_file

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "wind_surrogate.pt"


def _fail(msg: str) -> int:
    print(f"wind_server.predict: error: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wind_server.predict", description=__doc__.split("\n")[0])
    ap.add_argument("in_dir", type=Path, help="folder of NAME.json layouts, each with a wind condition")
    ap.add_argument("out_dir", type=Path, help="folder for NAME.npz outputs (created)")
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                    help="surrogate arithmetic: auto = bf16 on CPUs with AMX, else fp32")
    a = ap.parse_args(argv)
    if not a.in_dir.is_dir():
        return _fail(f"IN_DIR {a.in_dir} is not a folder")
    files = sorted(a.in_dir.glob("*.json"))
    if not files:
        return _fail(f"IN_DIR {a.in_dir} holds no *.json layout files")
    if a.batch_size < 1:
        return _fail(f"--batch-size must be >= 1, got {a.batch_size}")
    cases = []
    for f in files:
        try:
            layout, wind = load_layout_file(f)
        except LayoutError as e:
            return _fail(str(e))
        if wind is None:
            return _fail(f"{f}: wind: missing (need {{\"angle_deg\": ..., \"speed_ms\": ...}})")
        cases.append((f.stem, layout, wind))
    from wind_server.surrogate.inference import Surrogate  # torch is imported only once the input is valid

    try:
        model = Surrogate.load(a.checkpoint, threads=a.threads, precision=a.precision)
    except (FileNotFoundError, ValueError) as e:
        return _fail(str(e))
    try:
        a.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return _fail(f"cannot create OUT_DIR {a.out_dir}: {e}")
    from tqdm import tqdm
    model_ms = 0.0
    with tqdm(total=len(cases), desc="predict", unit="case", file=sys.stderr) as bar:
        for i in range(0, len(cases), a.batch_size):
            chunk = cases[i:i + a.batch_size]
            fields = model.predict([c[1] for c in chunk], [c[2] for c in chunk])
            model_ms += model.last_model_ms
            for (name, _, _), fld in zip(chunk, fields):
                if fld.p is None:
                    raise RuntimeError(f"{name}: the model returned no pressure field; predict needs a model "
                                       "that predicts p (the surrogate does)")
                tmp = a.out_dir / f".{name}.tmp.npz"
                np.savez(tmp, Ux=fld.ux, Uy=fld.uy, p=fld.p, dx_m=np.float64(fld.dx_m))
                tmp.replace(a.out_dir / f"{name}.npz")
            bar.update(len(chunk))
    print(json.dumps({"cases": len(cases), "ms_per_case": round(model_ms / len(cases), 3)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
