"""Load the trained surrogate and predict wind fields for batches of (layout, wind).

    s = Surrogate.load("checkpoints/wind_surrogate.pt")
    fields = s.predict([layout_a, layout_b], [wind_a, wind_b])     # list[WindField], m/s, [iy, ix]

Speed enters by Reynolds independence (checked on data, see wind_server/surrogate/README.md and
``python -m wind_server.data.store reynolds``): the network predicts u/U_in and p/U_in^2, which are multiplied by
``speed_ms`` and ``speed_ms**2``. The grid is the model's N (128): dx = district_size_m / N. Geometry is scaled by
the district size, so another district size is accepted (the training data are all 914.4 m).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition
from protocol.schemas import WindField
from wind_server.data.augment import (
    canonical_symmetry,
    inverse_symmetry,
    transform_layout,
    transform_scalar,
    transform_vector,
    transform_wind,
)
from wind_server.geometry import check_channels, input_channels, solid_mask
from wind_server.surrogate.model import ModelConfig, SurrogateNet

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "wind_surrogate.pt"
GRID_N = DEFAULT_GRID_N
PRECISIONS = ("auto", "fp32", "bf16")


def resolve_precision(precision: str) -> str:
    """``"fp32"`` or ``"bf16"`` for a requested precision. ``"auto"`` is bf16 where the CPU has AMX tiles (oneDNN
    then runs the bf16 convolutions on them: measured 1.5x faster at batch 1 on one thread, outputs within 0.4 %
    relative L2 of fp32) and fp32 elsewhere (without AMX bf16 brings no speed)."""
    if precision not in PRECISIONS:
        raise ValueError(f"surrogate precision must be one of {PRECISIONS}, got {precision!r}")
    if precision != "auto":
        return precision
    amx = getattr(torch.cpu, "_is_amx_tile_supported", None)
    return "bf16" if amx is not None and bool(amx()) else "fp32"


def urans_head_only(net: SurrogateNet) -> SurrogateNet:
    """The network the service runs: a model trained with fidelity heads keeps only its URANS head (the
    low-fidelity head only teaches the shared layers during training); same output as ``net(x, air)``. A model
    with a refiner keeps both heads (the refiner reads them all; ``forward`` returns the URANS head)."""
    if not net.net.cfg.fidelity_heads or net.refiner is not None:
        return net
    cfg = replace(net.net.cfg, fidelity_heads=False)
    one = SurrogateNet(cfg)
    sd = dict(net.state_dict())
    for k in ("net.head.weight", "net.head.bias", "out_std"):
        sd[k] = sd[k][:cfg.out_channels]
    one.load_state_dict(sd)
    return one


class Surrogate:
    """A loaded surrogate network (inference mode, on ``device``: the CPU by default). ``last_model_ms``: model time of the last predict().

    ``precision`` (:func:`resolve_precision`): ``"bf16"`` runs the network under CPU autocast (convolutions in
    bfloat16, normalisations in float32; inputs and outputs float32), ``"fp32"`` in float32 throughout. The
    resolved choice is ``self.precision``."""

    def __init__(self, net: SurrogateNet, n: int = GRID_N, source: str = "", freeze: bool = True,
                 precision: str = "auto", device: str = "cpu") -> None:
        from protocol.device import resolve_device

        self.device = resolve_device(device)     # cpu | cuda:N (auto: a GPU when torch sees one)
        self.net = net.eval().to(self.device, memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch stubs omit memory_format
        self.n = n
        self.source = source
        self.precision = resolve_precision(precision)
        self.last_model_ms = 0.0
        self._run = self.net
        if freeze:   # a frozen TorchScript trace: ~10-20 % faster at batch 1 on one CPU thread (measured), same output
            c = self.net.in_mean.shape[0]
            ex = (torch.zeros(1, c, n, n, device=self.device).contiguous(memory_format=torch.channels_last),
                  torch.ones(1, 1, n, n, device=self.device))
            with torch.inference_mode(), warnings.catch_warnings(), self._autocast():
                warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)   # the label-encoding branch
                # traced under autocast, the trace holds the casts: it runs in bf16 without an autocast context
                self._run = torch.jit.freeze(torch.jit.trace(self.net, ex))
            self._traced = True
        else:
            self._traced = False

    def _autocast(self) -> torch.autocast:
        return torch.autocast(self.device.split(":")[0], dtype=torch.bfloat16, enabled=self.precision == "bf16",
                              cache_enabled=False)

    @staticmethod
    def load(path: str | Path = DEFAULT_CHECKPOINT, threads: int | None = None,
             precision: str = "auto", device: str = "cpu") -> "Surrogate":
        """Load a checkpoint written by ``wind_server.surrogate.train`` (``torch.load(weights_only=True)``).
        ``threads`` sets ``torch.set_num_threads`` when given; ``precision``, ``device``: see :class:`Surrogate`
        (the inputs are prepared on the CPU and cross to ``device`` for the network only)."""
        resolve_precision(precision)   # a bad value fails before the file is read
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"surrogate checkpoint {path} not found; train one with "
                                    "`python -m wind_server.surrogate.train` or pass --checkpoint")
        if threads is not None:
            torch.set_num_threads(threads)
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(blob, dict) or blob.get("format") != "windsar-surrogate-v1":
            raise ValueError(f"{path}: not a windsar-surrogate-v1 checkpoint")
        channels = tuple(blob["channels"])
        try:
            check_channels(channels)
            cfg = ModelConfig.from_json_dict(blob["model_config"])
        except ValueError as e:
            raise ValueError(f"{path}: {e}; retrain the surrogate with this code") from e
        if cfg.channels != channels:
            raise ValueError(f"{path}: channels {list(channels)} differ from its model_config's {list(cfg.channels)}")
        net = SurrogateNet(cfg)
        net.load_state_dict(blob["state_dict"])
        return Surrogate(urans_head_only(net), source=str(path), precision=precision, device=device)

    def frames(self, winds: Sequence[WindCondition]) -> list[int]:
        """Per case the symmetry into the network's frame: the canonical one (wind in [0, 45] deg) for a model
        trained with ``ModelConfig.canonical``, else 0 (the identity)."""
        if not self.net.net.cfg.canonical:
            return [0] * len(winds)
        return [canonical_symmetry(w.angle_deg) for w in winds]

    def prepare(self, layouts: Sequence[Layout], winds: Sequence[WindCondition]) -> tuple[torch.Tensor, torch.Tensor]:
        """Inputs (B, C, N, N) and air masks (B, 1, N, N) for the cases, in the network's frame (``frames``)."""
        if len(layouts) != len(winds):
            raise ValueError(f"predict: {len(layouts)} layouts but {len(winds)} winds; give one wind per layout")
        xs, airs = [], []
        for lay, w, s in zip(layouts, winds, self.frames(winds)):
            solid = solid_mask(lay, self.n)
            if s:
                lay, w, solid = transform_layout(lay, s), transform_wind(w, s), transform_scalar(solid, s)
            xs.append(input_channels(lay, w, self.n, solid=solid, channels=self.net.net.cfg.channels))
            airs.append((solid == 0).astype(np.float32)[None])
        return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(airs))

    @staticmethod
    def to_world(out: np.ndarray, frames: Sequence[int]) -> np.ndarray:
        """Network-frame outputs (B, 3, N, N) moved back to the district frame (inverse of ``frames``)."""
        res = np.empty_like(out)
        for i, s in enumerate(frames):
            if s == 0:
                res[i] = out[i]
                continue
            inv = inverse_symmetry(s)
            res[i, 0], res[i, 1] = transform_vector(out[i, 0], out[i, 1], inv)
            res[i, 2] = transform_scalar(out[i, 2], inv)
        return res

    def predict_world_normalised(self, layouts: Sequence[Layout], winds: Sequence[WindCondition],
                                 ) -> tuple[np.ndarray, np.ndarray]:
        """(B, 3, N, N) u_x/U_in, u_y/U_in, p/U_in^2 and the air masks (B, N, N), both in the district frame."""
        x, air = self.prepare(layouts, winds)
        frames = self.frames(winds)
        out = self.to_world(self.predict_normalised(x, air), frames)
        air_w = np.stack([transform_scalar(air[i, 0].numpy(), inverse_symmetry(s)) if s else air[i, 0].numpy()
                          for i, s in enumerate(frames)])
        return out, air_w

    def predict_normalised(self, x: torch.Tensor, air: torch.Tensor) -> np.ndarray:
        """(B, 3, N, N) u_x/U_in, u_y/U_in, p/U_in^2 for prepared inputs; sets ``last_model_ms``."""
        t0 = time.perf_counter()
        with torch.inference_mode():
            x, air = x.to(self.device), air.to(self.device)
            if self._traced:
                out = self._run(x.contiguous(memory_format=torch.channels_last), air)
            else:
                with self._autocast():
                    out = self._run(x.contiguous(memory_format=torch.channels_last), air)
            out = out.float().cpu().numpy()
        self.last_model_ms = (time.perf_counter() - t0) * 1e3
        return np.ascontiguousarray(out)

    def predict(self, layouts: Sequence[Layout], winds: Sequence[WindCondition]) -> list[WindField]:
        """One WindField per case: ux, uy in m/s (0 in solid), p in m^2/s^2, model "surrogate"."""
        if not layouts:
            return []
        out, _ = self.predict_world_normalised(layouts, winds)
        per_case_ms = self.last_model_ms / len(layouts)
        fields = []
        for i, (lay, w) in enumerate(zip(layouts, winds)):
            s = float(w.speed_ms)
            fields.append(WindField(ux=(out[i, 0] * s).astype(np.float32), uy=(out[i, 1] * s).astype(np.float32),
                                    dx_m=lay.district_size_m / self.n, p=(out[i, 2] * s * s).astype(np.float32),
                                    wind=w, model="surrogate", compute_ms=per_case_ms))
        return fields
