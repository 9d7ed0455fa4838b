"""A scenario: one episode's district, the wind it is flown in, its start and target, and what the pilot reads.

``Scenario.field`` is the wind the drone flies (m/s, the district frame of docs/DESIGN.md; ``None``: still air);
``Scenario.plan_field`` is the field a map-informed planner plans in (a forecast: never the flown field unless a
caller says so); ``start_w_m`` / ``target_w_m`` (3,) metres fix the episode's end points (``None``: the simulator
draws them from its seed and the batch's layouts). ``group`` is the unit a paired bootstrap resamples (a layout).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol.layout import Layout, WindCondition
from protocol.schemas import WindField


@dataclass(frozen=True)
class Scenario:
    """One episode to fly: a ``Layout`` (metres), the flown field, optional end points and planning field."""

    layout: Layout
    field: WindField | None = None
    start_w_m: np.ndarray | None = None
    target_w_m: np.ndarray | None = None
    plan_field: WindField | None = None
    name: str = ""
    group: str = ""

    @property
    def windy(self) -> bool:
        return self.field is not None

    @property
    def inlet(self) -> WindCondition | None:
        """The flown field's inlet wind (``None`` in still air)."""
        return None if self.field is None else self.field.wind

    def content_key(self) -> bytes:
        """Bytes that identify the scenario's content (layout, flown field, end points): a cache key part."""
        h = hashlib.blake2b(digest_size=16)
        h.update(np.ascontiguousarray(self.layout.buildings_m, np.float64).tobytes())
        if self.layout.heights_m is not None:
            h.update(np.ascontiguousarray(self.layout.heights_m, np.float64).tobytes())
        h.update(np.float64(self.layout.district_size_m).tobytes())
        if self.field is not None:
            h.update(np.ascontiguousarray(self.field.ux, np.float32).tobytes())
            h.update(np.ascontiguousarray(self.field.uy, np.float32).tobytes())
        for p in (self.start_w_m, self.target_w_m):
            if p is not None:
                h.update(np.round(np.asarray(p, np.float64), 4).tobytes())
        return h.digest()


def scenario_of_scene(scene: Any, start_w_m: np.ndarray, target_w_m: np.ndarray) -> Scenario:
    """The scenario an evaluation episode was (``sim_server.privileged.Scene`` and its end points, m): the same
    layout, field and end points, for a replay by another pilot."""
    layout = Layout(np.asarray(scene.rects_m, np.float64), np.asarray(scene.heights_m, np.float64),
                    float(scene.district_size_m))
    field = None
    if scene.wind_ux_ms is not None:
        field = WindField(ux=np.array(scene.wind_ux_ms), uy=np.array(scene.wind_uy_ms),
                          dx_m=scene.district_size_m / scene.wind_ux_ms.shape[0],
                          wind=WindCondition(scene.inlet_angle_deg, scene.inlet_speed_ms), model="replay")
    return Scenario(layout, field, np.asarray(start_w_m, np.float64).copy(), np.asarray(target_w_m, np.float64).copy())
