"""The paper's decision network (Wu et al., Fig. 4) as an rsl-rl 5.5.1 custom model class.

Data flow of :class:`PaperLSTMPolicy` (batch dims ``[B]`` in rollout, ``[T, n_traj]`` in the recurrent update)::

    obs (87) --normaliser--> split
        box vertices (72 = 3 boxes x 8 vertices x 3 coords, drone body frame, m)
            -> conv1: Conv1d(3 -> C, kernel 8, stride 8) over the 24 vertices: one receptive field per box, the
               same weights for every box (a learned box embedding from its 8 vertices)
            -> conv2: Conv1d(C -> C, kernel 3, padding 1) over the 3 boxes (nearest first): mixes neighbouring
               obstacles, e.g. to see a gap between two buildings
            -> flatten (3 C)
        other inputs (15: target offset, velocity, position, wind drift, last strong-wind zone; 5 x 3 values)
    concat -> Linear 256 -> ELU -> Linear 256 -> ELU -> LSTM(256, 1 layer) -> Linear(3) = action mean
    Gaussian (state-independent learnable std) over the 3 velocity commands (x, y, z).

rsl-rl's ``RNNModel`` puts the LSTM before its MLP; here ``get_latent`` is overridden so that the paper's order
(conv -> 2 x 256 -> LSTM -> output) holds, and ``self.mlp`` is replaced by the single linear output layer.

Residual (``residual_start`` >= 0, ``ModelConfig.residual_command``): the action mean is the head's output PLUS
a base action read from the raw observation at ``[residual_start, residual_start + 3)``: the forecast block's
route command (the map planner's action, planned in the forecast and the map, sim_server/forecast_route.py). The
head is initialised near zero, so an untrained pilot flies as the map planner and learning spends itself on the
correction the planner cannot make (the felt wind where the forecast is wrong). The actor only; the critic never.

Auxiliary probe (``aux_dim`` > 0, ``ImitationConfig.aux_wind_weight``): a linear layer on the LSTM's output that
DAgger trains to predict the true wind at the drone (what the felt-wind history tells), so that the memory learns
to carry it; it is not part of the action path, the exports or PPO's update.

Critic: the same class with ``output_dim = 1`` and no distribution, with its own weights (nothing shared with
the actor). Why: the drone observes only the three nearest boxes and its own drift, so the state is partially
observable (the wind field is never observed directly, it has to be inferred from drift over time); a value
function without memory would have to predict returns from one frame, which is exactly what the LSTM avoids.
Separate weights keep the value loss from pulling the actor's features (rsl-rl clips their gradients separately).

Export: ``as_jit()`` / ``as_onnx()`` return modules holding copies of every layer (the inherited ones would drop
the convolutional encoder and the trunk). TorchScript keeps an internal (h, c) state of batch 1 with ``reset()``;
ONNX takes ``obs [1, 87], h_in [1, 1, H], c_in [1, 1, H]`` and returns ``actions, h_out, c_out``.

District side: the edge features need each env's district side in metres; the simulator's observation
TensorDict carries it as the ``district_m`` group (``sim_server.observation.DISTRICT_KEY``, ``[N, 1]``), outside
the 87 network inputs. Without it (the exported modules, a bare TensorDict) the side is ``DISTRICT_SIZE_M``.
"""

from __future__ import annotations

import copy
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F
from rsl_rl.models.rnn_model import RNNModel
from rsl_rl.modules import RNN, HiddenState
from rsl_rl.utils import unpad_trajectories
from tensordict import TensorDict

from protocol.layout import DISTRICT_SIZE_M
from sim_server.observation import (
    BOX_SCALE_M,
    BOX_SLICE,
    DISTRICT_KEY,
    N_BOX,
    OBS_DIM,  # noqa: F401 - re-exported for the model's users
    POS_SLICE,
    VEL_SLICE,
)

N_BOXES = N_BOX
N_VERTICES = 8
BOX_DIM = BOX_SLICE.stop - BOX_SLICE.start       # 3 boxes x 8 vertices x 3 coordinates
assert BOX_DIM == N_BOXES * N_VERTICES * 3

N_BOX_FEATURES = 6
VEL_START = VEL_SLICE.start      # drone ground velocity / top airspeed
POS_START = POS_SLICE.start      # drone x, y / district side


def box_geometry(raw: torch.Tensor, box_start: int = 0, n_box: int = N_BOXES, n_vert: int = N_VERTICES,
                 scale_m: float = BOX_SCALE_M, vel0: int = VEL_START) -> torch.Tensor:
    """(B, 3 x 6) hand-computed obstacle features of the 3 boxes from the RAW observation (B, 87).

    Per box (vertices relative to the drone, / 100 m): the nearest point of its footprint q = clamp(0, [min,
    max]) per axis, its distance d (m); features: present (0/1), q_x / d, q_y / d (unit direction to the wall),
    exp(-d / 10 m), exp(-d / 40 m), and the closing speed v . q / d (/ 13.4 m/s). Zero for a missing box.
    Why: the normalised vertex coordinates span +-3 (buildings up to 300 m away), so the few metres that decide
    a collision are a tiny input change; these features make proximity explicit (docs/TRAINING.md)."""
    # (the layout constants arrive as default arguments: TorchScript cannot read module globals)
    v = raw[:, box_start:box_start + n_box * n_vert * 3].reshape(-1, n_box, n_vert, 3)
    present = (v.abs().sum(dim=(2, 3)) > 0).to(raw.dtype)                       # (B, 3)
    lo, hi = v[..., :2].amin(dim=2), v[..., :2].amax(dim=2)                     # (B, 3, 2)
    q = torch.minimum(torch.maximum(torch.zeros_like(lo), lo), hi) * scale_m       # metres
    d = torch.sqrt((q * q).sum(dim=-1) + 1e-4)                                  # (B, 3) m
    u = q / d.unsqueeze(-1)
    vel = raw[:, vel0:vel0 + 2].unsqueeze(1)                                    # (B, 1, 2) / top speed
    closing = (vel * u).sum(dim=-1)
    f = torch.stack([present, u[..., 0], u[..., 1], torch.exp(-d / 10.0), torch.exp(-d / 40.0), closing], -1)
    return (f * present.unsqueeze(-1)).flatten(1)


N_EDGE_FEATURES = 8


def edge_geometry(raw: torch.Tensor, district_m: torch.Tensor, p0: int = POS_START) -> torch.Tensor:
    """(B, 8) proximity of the 4 district edges (leaving the district ends the episode) from the RAW observation:
    exp(-d / 10 m) and exp(-d / 40 m) of the distance d to the west, east, south and north edge, with each row's
    district side ``district_m`` (B, 1) m (the observation stores x / L, y / L; the env's ``district_m``
    observation group holds L). Same reason as ``box_geometry``: 15 m from the edge is a 0.016 change of the
    normalised position."""
    fx, fy = raw[:, p0], raw[:, p0 + 1]
    d = torch.stack([fx, 1.0 - fx, fy, 1.0 - fy], dim=-1).clamp_min(0.0) * district_m
    return torch.cat([torch.exp(-d / 10.0), torch.exp(-d / 40.0)], dim=-1)


def _activation(name: str) -> nn.Module:
    table = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}
    if name not in table:
        raise ValueError(f"activation {name!r} is not supported; use one of {sorted(table)}")
    return table[name]()


class BoxTrunk(nn.Module):
    """Conv encoder over the box vertices + the 2 x 256 hidden layers (everything before the LSTM).

    Input ``x``: ``[..., obs_dim]`` (already normalised); the box block is ``x[..., box_start:box_start + 72]``
    laid out ``[box, vertex, xyz]``; everything else is passed through. Output ``[..., hidden_dims[-1]]``.
    """

    def __init__(self, obs_dim: int, box_start: int, conv_channels: int, hidden_dims: tuple[int, ...],
                 activation: str, box_features: bool = True, edge_features: bool = True) -> None:
        super().__init__()
        if box_start < 0 or box_start + BOX_DIM > obs_dim:
            raise ValueError(f"box block [{box_start}, {box_start + BOX_DIM}) does not fit in obs_dim={obs_dim}")
        if len(hidden_dims) < 1:
            raise ValueError("hidden_dims needs at least one layer (the paper uses (256, 256))")
        self.obs_dim = obs_dim
        self.box_start = box_start
        self.box_end = box_start + BOX_DIM
        self.n_boxes = N_BOXES
        self.conv_channels = conv_channels
        self.conv1 = nn.Conv1d(3, conv_channels, kernel_size=N_VERTICES, stride=N_VERTICES)
        self.conv2 = nn.Conv1d(conv_channels, conv_channels, kernel_size=3, padding=1)
        self.act_conv1 = _activation(activation)
        self.act_conv2 = _activation(activation)
        layers: list[nn.Module] = []
        self.box_features = box_features
        self.edge_features = edge_features
        self.default_district_m = float(DISTRICT_SIZE_M)
        in_dim = (obs_dim - BOX_DIM + N_BOXES * conv_channels + (N_BOXES * N_BOX_FEATURES if box_features else 0)
                  + (N_EDGE_FEATURES if edge_features else 0))
        for h in hidden_dims:
            layers += [nn.Linear(in_dim, h), _activation(activation)]
            in_dim = h
        self.hidden = nn.Sequential(*layers)
        self.out_dim = in_dim

    def box_encoding(self, box: torch.Tensor) -> torch.Tensor:
        """``conv2(conv1(box vertices))`` flattened (``[B, 72]`` -> ``[B, C x 3]``, index ``c * 3 + box``), computed
        as two matrix products with the convolutions' own weights: conv1 (kernel 8 = stride 8) is one linear map
        per box, conv2 (kernel 3, padding 1 over the 3 boxes) one linear map of each box's zero-padded window.
        Same numbers as ``nn.Conv1d`` (tested) at a fraction of its cost on small CPU batches (mkldnn's per-call
        overhead: 0.17 vs 0.02 ms at batch 64), which matters in the rollout and the PPO update alike."""
        n_box, c = self.n_boxes, self.conv_channels
        w1 = self.conv1.weight.permute(0, 2, 1).reshape(c, -1)           # [C, (vertex, xyz)]
        z = self.act_conv1(F.linear(box.reshape(-1, n_box, w1.shape[1]), w1, self.conv1.bias))   # [B, box, C]
        zp = F.pad(z, (0, 0, 1, 1))                                      # [B, box + 2, C]: zeros either side
        win = torch.cat([zp[:, 0:n_box], zp[:, 1:n_box + 1], zp[:, 2:n_box + 2]], dim=-1)   # [B, box, (tap, C)]
        w2 = self.conv2.weight.permute(0, 2, 1).reshape(c, -1)           # [C, (tap, C)]
        z = self.act_conv2(F.linear(win, w2, self.conv2.bias))           # [B, box, C]
        return z.transpose(1, 2).flatten(1)

    def forward(self, x: torch.Tensor, raw: torch.Tensor, district_m: Optional[torch.Tensor] = None) -> torch.Tensor:
        """``x`` the normalised observation, ``raw`` the same before normalisation (for the box geometry),
        ``district_m`` ``[..., 1]`` each row's district side in metres (default ``DISTRICT_SIZE_M``)."""
        lead: list[int] = list(x.shape[:-1])
        flat = x.reshape(-1, self.obs_dim)
        if district_m is None:
            side = torch.full((flat.shape[0], 1), self.default_district_m, dtype=raw.dtype, device=raw.device)
        else:
            side = district_m.reshape(-1, 1).to(raw.dtype)
        s, e = self.box_start, self.box_end
        z = self.box_encoding(flat[:, s:e])   # [B, 3 C], channel-major as Conv1d's flatten
        rest = torch.cat([flat[:, :s], flat[:, e:]], dim=-1)
        parts = [z, rest]
        if self.box_features:
            parts.append(box_geometry(raw.reshape(-1, self.obs_dim), s))
        if self.edge_features:
            parts.append(edge_geometry(raw.reshape(-1, self.obs_dim), side))
        h = self.hidden(torch.cat(parts, dim=-1))
        return h.reshape(lead + [self.out_dim])


class PaperLSTMPolicy(RNNModel):
    """Fig. 4 network: conv over box vertices -> 2 x 256 -> LSTM -> linear output (see module docstring).

    Extra constructor keys (next to ``class_name`` in the rsl-rl cfg): ``box_start`` (index of the first box
    value in the concatenated obs, default 0), ``conv_channels`` (default 32), ``hidden_dims`` (default
    (256, 256)), ``rnn_hidden_dim`` (256). ``rnn_type`` must be "lstm".
    """

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (256, 256),
        activation: str = "elu",
        obs_normalization: bool = True,
        distribution_cfg: dict | None = None,
        rnn_type: str = "lstm",
        rnn_hidden_dim: int = 256,
        rnn_num_layers: int = 1,
        box_start: int = 0,
        conv_channels: int = 32,
        box_features: bool = True,
        edge_features: bool = True,
        residual_start: int = -1,
        aux_dim: int = 0,
    ) -> None:
        if rnn_type != "lstm":
            raise ValueError(f"PaperLSTMPolicy needs rnn_type='lstm' (got {rnn_type!r}); the paper uses one LSTM")
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization,
                         distribution_cfg, rnn_type, rnn_hidden_dim, rnn_num_layers)
        self.trunk = BoxTrunk(self.obs_dim, box_start, conv_channels, tuple(hidden_dims), activation, box_features,
                              edge_features)
        self.rnn = RNN(self.trunk.out_dim, rnn_hidden_dim, rnn_num_layers, "lstm")
        out_dim = self.distribution.input_dim if self.distribution is not None else output_dim
        head = nn.Linear(rnn_hidden_dim, out_dim)
        self.mlp = nn.Sequential(head)
        if residual_start >= 0 and residual_start + out_dim > self.obs_dim:
            raise ValueError(f"residual_start={residual_start}: the base action [{residual_start}, "
                             f"{residual_start + out_dim}) does not fit in the {self.obs_dim} observation values")
        self.residual_start = int(residual_start)
        self.action_dim = int(out_dim)
        # an auxiliary linear probe on the LSTM's output (trainer/imitation.py: the true wind at the drone), trained
        # by DAgger only; it never feeds the action
        self.aux_head = nn.Linear(rnn_hidden_dim, aux_dim) if aux_dim > 0 else None
        if self.distribution is not None:
            # small initial action mean (PPO practice); the Gaussian std is a separate parameter
            nn.init.orthogonal_(head.weight, gain=0.01)
            nn.init.zeros_(head.bias)

    def base_action(self, raw: torch.Tensor) -> torch.Tensor | None:
        """The residual's base ``raw[..., s:s + out]`` of the RAW concatenated observation (``residual_start`` s;
        None when the head's output is the action itself)."""
        if self.residual_start < 0:
            return None
        return raw[..., self.residual_start:self.residual_start + self.action_dim]

    def forward(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None,
                stochastic_output: bool = False) -> torch.Tensor:
        """rsl-rl's ``MLPModel.forward`` with the residual base added to the head's output (rollout ``[B]`` or
        update ``[T, n]``, where the base is unpadded as the LSTM's output is)."""
        out = self.mlp(self.get_latent(obs, masks, hidden_state))
        if self.residual_start >= 0:       # the base comes from the raw concatenated groups
            base = self.base_action(torch.cat([obs[g] for g in self.obs_groups], dim=-1))
            assert base is not None
            out = out + (unpad_trajectories(base, masks) if masks is not None else base)
        if self.distribution is not None:
            if stochastic_output:
                self.distribution.update(out)
                return self.distribution.sample()
            return self.distribution.deterministic_output(out)
        return out

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None,
                   hidden_state: HiddenState = None) -> torch.Tensor:
        """Concat + normalise the groups, run the trunk, then the LSTM (rollout ``[B]`` or update ``[T, n]``)."""
        raw = torch.cat([obs[g] for g in self.obs_groups], dim=-1)
        side = obs[DISTRICT_KEY] if DISTRICT_KEY in obs.keys() else None
        x = self.trunk(self.obs_normalizer(raw), raw, side)
        return self.rnn(x, masks, hidden_state).squeeze(0)

    def as_jit(self) -> nn.Module:
        return _JitPaperLSTM(self)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        return _OnnxPaperLSTM(self, verbose)


def _export_parts(model: "PaperLSTMPolicy") -> tuple[nn.Module, BoxTrunk, nn.LSTM, nn.Sequential, nn.Module]:
    """An export wrapper's own copies of the policy's normaliser, trunk, LSTM, head and the deterministic
    output (the action mean), in that order."""
    normalizer = copy.deepcopy(model.obs_normalizer)
    trunk = copy.deepcopy(model.trunk)
    rnn = copy.deepcopy(model.rnn.rnn)
    head = copy.deepcopy(model.mlp)
    deterministic_output = (model.distribution.as_deterministic_output_module()
                            if model.distribution is not None else nn.Identity())
    return normalizer, trunk, rnn, head, deterministic_output


class _JitPaperLSTM(nn.Module):
    """TorchScript-friendly copy: one step, internal (h, c) of batch 1, ``reset()``."""

    def __init__(self, model: PaperLSTMPolicy) -> None:
        super().__init__()
        self.obs_normalizer, self.trunk, self.rnn, self.head, self.deterministic_output = _export_parts(model)
        self.residual_start = model.residual_start
        self.register_buffer("hidden_state", torch.zeros(self.rnn.num_layers, 1, self.rnn.hidden_size))
        self.register_buffer("cell_state", torch.zeros(self.rnn.num_layers, 1, self.rnn.hidden_size))
        self.hidden_state: torch.Tensor     # the two buffers above, declared for the type checker
        self.cell_state: torch.Tensor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        raw = x
        x = self.trunk(self.obs_normalizer(x), x)
        x, (h, c) = self.rnn(x.unsqueeze(0), (self.hidden_state, self.cell_state))
        self.hidden_state[:] = h
        self.cell_state[:] = c
        out = self.head(x.squeeze(0))
        if self.residual_start >= 0:
            out = out + raw[..., self.residual_start:self.residual_start + out.shape[-1]]
        return self.deterministic_output(out)

    @torch.jit.export
    def reset(self) -> None:
        self.hidden_state[:] = 0.0
        self.cell_state[:] = 0.0


class _OnnxPaperLSTM(nn.Module):
    """ONNX wrapper: explicit state in and out, batch 1 (what ``OnPolicyRunner.export_policy_to_onnx`` expects)."""

    is_recurrent: bool = True

    def __init__(self, model: PaperLSTMPolicy, verbose: bool) -> None:
        super().__init__()
        self.verbose = verbose
        self.obs_normalizer, self.trunk, self.rnn, self.head, self.deterministic_output = _export_parts(model)
        self.input_size = model.obs_dim
        self.residual_start = model.residual_start
        self.hidden_size = self.rnn.hidden_size
        self.num_layers = self.rnn.num_layers

    def forward(self, obs: torch.Tensor, h_in: torch.Tensor, c_in: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.trunk(self.obs_normalizer(obs), obs)
        x, (h, c) = self.rnn(x.unsqueeze(0), (h_in, c_in))
        out = self.head(x.squeeze(0))
        if self.residual_start >= 0:
            out = out + obs[..., self.residual_start:self.residual_start + out.shape[-1]]
        return self.deterministic_output(out), h, c

    def get_dummy_inputs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        h = torch.zeros(self.num_layers, 1, self.hidden_size)
        return torch.zeros(1, self.input_size), h, h.clone()

    @property
    def input_names(self) -> list[str]:
        return ["obs", "h_in", "c_in"]

    @property
    def output_names(self) -> list[str]:
        return ["actions", "h_out", "c_out"]
