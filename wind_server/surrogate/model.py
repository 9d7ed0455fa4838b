"""U-Net style convolutional encoder-decoder mapping geometry channels to (Ux, Uy, p) on the district grid.

Input (B, C_in, N, N) float32 (``wind_server.geometry.CHANNELS``), output (B, 3, N, N) float32: the normalised
fields (U_x / U_in, U_y / U_in, p / U_in^2, each divided by its training std), set to 0 in solid cells by the
caller's mask (:meth:`UNet.forward` takes ``air`` (B, 1, N, N) and multiplies). N must be divisible by 2**depth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import nn

from wind_server.geometry import ALL_CHANNELS, CHANNELS, check_channels


@dataclass(frozen=True)
class ModelConfig:
    in_channels: int = 10
    out_channels: int = 3
    base_channels: int = 12
    depth: int = 5               # number of 2x down-samplings
    max_channels: int = 128
    convs_per_level: int = 2
    label_encoding: str = "onehot"  # "onehot": 5 label channels; "scaled": one channel label / 4
    norm: str = "group"          # "group": GroupNorm(4) after every conv; "none": plain conv + GELU (v0.1 model)
    channels: tuple[str, ...] = CHANNELS   # the input channels (wind_server.geometry); ALL_CHANNELS adds rays
    canonical: bool = False      # trained in the canonical frame (wind moved into [0, 45] deg by a symmetry)
    fidelity_heads: bool = False  # a second output head for the low-fidelity (steady) labels: both heads share the
                                  # network, training uses each sample's own head, inference the URANS head (0)
    spectral_levels: tuple[int, ...] = ()  # decoder levels (0 = full grid, 1 = N/2, ...) followed by a global
                                           # Fourier filter block (:class:`SpectralMix`); () = the plain U-Net
    spectral_modes: int = 12      # Fourier modes kept per axis by each SpectralMix
    refiner_channels: int = 0     # > 0: a second-stage U-Net (:class:`Refiner`) with this many channels at the
                                  # full grid corrects the first stage's output; 0 = one stage
    refiner_depth: int = 3        # down-samplings of the refiner

    @property
    def n_heads(self) -> int:
        return 2 if self.fidelity_heads else 1

    def __post_init__(self) -> None:
        check_channels(self.channels)
        bad = [lv for lv in self.spectral_levels if not 0 <= lv < self.depth]
        if bad or self.spectral_modes < 1:
            raise ValueError(f"ModelConfig: spectral_levels must lie in [0, depth={self.depth}) and spectral_modes "
                             f">= 1; got levels {list(self.spectral_levels)}, modes {self.spectral_modes}")
        if self.refiner_channels < 0 or (self.refiner_channels and not 1 <= self.refiner_depth <= self.depth):
            raise ValueError(f"ModelConfig: refiner_channels must be >= 0 and refiner_depth in [1, depth={self.depth}]; "
                             f"got {self.refiner_channels}, {self.refiner_depth}")
        if self.in_channels != len(self.channels):
            raise ValueError(f"ModelConfig.in_channels={self.in_channels} but {len(self.channels)} channels "
                             f"{list(self.channels)}; use ModelConfig.for_channels")

    @staticmethod
    def for_channels(rays: bool, **kw: object) -> "ModelConfig":
        """A config with the base channels, or with the ray channels added (``rays``)."""
        ch = ALL_CHANNELS if rays else CHANNELS
        return ModelConfig(in_channels=len(ch), channels=ch, **kw)  # type: ignore[arg-type]

    @staticmethod
    def from_json_dict(d: dict) -> "ModelConfig":
        """From a checkpoint's ``model_config``; checkpoints written before ``norm`` / ``channels`` existed had
        no norm and the base channels."""
        d = {"norm": "none", **d}
        d["channels"] = tuple(d.get("channels", CHANNELS))
        d["spectral_levels"] = tuple(d.get("spectral_levels", ()))
        return ModelConfig(**d)


NORMS = ("group", "none")


def _block(c_in: int, c_out: int, n_conv: int, norm: str = "group") -> nn.Sequential:
    """``n_conv`` x (3x3 conv [+ GroupNorm(4)] + GELU). Measured on 8 cases, 300 full-batch Adam steps: velocity
    relative L2 0.13 with GroupNorm against 0.68 without (the plain stack trains very slowly)."""
    if norm not in NORMS:
        raise ValueError(f"ModelConfig.norm must be one of {NORMS}, got {norm!r}")
    layers: list[nn.Module] = []
    for i in range(n_conv):
        layers.append(nn.Conv2d(c_in if i == 0 else c_out, c_out, 3, padding=1))
        if norm == "group":
            layers.append(nn.GroupNorm(4 if c_out % 4 == 0 else 1, c_out))
        layers.append(nn.GELU())
    return nn.Sequential(*layers)


class SpectralMix(nn.Module):
    """A global filter (FNO / GFNet style) added to a feature map: ``h + W1x1(irfft2(K * rfft2(h)))``.

    ``K`` (C, 2 * modes, modes) complex holds one learned filter per channel on the lowest ``modes`` frequencies
    of each axis (both signs along y, the non-negative ones along x of the real FFT); the 1x1 convolution mixes
    the filtered channels. It gives every cell the whole district's features at this level's resolution, where
    the 3x3 stacks see a few cells. The filter starts as a low-pass (1 on the kept modes) and the 1x1 weights at
    zero, so a model gains the block as an identity (a trained U-Net keeps its output until training moves it).
    The FFT runs in float32 (also under autocast)."""

    def __init__(self, channels: int, modes: int) -> None:
        super().__init__()
        self.modes = int(modes)
        # real and imaginary parts as 3-D tensors (a 4-D one would be re-strided by channels_last). They start as
        # the low-pass filter (1 on every kept mode) so that the 1x1 mix gets O(1) gradients from the first step
        # (a small random start leaves a product of two small factors: measured inert in a 2-epoch fine-tune)
        self.filt_re = nn.Parameter(torch.ones(channels, 2 * self.modes, self.modes))
        self.filt_im = nn.Parameter(torch.zeros(channels, 2 * self.modes, self.modes))
        self.mix = nn.Conv2d(channels, channels, 1)
        nn.init.zeros_(self.mix.weight)
        if self.mix.bias is not None:
            nn.init.zeros_(self.mix.bias)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        b, c, ny, nx = h.shape
        m = min(self.modes, ny // 2, nx // 2 + 1)
        spec = torch.fft.rfft2(h.float(), norm="ortho")                    # (B, C, ny, nx // 2 + 1)
        k = torch.complex(self.filt_re.float(), self.filt_im.float())
        out = torch.zeros_like(spec)
        out[:, :, :m, :m] = spec[:, :, :m, :m] * k[:, :m, :m]
        out[:, :, ny - m:, :m] = spec[:, :, ny - m:, :m] * k[:, self.modes:self.modes + m, :m]
        g = torch.fft.irfft2(out, s=(ny, nx), norm="ortho").to(h.dtype)
        return h + self.mix(g)


class UNet(nn.Module):
    """Encoder (conv blocks + 2x2 max-pool) and decoder (bilinear up-sampling + skip concat + conv block)."""

    def __init__(self, cfg: ModelConfig, in_channels: int | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.in_channels = cfg.in_channels if in_channels is None else in_channels
        ch = [min(cfg.base_channels * 2 ** i, cfg.max_channels) for i in range(cfg.depth + 1)]
        self.enc = nn.ModuleList()
        c_prev = self.in_channels
        for c in ch:
            self.enc.append(_block(c_prev, c, cfg.convs_per_level, cfg.norm))
            c_prev = c
        self.dec = nn.ModuleList()
        for i in range(cfg.depth - 1, -1, -1):
            self.dec.append(_block(c_prev + ch[i], ch[i], cfg.convs_per_level, cfg.norm))
            c_prev = ch[i]
        # decoder block j works at level depth - 1 - j; SpectralMix after the listed levels
        self.spec = nn.ModuleDict({str(lv): SpectralMix(ch[lv], cfg.spectral_modes) for lv in cfg.spectral_levels})
        self.head = nn.Conv2d(c_prev, cfg.out_channels * cfg.n_heads, 1)
        self.pool = nn.MaxPool2d(2)
        self.up = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)

    def forward(self, x: torch.Tensor, air: torch.Tensor | None = None) -> torch.Tensor:
        skips = []
        h = x
        for i, blk in enumerate(self.enc):
            h = blk(h)
            if i < self.cfg.depth:
                skips.append(h)
                h = self.pool(h)
        for j, blk in enumerate(self.dec):
            h = blk(torch.cat([self.up(h), skips.pop()], dim=1))
            key = str(self.cfg.depth - 1 - j)
            if key in self.spec:
                h = self.spec[key](h)
        out = self.head(h)
        return out if air is None else out * air


class Refiner(nn.Module):
    """Second stage: a small U-Net that reads the (normalised) inputs and the first stage's normalised output
    and adds a correction to it, ``o + UNet([x, o])``: a published remedy for a U-Net too smooth at jets and
    wakes. Its output convolution starts at zero, so a trained first stage gains a refiner
    without changing its output; ``wind_server.surrogate.train --train-only refiner`` trains it alone."""

    def __init__(self, cfg: ModelConfig, in_channels: int) -> None:
        super().__init__()
        n_out = cfg.out_channels * cfg.n_heads
        rcfg = replace(cfg, base_channels=cfg.refiner_channels, depth=cfg.refiner_depth, spectral_levels=(),
                       refiner_channels=0)
        self.unet = UNet(rcfg, in_channels=in_channels + n_out)
        nn.init.zeros_(self.unet.head.weight)
        if self.unet.head.bias is not None:
            nn.init.zeros_(self.unet.head.bias)

    def forward(self, xn: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        return out + self.unet(torch.cat([xn, out], dim=1))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


class SurrogateNet(nn.Module):
    """:class:`UNet` with the input/output normalisation as buffers: takes raw geometry channels, returns
    (B, 3, N, N) u_x/U_in, u_y/U_in, p/U_in^2, zero where ``air`` is 0 (the URANS head; :meth:`forward_heads`
    gives every head, (B, 3 * n_heads, N, N), head h in channels 3h..3h+2)."""

    in_mean: torch.Tensor        # buffers, registered in __init__
    in_std: torch.Tensor
    out_std: torch.Tensor
    _label_values: torch.Tensor

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.label_encoding not in ("onehot", "scaled"):
            raise ValueError(f"label_encoding must be 'onehot' or 'scaled', got {cfg.label_encoding!r}")
        n_net = cfg.in_channels - 4 if cfg.label_encoding == "scaled" else cfg.in_channels
        self.net = UNet(cfg, in_channels=n_net)
        self.refiner = Refiner(cfg, n_net) if cfg.refiner_channels else None
        self.register_buffer("in_mean", torch.zeros(cfg.in_channels))
        self.register_buffer("in_std", torch.ones(cfg.in_channels))
        self.register_buffer("out_std", torch.ones(cfg.out_channels * cfg.n_heads))
        self.register_buffer("_label_values", torch.arange(5, dtype=torch.float32) / 4.0, persistent=False)

    def set_normalisation(self, in_mean: torch.Tensor, in_std: torch.Tensor, out_std: torch.Tensor) -> None:
        self.in_mean.copy_(in_mean)
        self.in_std.copy_(in_std)
        self.out_std.copy_(out_std)

    def forward(self, x: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
        out = self.forward_heads(x, air)
        return out[:, :3] if out.shape[1] > 3 else out

    def forward_heads(self, x: torch.Tensor, air: torch.Tensor) -> torch.Tensor:
        xn = (x - self.in_mean.view(1, -1, 1, 1)) / self.in_std.view(1, -1, 1, 1)
        if self.net.in_channels != x.shape[1]:  # scaled labels: sum_k k * onehot_k / 4
            lab = (xn[:, :5] * self._label_values.view(1, 5, 1, 1)).sum(dim=1, keepdim=True)
            xn = torch.cat([lab, xn[:, 5:]], dim=1)
        out = self.net(xn)
        if self.refiner is not None:
            out = self.refiner(xn, out * air)
        return out * self.out_std.view(1, -1, 1, 1) * air
