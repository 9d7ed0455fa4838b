"""Wind models behind the service: one ``Backend`` interface, batched.

- ``uniform``: the free-stream field (``WindField.uniform``), zero in solid cells; any grid size.
- ``analytic``: ``wind_server.baselines.analytic.analytic_field(layout, wind, n=128)`` (per-building wakes).
- ``surrogate``: ``wind_server.surrogate.inference.Surrogate.load(path).predict(layouts, winds)`` (batched CNN).
- ``EmulatedBackend``: a LABELLED EMULATION for benchmarks: it spends ``emulate_ms`` per batch (sleeping, or
  busy-computing on one core) and returns the wrapped backend's fields. Its name is "emulated".

``compute(layouts, winds, n, include_p)`` returns one ``WindField`` per case, ``ux``/``uy`` (N, N) float32 m/s
``[iy, ix]`` in the district frame, with ``compute_ms`` set to the batch time.
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition, rasterize_solid
from protocol.schemas import WindField

MODELS = ("surrogate", "analytic", "uniform")


class BackendUnavailable(RuntimeError):
    """The backend's module or checkpoint is missing; the message says what to install/train."""


class Backend(Protocol):
    name: str

    def supports_n(self, n: int) -> bool: ...

    def compute(self, layouts: Sequence[Layout], winds: Sequence[WindCondition], n: int,
                include_p: bool) -> list[WindField]: ...


def _stamp(fields: list[WindField], t0: float, name: str, include_p: bool) -> list[WindField]:
    ms = 1e3 * (time.perf_counter() - t0)
    return [WindField(ux=np.asarray(f.ux, np.float32), uy=np.asarray(f.uy, np.float32), dx_m=f.dx_m,
                      p=(np.asarray(f.p, np.float32) if include_p and f.p is not None else None), wind=f.wind,
                      model=name, compute_ms=ms) for f in fields]


class UniformBackend:
    """Free-stream wind everywhere in the air, 0 in building cells; pressure 0 (uniform) when asked."""

    name = "uniform"

    def supports_n(self, n: int) -> bool:
        return 1 <= n <= 512

    def compute(self, layouts: Sequence[Layout], winds: Sequence[WindCondition], n: int = DEFAULT_GRID_N,
                include_p: bool = False) -> list[WindField]:
        t0 = time.perf_counter()
        out = []
        for lay, w in zip(layouts, winds):
            f = WindField.uniform(w, n, lay.district_size_m)
            air = rasterize_solid(lay, n) == 0
            out.append(WindField(ux=f.ux * air, uy=f.uy * air, dx_m=f.dx_m,
                                 p=np.zeros((n, n), np.float32) if include_p else None, wind=w))
        return _stamp(out, t0, self.name, include_p)


class AnalyticBackend:
    """Analytic wake/corner model of ``wind_server.baselines.analytic`` (128 x 128 only)."""

    name = "analytic"

    def __init__(self) -> None:
        try:
            mod = importlib.import_module("wind_server.baselines.analytic")
            self._fn = mod.analytic_field
        except (ImportError, AttributeError) as e:
            raise BackendUnavailable(f"--model analytic needs wind_server.baselines.analytic.analytic_field "
                                     f"(not available: {e}); use --model uniform until it lands") from None

    def supports_n(self, n: int) -> bool:
        return n == DEFAULT_GRID_N

    def compute(self, layouts: Sequence[Layout], winds: Sequence[WindCondition], n: int = DEFAULT_GRID_N,
                include_p: bool = False) -> list[WindField]:
        t0 = time.perf_counter()
        return _stamp([self._fn(lay, w, n=n) for lay, w in zip(layouts, winds)], t0, self.name, include_p)


class SurrogateBackend:
    """The trained CNN surrogate (``Surrogate.load(checkpoint).predict``), batched, 128 x 128."""

    name = "surrogate"

    def __init__(self, checkpoint: str | Path, precision: str = "auto", device: str = "cpu") -> None:
        try:
            mod = importlib.import_module("wind_server.surrogate.inference")
            surrogate_cls = mod.Surrogate
        except (ImportError, AttributeError) as e:
            raise BackendUnavailable(f"--model surrogate needs wind_server.surrogate.inference.Surrogate "
                                     f"(not available: {e}); use --model analytic or uniform") from None
        if not Path(checkpoint).is_file():
            raise BackendUnavailable(f"surrogate checkpoint {checkpoint} not found; train it "
                                     "(python -m wind_server.surrogate.train) or pass --checkpoint PATH")
        try:
            self._model = surrogate_cls.load(str(checkpoint), precision=precision, device=device)
        except ValueError as e:      # a DeviceError (no such GPU) is a ValueError too
            raise BackendUnavailable(f"surrogate checkpoint {checkpoint}: {e}") from None
        self.precision: str = self._model.precision     # resolved: "fp32" | "bf16"
        self.device: str = self._model.device           # resolved: "cpu" | "cuda:N"

    def supports_n(self, n: int) -> bool:
        return n == DEFAULT_GRID_N

    def compute(self, layouts: Sequence[Layout], winds: Sequence[WindCondition], n: int = DEFAULT_GRID_N,
                include_p: bool = False) -> list[WindField]:
        t0 = time.perf_counter()
        return _stamp(list(self._model.predict(list(layouts), list(winds))), t0, self.name, include_p)


class EmulatedBackend:
    """EMULATION (benchmarks only): ``emulate_ms`` per batch, ``mode`` "sleep" or "busy" (one core spinning),
    then the inner backend's fields (uniform by default). Reported as model "emulated"."""

    name = "emulated"

    def __init__(self, emulate_ms: float, mode: str = "sleep", inner: Backend | None = None) -> None:
        if emulate_ms < 0 or mode not in ("sleep", "busy"):
            raise ValueError(f"emulation needs emulate_ms >= 0 and mode sleep|busy, got {emulate_ms}, {mode!r}")
        self.emulate_ms, self.mode, self.inner = float(emulate_ms), mode, inner or UniformBackend()

    def supports_n(self, n: int) -> bool:
        return self.inner.supports_n(n)

    def compute(self, layouts: Sequence[Layout], winds: Sequence[WindCondition], n: int = DEFAULT_GRID_N,
                include_p: bool = False) -> list[WindField]:
        t0 = time.perf_counter()
        fields = self.inner.compute(layouts, winds, n, include_p)
        emulate(self.emulate_ms, self.mode, t0)
        return _stamp(fields, t0, self.name, include_p)


def emulate(ms: float, mode: str = "sleep", t0: float | None = None) -> None:
    """Spend until ``t0 + ms`` milliseconds (sleep, or busy-spin on one core): the labelled emulation."""
    end = (time.perf_counter() if t0 is None else t0) + ms / 1e3
    if mode == "busy":
        x = 0
        while time.perf_counter() < end:
            x += 1
    else:
        rest = end - time.perf_counter()
        if rest > 0:
            time.sleep(rest)


def make_backend(model: str, checkpoint: str | Path = "checkpoints/wind_surrogate.pt",
                 emulate_ms: float | None = None, emulate_mode: str = "sleep", precision: str = "auto",
                 device: str = "cpu") -> Backend:
    """The backend for ``--model`` (wrapped in ``EmulatedBackend`` when ``emulate_ms`` is given); ``precision``
    and ``device`` are the surrogate's (``wind_server.surrogate.inference.Surrogate``)."""
    if model == "uniform":
        inner: Backend = UniformBackend()
    elif model == "analytic":
        inner = AnalyticBackend()
    elif model == "surrogate":
        inner = SurrogateBackend(checkpoint, precision, device)
    else:
        raise ValueError(f"model {model!r} unknown; use one of {MODELS}")
    return EmulatedBackend(emulate_ms, emulate_mode, inner) if emulate_ms is not None else inner
