"""The policy's LSTM on this CPU: oneDNN's fused ``nn.LSTM`` against a TorchScript and an eager cell loop.

    python -m benchmarks.lstm_kernels [--quick] [--threads 1] [--out results/lstm_kernels.json]

A fused or scripted LSTM is a named throughput lever. The paper network's LSTM (256 inputs from the
trunk, 128 hidden units, one layer; ``trainer.model``) runs in two shapes during training:

* the rollout: one step for every env, no gradient, (T, B) = (1, 64) and (1, 256);
* the PPO update: truncated BPTT over whole trajectories, forward + backward, (T, B) = (64, 16) and (64, 64)
  (64 steps, the mini-batch of 4 at 64 and at 256 envs).

Variants, all with the same weights (outputs checked equal to 1e-4): ``onednn`` (``torch.nn.LSTM``, what the
trainer runs: oneDNN's fused ``mkldnn_rnn_layer`` on CPU), ``script`` (a ``torch.jit.script`` loop over time
of one fused gate product per step, ``[x, h] @ W -> 4H``), ``eager`` (the same loop in Python). Each is timed
as the median of ``repeats`` calls after warm-up, interleaved call by call (this host drifts by up to 20 % over
minutes, so only ratios within one run are fair). Named figures: ``ms_{shape}_{variant}`` and
``speedup_{shape}_{variant}`` = onednn's time / the variant's (> 1: the variant is faster).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn

from benchmarks.results import write_result

ROOT = Path(__file__).resolve().parents[1]
IN_DIM, HIDDEN = 256, 128
SHAPES = {"rollout_64": (1, 64, False), "rollout_256": (1, 256, False),
          "update_64": (64, 16, True), "update_256": (64, 64, True)}
"""name: (T, B, with backward)."""


class ScriptLSTM(nn.Module):
    """One-layer LSTM as a loop over time of one gate product per step (PyTorch's gate order i, f, g, o)."""

    def __init__(self, ref: nn.LSTM) -> None:
        super().__init__()
        p = dict(ref.named_parameters())
        w = torch.cat([p["weight_ih_l0"], p["weight_hh_l0"]], dim=1).detach().clone()    # (4H, IN + H)
        self.weight = nn.Parameter(w.t().contiguous())                                  # (IN + H, 4H)
        self.bias = nn.Parameter((p["bias_ih_l0"] + p["bias_hh_l0"]).detach().clone())

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        outs: list[torch.Tensor] = []
        for t in range(x.shape[0]):
            gates = torch.addmm(self.bias, torch.cat([x[t], h], dim=1), self.weight)
            i, f, g, o = gates.chunk(4, dim=1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            outs.append(h)
        return torch.stack(outs)


def _call(kind: str, mod: nn.Module, x: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor,
          backward: bool) -> torch.Tensor:
    if backward:
        x = x.detach().requires_grad_(True)
    with torch.set_grad_enabled(backward):
        y = mod(x, (h0, c0))[0] if kind == "onednn" else mod(x, h0[0], c0[0])
        if backward:
            y.square().mean().backward()
    return y.detach()


def run(repeats: int, threads: int, seed: int = 0) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    ref = nn.LSTM(IN_DIM, HIDDEN)
    eager = ScriptLSTM(ref)
    mods: dict[str, nn.Module] = {"onednn": ref, "script": torch.jit.script(ScriptLSTM(ref)), "eager": eager}
    res: dict = {"threads": threads, "repeats": repeats, "seed": seed, "cpu": platform.processor() or platform.machine(),
                 "torch": torch.__version__, "in_dim": IN_DIM, "hidden": HIDDEN,
                 "shapes": {k: {"T": t, "B": b, "backward": bw} for k, (t, b, bw) in SHAPES.items()}}
    for name, (t_len, b, bw) in SHAPES.items():
        x = torch.randn(t_len, b, IN_DIM)
        h0, c0 = torch.randn(1, b, HIDDEN), torch.randn(1, b, HIDDEN)
        outs = {k: _call(k, m, x, h0, c0, bw) for k, m in mods.items()}
        for k in ("script", "eager"):
            err = float((outs[k] - outs["onednn"]).abs().max())
            if err > 1e-4:
                raise RuntimeError(f"{k} LSTM differs from nn.LSTM by {err:.2e} at {name}: the comparison is void")
        for _ in range(3):
            for k, m in mods.items():
                _call(k, m, x, h0, c0, bw)
        times: dict[str, list[float]] = {k: [] for k in mods}
        for _ in range(repeats):
            for k, m in mods.items():
                t0 = time.perf_counter()
                _call(k, m, x, h0, c0, bw)
                times[k].append(time.perf_counter() - t0)
        base = statistics.median(times["onednn"])
        for k, ts in times.items():
            res[f"ms_{name}_{k}"] = round(1e3 * statistics.median(ts), 3)
            res[f"speedup_{name}_{k}"] = round(base / statistics.median(ts), 3)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.lstm_kernels", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="5 repeats instead of 40 (tests)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the trainer's default is 1)")
    ap.add_argument("--out", default=str(ROOT / "results" / "lstm_kernels.json"))
    a = ap.parse_args(argv)
    if a.threads < 1:
        ap.error(f"--threads: must be >= 1, got {a.threads}")
    t0 = time.monotonic()
    res = run(5 if a.quick else 40, a.threads)
    res["wall_s"] = round(time.monotonic() - t0, 1)
    print(f"{'shape':<13}{'T x B':>9}" + "".join(f"{k + ' ms':>13}" for k in ("onednn", "script", "eager"))
          + f"{'script vs onednn':>18}")
    for name, (t_len, b, _) in SHAPES.items():
        print(f"{name:<13}{f'{t_len} x {b}':>9}" + "".join(f"{res[f'ms_{name}_{k}']:>13.3f}"
                                                        for k in ("onednn", "script", "eager"))
              + f"{res[f'speedup_{name}_script']:>17.2f}x")
    write_result(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
