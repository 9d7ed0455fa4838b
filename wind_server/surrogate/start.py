"""How a surrogate training run starts: normalisation statistics from the data, or weights from a checkpoint.

Tensors as in ``wind_server.surrogate.train``: ``x`` (M, C, N, N) inputs, ``y`` (M, 3, N, N) u_x/U_in, u_y/U_in,
p/U_in^2, ``air`` (M, 1, N, N) 0/1, ``head`` (M,) the fidelity head of each sample (0 URANS, 1 low fidelity).
"""

from __future__ import annotations

import torch

from wind_server.geometry import N_LABELS
from wind_server.surrogate.model import ModelConfig, SurrogateNet


def normalisation(x: torch.Tensor, y: torch.Tensor, air: torch.Tensor, channels: tuple[str, ...],
                   ) -> tuple[torch.Tensor, ...]:
    """Per-channel input mean/std (labels and cos/sin left as they are) and target std over air cells."""
    c = x.shape[1]
    mean, std = torch.zeros(c), torch.ones(c)
    for k in range(c):
        if k >= N_LABELS and channels[k] not in ("cos", "sin"):
            mean[k], std[k] = x[:, k].mean(), x[:, k].std().clamp_min(1e-6)
    m = air.expand_as(y).bool()
    out_std = torch.stack([y[:, k][m[:, k]].std() for k in range(y.shape[1])])
    return mean, std, out_std


def normalisation_heads(x: torch.Tensor, y: torch.Tensor, air: torch.Tensor, head: torch.Tensor,
                         mcfg: ModelConfig) -> tuple[torch.Tensor, ...]:
    """:func:`normalisation`; with ``fidelity_heads`` the output std of each head from its own samples."""
    mean, std, out_std = normalisation(x, y, air, mcfg.channels)
    if not mcfg.fidelity_heads:
        return mean, std, out_std
    stds = []
    for h in range(2):
        sel = head == h
        stds.append(normalisation(x[:1], y[sel], air[sel], mcfg.channels)[2] if bool(sel.any()) else out_std)
    return mean, std, torch.cat(stds)


def load_init(net: SurrogateNet, path: str) -> None:
    """Start from a checkpoint's weights and normalisation. A model without fidelity heads starting a model
    with them: both heads (weights and output std) begin as its one head. Spectral blocks (``spectral_levels``)
    and a refiner (``refiner_channels``) the checkpoint lacks keep their identity start (:class:`SpectralMix`,
    :class:`Refiner`), so the model starts as the checkpoint's."""
    sd = dict(torch.load(path, weights_only=True)["state_dict"])
    mine = net.state_dict()
    for k in mine:
        if k.startswith(("net.spec.", "refiner.")) and k not in sd:
            sd[k] = mine[k]
    if sd["net.head.weight"].shape != mine["net.head.weight"].shape:
        if not net.net.cfg.fidelity_heads or 2 * sd["net.head.weight"].shape[0] != mine["net.head.weight"].shape[0]:
            raise ValueError(f"--init-from {path}: its output head {tuple(sd['net.head.weight'].shape)} does not "
                             f"fit this model's {tuple(mine['net.head.weight'].shape)}")
        sd = dict(sd)
        for k in ("net.head.weight", "net.head.bias", "out_std"):
            sd[k] = torch.cat([sd[k], sd[k]])
    net.load_state_dict(sd)




TRAIN_ONLY = ("all", "refiner")


def trainable_parameters(net: SurrogateNet, train_only: str) -> list[torch.nn.Parameter]:
    """The parameters a run trains: all, or (``"refiner"``) the second stage alone, the first stage frozen
    (``requires_grad`` off, so its forward pass builds no graph)."""
    if train_only not in TRAIN_ONLY:
        raise ValueError(f"train_only must be one of {TRAIN_ONLY}, got {train_only!r}")
    if train_only == "all":
        return list(net.parameters())
    if net.refiner is None:
        raise ValueError("train_only='refiner' needs a model with a refiner: pass --refiner-channels N")
    for p in net.net.parameters():
        p.requires_grad_(False)
    return list(net.refiner.parameters())
