"""Wind sources behind one interface, and the batched bilinear sampler of the envs' current fields.

A :class:`WindSource` serves N vectorised envs. The env binds it once with ``draw(env_id) -> (Layout,
WindCondition)`` (the env's own draw of the next episode's layout and inlet wind, following its TaskConfig), then at
every episode boundary calls ``next_episodes(env_ids)`` which returns, per env id, ``(layout, wind, field)``:
``field`` is a :class:`protocol.schemas.WindField` or None (still air). Sources:

* :class:`NoWind`: always still air.
* :class:`UniformWind`: the free stream ``WindField.uniform(wind)`` everywhere (buildings ignored).
* :class:`FieldFileWind`: one fixed field from an npz (``Ux``, ``Uy``, ``dx_m``; e.g. OpenFOAM output) flown as is
  for every episode (pair it with the matching ``SimConfig.layout_file``); a drawn wind of speed 0 (wind_mode
  "none") still gives still air.
* :class:`ProtocolWind`: the wind server over the protocol (surrogate, analytic, ...), wrapping
  ``protocol.transfer.SequentialTransfer`` / ``PrefetchTransfer``; the transfer calls the env's ``draw``.
* :class:`SplitWind`: envs ``0 .. k-1`` on one source, the rest on another (e.g. OpenFOAM fields beside the
  wind service); each source sees its own envs as ``0 .. n-1``.

The wind field is 2D: the same horizontal vector at every altitude (flat vertical profile).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Callable, Sequence

import numpy as np

from protocol.layout import DEFAULT_GRID_N, DISTRICT_SIZE_M, Layout, WindCondition
from protocol.schemas import WindField

DrawFn = Callable[[int], tuple[Layout, WindCondition]]
Episode = tuple[Layout, WindCondition, "WindField | None"]


class WindSource(ABC):
    """Base class: bind once, then ``next_episodes`` at each env's episode boundary."""

    name = "base"

    def __init__(self) -> None:
        self._draw: DrawFn | None = None
        self.num_envs = 0
        self.wait_s_total = 0.0

    def bind(self, num_envs: int, draw: DrawFn) -> None:
        """Called by the env before the first ``next_episodes``."""
        self.num_envs = int(num_envs)
        self._draw = draw

    def _drawn(self, env_id: int) -> tuple[Layout, WindCondition]:
        if self._draw is None:
            raise RuntimeError(f"{type(self).__name__}: bind(num_envs, draw) must be called before next_episodes")
        return self._draw(int(env_id))

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        out: list[Episode] = []
        for i in env_ids:
            layout, wind = self._drawn(i)
            out.append((layout, wind, None if wind.speed_ms <= 0.0 else self.field_for(layout, wind)))
        return out

    @abstractmethod
    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        """The field for one (layout, wind) with speed > 0."""

    def close(self) -> None:  # noqa: B027 - optional hook: the local sources hold nothing
        """Release resources (nothing for the local sources)."""

    def describe(self) -> dict[str, Any]:
        return {"source": self.name}


class NoWind(WindSource):
    name = "none"

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        return None


class UniformWind(WindSource):
    name = "uniform"

    def __init__(self, n: int = DEFAULT_GRID_N) -> None:
        super().__init__()
        self.n = int(n)

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        return WindField.uniform(wind, n=self.n, district_size_m=layout.district_size_m)


class FieldFileWind(WindSource):
    """A fixed field (npz path or a WindField) flown in every episode; its own inlet wind when it names one."""

    name = "field"

    def __init__(self, field: "str | WindField") -> None:
        super().__init__()
        self.path = field if isinstance(field, str) else None
        self.field = WindField.from_npz(field) if isinstance(field, str) else field

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        out: list[Episode] = []
        for i in env_ids:
            layout, wind = self._drawn(i)
            if wind.speed_ms <= 0.0:
                out.append((layout, wind, None))
                continue
            out.append((layout, self.field.wind or wind, self.field))
        return out

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        return self.field

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "path": self.path}


class PerEnvFieldWind(WindSource):
    """Fixed fields, one per env: env i flies ``fields[i % len(fields)]`` (its own inlet wind when it names one),
    e.g. a benchmark flying many (layout, field) cases in one batch with ``SimConfig.env_layout_files``."""

    name = "per_env_field"

    def __init__(self, fields: Sequence[WindField]) -> None:
        super().__init__()
        if not fields:
            raise ValueError("PerEnvFieldWind: give at least one WindField")
        self.fields = list(fields)

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        out: list[Episode] = []
        for i in env_ids:
            layout, wind = self._drawn(i)
            f = self.fields[int(i) % len(self.fields)]
            out.append((layout, wind, None) if wind.speed_ms <= 0.0 else (layout, f.wind or wind, f))
        return out

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        raise RuntimeError("PerEnvFieldWind serves fields by env id (next_episodes), not by (layout, wind)")

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "fields": len(self.fields)}


class ProtocolWind(WindSource):
    """Fields from the wind server through ``protocol.transfer`` (``prefetch=True``: the paper's Fig. 2(b)).

    ``client``: a ``protocol.client.WindClient``; ``transfer_cfg``: a ``protocol.transfer.TransferConfig`` (or
    None for its defaults; it names the model, e.g. "surrogate" or "analytic"). Alternatively pass a ready
    ``transfer_factory(client, num_envs, draw) -> WindTransfer``. ``on_outage(message)``: called while the
    transfer rides out an outage of the wind service (``TransferConfig.outage_s``), e.g. to print it.
    """

    name = "protocol"

    def __init__(self, client: Any, transfer_cfg: Any = None, prefetch: bool = True,
                 transfer_factory: Callable[[Any, int, DrawFn], Any] | None = None,
                 on_outage: Callable[[str], None] | None = None) -> None:
        super().__init__()
        self.client = client
        self.transfer_cfg = transfer_cfg
        self.prefetch = prefetch
        self._factory = transfer_factory
        self.on_outage = on_outage
        self.transfer: Any = None

    def bind(self, num_envs: int, draw: DrawFn) -> None:
        super().bind(num_envs, draw)
        if self._factory is not None:
            self.transfer = self._factory(self.client, num_envs, draw)
            return
        from protocol import transfer as tr  # imported late: the protocol client needs zenoh

        cls = tr.PrefetchTransfer if self.prefetch else tr.SequentialTransfer
        cfg = self.transfer_cfg if self.transfer_cfg is not None else tr.TransferConfig()
        self.transfer = cls(self.client, num_envs, draw, cfg)
        self.transfer.on_outage = self.on_outage

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        if self.transfer is None:
            raise RuntimeError("ProtocolWind: bind(num_envs, draw) must be called before next_episodes")
        out = self.transfer.next_episodes(list(int(i) for i in env_ids))
        self.wait_s_total = float(getattr(self.transfer, "wait_s_total", 0.0))
        return [(lay, w, None if (w is not None and w.speed_ms <= 0.0) else f) for lay, w, f in out]

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        raise NotImplementedError("ProtocolWind gets its fields through next_episodes")

    def close(self) -> None:
        if self.transfer is not None:
            self.transfer.close()
            self.transfer = None

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "prefetch": self.prefetch}


class SplitWind(WindSource):
    """Envs ``0 .. n_first - 1`` fly ``first``, envs ``n_first .. num_envs - 1`` fly ``rest``.

    Each part is bound to its own envs renumbered from 0 (``rest`` sees env ``n_first + k`` as ``k``), so any
    source, the prefetching transfer included, serves its share unchanged. Episodes come back in the order of
    ``env_ids``; ``wait_s_total`` is the sum of both parts' waits.
    """

    name = "split"

    def __init__(self, first: WindSource, rest: WindSource, n_first: int) -> None:
        super().__init__()
        if n_first < 1:
            raise ValueError(f"SplitWind: n_first must be >= 1, got {n_first}")
        self.first, self.rest, self.n_first = first, rest, int(n_first)

    def bind(self, num_envs: int, draw: DrawFn) -> None:
        if not self.n_first < num_envs:
            raise ValueError(f"SplitWind: n_first ({self.n_first}) must be below num_envs ({num_envs}); with "
                             "every env on one source use that source alone")
        super().bind(num_envs, draw)
        k0 = self.n_first
        self.first.bind(k0, draw)
        self.rest.bind(num_envs - k0, lambda k: draw(int(k) + k0))

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        ids = [int(i) for i in env_ids]
        if any(not 0 <= i < self.num_envs for i in ids):
            raise ValueError(f"SplitWind: env ids must be in 0..{self.num_envs - 1}, got {ids}")
        lo = [i for i in ids if i < self.n_first]
        hi = [i - self.n_first for i in ids if i >= self.n_first]
        got_lo = iter(self.first.next_episodes(lo) if lo else [])
        got_hi = iter(self.rest.next_episodes(hi) if hi else [])
        out = [next(got_lo) if i < self.n_first else next(got_hi) for i in ids]
        self.wait_s_total = self.first.wait_s_total + self.rest.wait_s_total
        return out

    def field_for(self, layout: Layout, wind: WindCondition) -> WindField | None:
        raise NotImplementedError("SplitWind serves its fields through next_episodes (per env)")

    def close(self) -> None:
        self.first.close()
        self.rest.close()

    def describe(self) -> dict[str, Any]:
        return {"source": self.name, "n_first": self.n_first, "first": self.first.describe(),
                "rest": self.rest.describe()}


def make_wind_source(kind: str, grid_n: int = DEFAULT_GRID_N, field_file: str | None = None) -> WindSource:
    """Build a local source by name: "none" | "uniform" | "field" (needs ``field_file``)."""
    if kind == "none":
        return NoWind()
    if kind == "uniform":
        return UniformWind(grid_n)
    if kind == "field":
        if not field_file:
            raise ValueError("wind source 'field' needs a field file (npz with Ux, Uy, dx_m)")
        return FieldFileWind(field_file)
    raise ValueError(f"unknown wind source {kind!r}; use none, uniform, field, or pass a ProtocolWind")


class WindGrid:
    """The N envs' current fields stacked as (N, G, G) float32 ``[iy, ix]`` arrays; batched bilinear sampling.

    Fields of another resolution are resampled (bilinear at this grid's cell centres). Outside the district the
    nearest edge value is used (clamped).
    """

    def __init__(self, num_envs: int, grid_n: int = DEFAULT_GRID_N) -> None:
        self.n_envs, self.g = int(num_envs), int(grid_n)
        self.ux = np.zeros((num_envs, self.g, self.g), np.float32)
        self.uy = np.zeros((num_envs, self.g, self.g), np.float32)
        self.inv_dx = np.full(num_envs, self.g / DISTRICT_SIZE_M)
        self.active = np.zeros(num_envs, bool)
        self._base = (np.arange(num_envs) * self.g * self.g)

    def set_field(self, env_id: int, field: WindField | None, district_size_m: float) -> None:
        if field is None:
            self.ux[env_id] = 0.0
            self.uy[env_id] = 0.0
            self.active[env_id] = False
        else:
            ux, uy = field.ux, field.uy
            if ux.ndim != 2 or ux.shape[0] != ux.shape[1] or uy.shape != ux.shape or ux.shape[0] < 2:
                raise ValueError(f"env {env_id}: wind field of shape {ux.shape} / {uy.shape}; need the same N x N "
                                 "grid (N >= 2) for Ux and Uy")
            if not (np.isfinite(ux).all() and np.isfinite(uy).all()):
                raise ValueError(f"env {env_id}: the wind field ({field.model or 'unnamed'}) holds NaN or infinite "
                                 "velocities; check the field file or the wind model")
            if ux.shape != (self.g, self.g):
                ux, uy = _resample(ux, self.g), _resample(uy, self.g)
            self.ux[env_id] = ux
            self.uy[env_id] = uy
            self.active[env_id] = True
        self.inv_dx[env_id] = self.g / float(district_size_m)

    def sample(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wind (ux, uy) in m/s at each env's point (x_m[i], y_m[i]) in its own district frame."""
        g = self.g
        fx = np.clip(x_m * self.inv_dx - 0.5, 0.0, g - 1.000001)
        fy = np.clip(y_m * self.inv_dx - 0.5, 0.0, g - 1.000001)
        ix = np.minimum(fx.astype(np.int64), g - 2)
        iy = np.minimum(fy.astype(np.int64), g - 2)
        tx = fx - ix
        ty = fy - iy
        k = self._base + iy * g + ix
        w00 = (1 - tx) * (1 - ty)
        w01 = tx * (1 - ty)
        w10 = (1 - tx) * ty
        w11 = tx * ty
        out = []
        for arr in (self.ux.reshape(-1), self.uy.reshape(-1)):
            out.append(arr[k] * w00 + arr[k + 1] * w01 + arr[k + g] * w10 + arr[k + g + 1] * w11)
        return out[0], out[1]


    def sample_many(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wind (ux, uy) (N, K) at K points per env (``x_m``, ``y_m`` (N, K), each env's own district frame)."""
        g = self.g
        inv = self.inv_dx[:, None]
        fx = np.clip(x_m * inv - 0.5, 0.0, g - 1.000001)
        fy = np.clip(y_m * inv - 0.5, 0.0, g - 1.000001)
        ix = np.minimum(fx.astype(np.int64), g - 2)
        iy = np.minimum(fy.astype(np.int64), g - 2)
        tx, ty = fx - ix, fy - iy
        k = self._base[:, None] + iy * g + ix
        w00, w01, w10, w11 = (1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty
        out = [arr[k] * w00 + arr[k + 1] * w01 + arr[k + g] * w10 + arr[k + g + 1] * w11
               for arr in (self.ux.reshape(-1), self.uy.reshape(-1))]
        return out[0], out[1]


def sample_field(field: WindField, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear sample of one field at arbitrary points (same convention as :class:`WindGrid`)."""
    n = field.n
    grid = WindGrid(1, n)
    grid.set_field(0, field, n * field.dx_m)
    x = np.asarray(x_m, np.float64).ravel()
    y = np.asarray(y_m, np.float64).ravel()
    grid._base = np.zeros(1, np.int64)
    return grid.sample(x, y)


def _resample(a: np.ndarray, g: int) -> np.ndarray:
    n = a.shape[0]
    c = (np.arange(g) + 0.5) * (n / g) - 0.5
    c = np.clip(c, 0.0, n - 1.000001)
    i0 = np.minimum(c.astype(np.int64), n - 2)
    t = c - i0
    rows = a[i0] * (1 - t)[:, None] + a[i0 + 1] * t[:, None]
    return (rows[:, i0] * (1 - t)[None, :] + rows[:, i0 + 1] * t[None, :]).astype(np.float32)
