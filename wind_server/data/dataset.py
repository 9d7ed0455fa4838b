"""Tensors for training and evaluation: geometry inputs, normalised targets and air masks, per (case, symmetry).

Inputs are computed once per case (``wind_server.geometry.input_channels`` with the case's stored solid mask)
and moved by the symmetry (every channel is a scalar field except the constant cos/sin channels, which are
reset to the transformed direction); this equals recomputing them from the transformed layout (tested). The
optional ray channels are recomputed from the moved solid mask and direction (a mirror swaps left and right).
"""

from __future__ import annotations

import numpy as np
import torch

from wind_server.data.augment import (N_SYMMETRIES, canonical_symmetry, transform_angle, transform_scalar,
                                     transform_vector)
from wind_server.data.cases import Case
from wind_server.geometry import CHANNELS, N_CHANNELS, check_channels, input_channels, ray_channels

COS_CH, SIN_CH = CHANNELS.index("cos"), CHANNELS.index("sin")


def case_inputs(c: Case) -> np.ndarray:
    return input_channels(c.layout, c.wind, c.solid.shape[0], solid=c.solid)


def sample_arrays(c: Case, x0: np.ndarray, s: int, channels: tuple[str, ...] = CHANNELS,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x (C, N, N), y (3, N, N) [u_x, u_y, p] normalised by U_in, air (1, N, N)) for symmetry ``s``; ``x0`` the
    case's base channels (``case_inputs``)."""
    x = transform_scalar(x0, s)
    angle = transform_angle(c.wind.angle_deg, s)
    a = np.deg2rad(angle)
    x[COS_CH], x[SIN_CH] = np.cos(a), np.sin(a)
    ux, uy = transform_vector(c.ux, c.uy, s)
    y = np.stack([ux, uy, transform_scalar(c.p, s)]).astype(np.float32)
    solid = transform_scalar(c.solid, s)
    air = (solid == 0).astype(np.float32)[None]
    if len(channels) > N_CHANNELS:
        wind = type(c.wind)(angle, c.wind.speed_ms)
        x = np.concatenate([x, ray_channels(solid, wind, c.layout.district_size_m / solid.shape[0])])
    return x, y, air


def build_tensors(cases: list[Case], symmetries: tuple[int, ...] = tuple(range(N_SYMMETRIES)),
                  progress: bool = True, channels: tuple[str, ...] = CHANNELS, canonical: bool = False,
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Stack every (case, symmetry): x (M, C, N, N), y (M, 3, N, N), air (M, 1, N, N), float32 tensors.
    ``canonical``: one sample per case instead, in the frame where the wind lies in [0, 45] deg."""
    from tqdm import tqdm
    check_channels(channels)
    xs, ys, airs = [], [], []
    for c in tqdm(cases, desc="inputs", unit="case", disable=not progress, leave=False):
        x0 = case_inputs(c)
        for s in ((canonical_symmetry(c.wind.angle_deg),) if canonical else symmetries):
            x, y, air = sample_arrays(c, x0, s, channels)
            xs.append(x)
            ys.append(y)
            airs.append(air)
    return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys)), torch.from_numpy(np.stack(airs))
