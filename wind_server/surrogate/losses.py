"""Training losses and the accuracy metric of the surrogate (all over AIR cells only).

Tensors: ``pred``, ``y`` (B, 3, N, N) in physical normalised units (u_x/U_in, u_y/U_in, p/U_in^2), ``air``
(B, 1, N, N) 0/1, ``out_std`` (3,) the per-channel training std used to balance MAE/MSE.
"""

from __future__ import annotations

import torch

LOSSES = ("mae", "mse", "rel_l2", "rel_l2_grad", "rel_l2_strong")
GRAD_WEIGHT = 0.5
"""Weight of the gradient term of ``rel_l2_grad`` against the field term."""
STRONG_WEIGHT = 1.0
"""Weight of the strong-zone term of ``rel_l2_strong`` against the field term."""
STRONG_ZONE_U = 1.0
"""|u| / U_in from which a cell counts as strong wind for ``rel_l2_strong`` (in the truth or the prediction)."""


def rel_l2_velocity(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
    """(B,) relative L2 error of the velocity vector field over air cells: ||u_hat - u|| / ||u||."""
    err = ((pred[:, :2] - y[:, :2]) ** 2 * air).sum(dim=(1, 2, 3))
    ref = ((y[:, :2]) ** 2 * air).sum(dim=(1, 2, 3)).clamp_min(1e-12)
    return torch.sqrt(err / ref)


def rel_l2_pressure(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
    err = ((pred[:, 2:3] - y[:, 2:3]) ** 2 * air).sum(dim=(1, 2, 3))
    ref = ((y[:, 2:3]) ** 2 * air).sum(dim=(1, 2, 3)).clamp_min(1e-12)
    return torch.sqrt(err / ref)


def rel_l2_velocity_gradient(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
    """(B,) relative L2 of the velocity's finite differences (x and y, between neighbouring air cells):
    ||grad u_hat - grad u|| / ||grad u||. Penalises a field that is right on average but smooth where the truth
    has jets and shear layers."""
    ex = (air[:, :, :, 1:] * air[:, :, :, :-1])
    ey = (air[:, :, 1:, :] * air[:, :, :-1, :])
    dpx, dyx = pred[:, :2, :, 1:] - pred[:, :2, :, :-1], y[:, :2, :, 1:] - y[:, :2, :, :-1]
    dpy, dyy = pred[:, :2, 1:, :] - pred[:, :2, :-1, :], y[:, :2, 1:, :] - y[:, :2, :-1, :]
    err = ((dpx - dyx) ** 2 * ex).sum(dim=(1, 2, 3)) + ((dpy - dyy) ** 2 * ey).sum(dim=(1, 2, 3))
    ref = (dyx ** 2 * ex).sum(dim=(1, 2, 3)) + (dyy ** 2 * ey).sum(dim=(1, 2, 3))
    return torch.sqrt(err / ref.clamp_min(1e-12))


def rel_l2_strong_zone(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor,
                       threshold: float = STRONG_ZONE_U) -> torch.Tensor:
    """(B,) relative L2 of velocity over the cells where the truth OR the prediction has |u| >= ``threshold``
    (units of U_in): jets missed and jets invented both count, because a drone is trapped by where the strong
    wind is, which the whole-field error dilutes (strong cells are a few per cent of the air). 0 for a case
    without such cells."""
    speed_y = torch.sqrt((y[:, :2] ** 2).sum(dim=1, keepdim=True))
    speed_p = torch.sqrt((pred[:, :2].detach() ** 2).sum(dim=1, keepdim=True))
    zone = air * ((speed_y >= threshold) | (speed_p >= threshold)).to(air.dtype)
    err = ((pred[:, :2] - y[:, :2]) ** 2 * zone).sum(dim=(1, 2, 3))
    ref = ((y[:, :2]) ** 2 * zone).sum(dim=(1, 2, 3))
    return torch.where(ref > 0, torch.sqrt(err / ref.clamp_min(1e-12)), torch.zeros_like(ref))


def divergence_2d(u: torch.Tensor, air: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Central-difference divergence du_x/dx + du_y/dy (per cell, units of U_in) of ``u`` (B, 2, N, N) [iy, ix]
    at the interior cells whose four neighbours are air, and that mask, both (B, 1, N - 2, N - 2)."""
    a = air[:, :, 1:-1, 1:-1] * air[:, :, 1:-1, 2:] * air[:, :, 1:-1, :-2] * air[:, :, 2:, 1:-1] * air[:, :, :-2, 1:-1]
    div = 0.5 * (u[:, 0:1, 1:-1, 2:] - u[:, 0:1, 1:-1, :-2]) + 0.5 * (u[:, 1:2, 2:, 1:-1] - u[:, 1:2, :-2, 1:-1])
    return div, a


def rel_divergence(pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
    """(B,) continuity residual of the predicted 2D velocity, ||div u_hat|| / ||(du_x/dx, du_y/dy)|| of the
    truth over interior air cells: 0 for a divergence-free field. The OpenFOAM time-mean sampled on the 128 grid
    is not exactly free of it (a 2D slice of a 3D flow, and the resampling): about 0.12 of this scale there."""
    div, a = divergence_2d(pred[:, :2], air)
    dx = 0.5 * (y[:, 0:1, 1:-1, 2:] - y[:, 0:1, 1:-1, :-2])
    dy = 0.5 * (y[:, 1:2, 2:, 1:-1] - y[:, 1:2, :-2, 1:-1])
    ref = ((dx ** 2 + dy ** 2) * a).sum(dim=(1, 2, 3)).clamp_min(1e-12)
    return torch.sqrt((div ** 2 * a).sum(dim=(1, 2, 3)) / ref)


def loss_fn(name: str, pred: torch.Tensor, y: torch.Tensor, air: torch.Tensor, out_std: torch.Tensor,
            p_weight: float = 0.25, strong_weight: float = STRONG_WEIGHT,
            strong_zone_u: float = STRONG_ZONE_U, div_weight: float = 0.0) -> torch.Tensor:
    """Scalar loss. 'mae' / 'mse': mean |.| / (.)^2 of the std-normalised error over air cells and channels
    (the p channel weighted by ``p_weight``); 'rel_l2': mean per-case velocity relative L2 + p_weight x the
    pressure's; 'rel_l2_grad': 'rel_l2' + ``GRAD_WEIGHT`` x the velocity gradient's relative L2;
    'rel_l2_strong': 'rel_l2' + ``strong_weight`` x the relative L2 inside the strong-wind zones (cells with
    |u| >= ``strong_zone_u`` U_in in the truth or the prediction). ``div_weight`` > 0 adds that times the
    continuity residual :func:`rel_divergence` to the relative-L2 losses."""
    if name in ("rel_l2", "rel_l2_grad", "rel_l2_strong"):
        base = rel_l2_velocity(pred, y, air) + p_weight * rel_l2_pressure(pred, y, air)
        if name == "rel_l2_grad":
            base = base + GRAD_WEIGHT * rel_l2_velocity_gradient(pred, y, air)
        if name == "rel_l2_strong":
            base = base + strong_weight * rel_l2_strong_zone(pred, y, air, strong_zone_u)
        if div_weight > 0:
            base = base + div_weight * rel_divergence(pred, y, air)
        return base.mean()
    w = torch.tensor([1.0, 1.0, p_weight], dtype=pred.dtype).view(1, 3, 1, 1)
    e = (pred - y) / out_std.view(1, 3, 1, 1)
    e = e.abs() if name == "mae" else e ** 2
    if name not in ("mae", "mse"):
        raise ValueError(f"unknown loss {name!r}; use one of {LOSSES}")
    return (e * w * air).sum() / (air.sum() * w.sum()).clamp_min(1.0)
