"""Training losses and the accuracy metric of the surrogate (all over AIR cells only).

Tensors: ``pred``, ``y`` (B, 3, N, N) in physical normalised units (u_x/U_in, u_y/U_in, p/U_in^2), ``air``
(B, 1, N, N) 0/1, ``out_std`` (3,) the per-channel training std used to balance MAE/MSE.
"""

from __future__ import annotations

import torch

LOSSES = ("mae", "mse", "rel_l2")


def rel_l2_velocity(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
    """(B,) relative L2 error of the velocity vector field over air cells: ||u_hat - u|| / ||u||."""
    err = ((pred[:, :2] - y[:, :2]) ** 2 * air).sum(dim=(1, 2, 3))
    ref = ((y[:, :2]) ** 2 * air).sum(dim=(1, 2, 3)).clamp_min(1e-12)
    return torch.sqrt(err / ref)


def rel_l2_pressure(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
    err = ((pred[:, 2:3] - y[:, 2:3]) ** 2 * air).sum(dim=(1, 2, 3))
    ref = ((y[:, 2:3]) ** 2 * air).sum(dim=(1, 2, 3)).clamp_min(1e-12)
    return torch.sqrt(err / ref)


def loss_fn(name: str, pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor, out_std: torch.Tensor,
            p_weight: float = 0.25) -> torch.Tensor:
    """Scalar loss. 'mae' / 'mse': mean |.| / (.)^2 of the std-normalised error over air cells and channels
    (the p channel weighted by ``p_weight``); 'rel_l2': mean per-case velocity relative L2 + p_weight x the
    pressure's."""
    if name == "rel_l2":
        return (rel_l2_velocity(pred, y, air) + p_weight * rel_l2_pressure(pred, y, air)).mean()
    w = torch.tensor([1.0, 1.0, p_weight], dtype=pred.dtype).view(1, 3, 1, 1)
    e = (pred - y) / out_std.view(1, 3, 1, 1)
    e = e.abs() if name == "mae" else e ** 2
    if name not in ("mae", "mse"):
        raise ValueError(f"unknown loss {name!r}; use one of {LOSSES}")
    return (e * w * air).sum() / (air.sum() * w.sum()).clamp_min(1.0)
