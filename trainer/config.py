"""Frozen, typed training configuration; turned into rsl-rl's dict only at the boundary (:meth:`TrainConfig.to_rsl`).

``TrainConfig.to_json_dict()`` is written as JSON beside every checkpoint; ``TrainConfig.from_json_dict`` reads it
back (the round trip is tested). Units: learning rates per optimiser step, time in iterations unless named ``_s``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.bounds import check_fields, setting
from protocol.layout import INLET_SPEED_RANGE_MS
from sim_server.forecast import FORECAST_KEY, PRIVILEGED_KEY, ForecastConfig
from sim_server.observation import OBS_DIM

POLICY_CLASS = "trainer.model:PaperLSTMPolicy"
TEACHERS = ("truth", "forecast")


@dataclass(frozen=True)
class ModelConfig:
    """Actor and critic network (see trainer/model.py). The critic uses the same architecture, own weights."""

    hidden_dims: tuple[int, ...] = setting((256, 256), ge=1, lengths=(1, 2, 3, 4))
    conv_channels: int = setting(32, ge=1)
    rnn_hidden_dim: int = setting(128, ge=1)  # LSTM width: the paper gives none; 128: the PPO update ~2.5x cheaper
    activation: str = setting("elu", nonempty=True)
    obs_normalization: bool = True
    box_start: int = setting(0, ge=0)     # index of the first of the 72 box-vertex values in the 87-value observation
    init_std: float = setting(0.6, gt=0)  # initial Gaussian std of the (normalised, [-1, 1]) velocity command
    box_features: bool = True   # add trainer.model.box_geometry (explicit wall distance/direction) to the trunk
    edge_features: bool = True  # add trainer.model.edge_geometry (district-edge proximity) to the trunk
    # the actor's action = the forecast block's route command (the map planner's action) + the head's output
    # (trainer/model.py "Residual"); needs the forecast observation with its route block
    residual_command: bool = False

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class PPOConfig:
    """rsl-rl PPO keys. ``schedule='fixed'``: the LR is set by the curriculum (constant, cosine-cyclic in phase 4),
    because with few envs rsl-rl's adaptive KL rule (``schedule='adaptive'``: the LR / 1.5 at every mini-batch whose
    KL exceeds 2 x ``desired_kl``, down to a floor of 1e-5) sat at that floor in development runs. The value clip is
    off: returns reach ~100 (distance reward) and rsl-rl's clip is an absolute +-clip_param."""

    num_learning_epochs: int = setting(4, ge=1, help="PPO epochs over each rollout")
    num_mini_batches: int = setting(4, ge=1)
    clip_param: float = setting(0.2, gt=0)
    gamma: float = setting(0.99, gt=0, le=1)
    lam: float = setting(0.95, ge=0, le=1)
    value_loss_coef: float = setting(0.5, ge=0)
    entropy_coef: float = setting(0.003, ge=0)
    learning_rate: float = setting(5e-4, gt=0)
    max_grad_norm: float = setting(1.0, gt=0)
    use_clipped_value_loss: bool = False
    schedule: str = setting("fixed", choices=("fixed", "adaptive"))
    desired_kl: float = setting(0.01, gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class CurriculumConfig:
    """Paper 4.3: four phases, advancing when the success rate over the last ``window_episodes`` finished episodes
    reaches ``advance_success[k]`` (k = 0 for 1->2, 1 for 2->3, 2 for 3->4), after at least
    ``min_iterations_per_phase`` iterations in the phase and ``window_episodes`` episodes seen in it.
    Phase 4 LR: cosine cycles from ``lr_max`` to ``lr_min`` with period ``lr_cycle_iterations`` (warm restarts).
    Thresholds: phase 3 (headwinds up to 20 m/s against a 13.4 m/s drone) has episodes no policy can finish,
    hence the lower 3->4 threshold; 0.75 / 0.65 keep the curriculum moving within a CPU-hours budget."""

    advance_success: tuple[float, float, float] = setting((0.75, 0.65, 0.50), ge=0, le=1,
                                                          help="success thresholds for phases 1->2, 2->3, 3->4")
    window_episodes: int = setting(200, ge=1)
    min_iterations_per_phase: int = setting(10, ge=0)
    start_phase: int = setting(1, ge=1, le=4, help="curriculum phase of a new run")
    lr_max: float = setting(5e-4, gt=0)
    lr_min: float = setting(5e-5, gt=0)
    lr_cycle_iterations: int = setting(50, ge=1)
    speed_range_ms: tuple[float, float] = setting(INLET_SPEED_RANGE_MS, ge=0)
    # (n1, n2, n3): a fixed schedule instead of the thresholds
    fixed_phase_iterations: tuple[int, ...] = setting((), ge=1, lengths=(0, 3),
                                                      help="N1,N2,N3: phase k lasts Nk iterations")

    def __post_init__(self) -> None:
        check_fields(self)


WIND_MODELS = ("surrogate", "analytic", "uniform")
TRANSFERS = ("prefetch", "sequential")


@dataclass(frozen=True)
class WindConfig:
    """Where wind comes from during training: a wind-server subprocess (``model``) through a transfer."""

    model: str = setting("surrogate", choices=WIND_MODELS)   # the server's --model
    transfer: str = setting("prefetch", choices=TRANSFERS)
    start_server: bool = True           # start `python -m wind_server serve` unless one already answers
    server_start_timeout_s: float = setting(120.0, gt=0)
    request_timeout_s: float = setting(30.0, gt=0)
    # the surrogate server's --precision when the trainer starts it
    precision: str = setting("auto", choices=("auto", "fp32", "bf16"))
    outage_s: float = setting(900.0, ge=0)  # ride out a wind-service outage this long (backoff), then stop with an error
    # with a CFD pool: its OpenFOAM fields, or "service" (the model's own fields of the pool's layouts and
    # directions: a control run)
    pool_fields: str = setting("openfoam", choices=("openfoam", "service"))

    def __post_init__(self) -> None:
        if self.pool_fields not in ("openfoam", "service"):
            raise ValueError(f"WindConfig.pool_fields: {self.pool_fields!r} is not 'openfoam' or 'service'")
        check_fields(self)


@dataclass(frozen=True)
class ImitationConfig:
    """DAgger warm start (trainer/imitation.py): the first ``iterations`` training iterations imitate the planning
    expert (trainer/expert.py) instead of running PPO; the curriculum advances on the STUDENT's episodes.

    Each episode is flown by the expert with probability ``beta`` (linear from ``beta_start`` to ``beta_end``
    over ``beta_decay_iterations``), otherwise by the student (its mean action + N(0, ``action_noise``));
    every visited state is labelled with the expert's action. Loss: MSE of the action mean (and of the critic's
    value against GAE returns, so that PPO starts from a fitted critic). 0 iterations = pure PPO (the paper).
    Why and how it was measured: docs/TRAINING.md."""

    iterations: int = setting(1500, ge=0, help="DAgger warm-start iterations before PPO (0 = pure PPO)")
    num_learning_epochs: int = setting(3, ge=1)
    num_mini_batches: int = setting(4, ge=1)  # gradient steps per epoch (groups of whole env trajectories)
    learning_rate: float = setting(1e-3, gt=0)
    beta_start: float = setting(0.5, ge=0, le=1)
    beta_end: float = setting(0.1, ge=0, le=1)
    beta_decay_iterations: int = setting(150, ge=0)
    action_noise: float = setting(0.1, ge=0)
    value_loss_coef: float = setting(0.5, ge=0)
    near_weight: float = setting(4.0, ge=0)   # action-loss weight 1 + near_weight * exp(-wall distance / 15 m)
    std_after: float = setting(0.25, gt=0)    # the policy's Gaussian std when PPO takes over
    expert_cell_m: float = setting(4.0, gt=0)  # ExpertConfig.cell_m (the rest of ExpertConfig keeps its defaults)
    # the teacher: "truth" plans in the field flown (privileged); "forecast" plans in the forecast the student
    # reads and corrects for the true wind at the drone (trainer/expert.py; needs the forecast observation)
    teacher: str = "truth"
    # auxiliary loss: the actor's LSTM output predicts the true wind at the drone (trainer/model.py "Auxiliary
    # probe"); 0: off
    aux_wind_weight: float = setting(0.0, ge=0)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.teacher not in TEACHERS:
            raise ValueError(f"ImitationConfig.teacher must be one of {TEACHERS}, got {self.teacher!r}")


@dataclass(frozen=True)
class ShieldConfig:
    """The safety filter of trainer/shield.py, part of the environment in training and evaluation.

    ``enabled``: filter every action. ``gain_per_s``: allowed approach speed per metre of gap (0.5 /s is
    critically damped with the 0.5 s airspeed loop). ``margin_m``: the gap kept to a wall or an edge.
    ``passes``: sweeps over the constraints. ``memory_steps`` / ``memory_keep``: the footprints perceived in the
    last steps are remembered (a wall beside the drone leaves the front camera's view) and the nearest ones
    constrain the command together with the 4 district edges. ``map_keep`` > 0: the filter also respects the
    nearest building footprints of the district's map (the layout the wind server gets too), for a drone that
    flies with its map; 0 (the default, the paper's setting): only what the drone perceives."""

    enabled: bool = True
    gain_per_s: float = 0.5
    margin_m: float = 4.0
    passes: int = 2
    memory_steps: int = 15              # remember perceived footprints for 15 steps (3 s at 5 Hz)
    memory_keep: int = 4                # constraints from the 4 nearest remembered footprints
    map_keep: int = 0                   # constraints from the nearest footprints of the district's map; 0: none
    # the drone's top airspeed and each env's district side come from the env (DroneConfig, DISTRICT_KEY)
    # stuck recovery (trainer/escape.py), applied before the filter; off unless asked for
    escape: bool = False
    escape_window_s: float = 10.0       # progress is measured over this window
    escape_progress_m: float = setting(5.0, ge=0)  # closing on the target by less than this in the window = stuck
    escape_detour_s: float = 8.0        # the first detour's duration (x escape_growth for each further one); 0: none
    escape_terminal_m: float = 50.0     # a stuck drone this close to the target flies straight at it
    escape_growth: float = 1.5          # each further detour of an episode lasts this factor longer

    def __post_init__(self) -> None:
        if not self.gain_per_s > 0 or self.margin_m < 0 or self.passes < 1 or self.memory_steps < 1 \
                or self.memory_keep < 1 or self.map_keep < 0:
            raise ValueError(f"ShieldConfig: need gain_per_s > 0, margin_m >= 0, map_keep >= 0 and passes, "
                             f"memory_steps, memory_keep >= 1; got {self}")
        if not (self.escape_window_s > 0 and self.escape_detour_s >= 0 and self.escape_terminal_m >= 0
                and self.escape_growth >= 1.0):
            raise ValueError(f"ShieldConfig: need escape_window_s > 0, escape_detour_s >= 0, escape_terminal_m "
                             f">= 0 and escape_growth >= 1; got {self}")
        check_fields(self)


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; saved as ``<checkpoint>.json``."""

    num_envs: int = setting(64, ge=1, help="envs simulated in parallel")
    num_steps_per_env: int = setting(64, ge=1, help="steps per env in each rollout")
    max_iterations: int = setting(3000, ge=1, help="the run ends after this many iterations")
    seed: int = setting(1, ge=0, le=2**32 - 1, help="seed of the layouts, the start/target draws and torch")
    save_every: int = setting(10, ge=1, help="iterations between checkpoints (atomic write)")
    # also keep it{N:04d}.pt after these iterations (learning check)
    snapshot_iterations: tuple[int, ...] = setting((), ge=1)
    run_dir: str = setting("runs/train", nonempty=True)
    model: ModelConfig = field(default_factory=ModelConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    shield: ShieldConfig = field(default_factory=ShieldConfig)
    sim_overrides: dict[str, Any] = field(default_factory=dict)   # extra SimConfig fields (e.g. max_episode_s)
    # the observation the pilot reads: the paper's 87 values, or beside them the forecast block
    # (sim_server/forecast.py: the wind server's forecast for a weather report, the map, the felt wind)
    forecast: ForecastConfig = field(default_factory=ForecastConfig)
    torch_threads: int = setting(1, ge=1)
    # PPO update on a second thread during the next rollout (trainer/overlap.py: policy lag of one update)
    overlap_update: bool = False

    def __post_init__(self) -> None:
        check_fields(self)
        if self.overlap_update and self.torch_threads != 1:
            raise ValueError(f"overlap_update needs torch_threads=1 (got {self.torch_threads}): the rollout and the "
                             "update each run on one core; pass --threads 1 or --no-overlap-update")
        if self.num_envs % self.ppo.num_mini_batches != 0:
            raise ValueError(
                f"num_envs={self.num_envs} is not a multiple of ppo.num_mini_batches={self.ppo.num_mini_batches}; "
                "rsl-rl's recurrent mini-batches would silently drop envs. Change one of them.")
        if self.wind.transfer not in ("prefetch", "sequential"):
            raise ValueError(f"wind.transfer must be prefetch or sequential, got {self.wind.transfer!r}")
        if self.wind.model not in ("surrogate", "analytic", "uniform"):
            raise ValueError(f"wind.model must be surrogate, analytic or uniform, got {self.wind.model!r}")
        if any(int(n) < 1 for n in self.snapshot_iterations):
            raise ValueError(f"snapshot_iterations must be >= 1, got {self.snapshot_iterations}")
        if not 1 <= self.curriculum.start_phase <= 4:
            raise ValueError(f"curriculum.start_phase must be 1..4, got {self.curriculum.start_phase}")
        if self.imitation.teacher == "forecast" and not self.forecast.enabled:
            raise ValueError("imitation.teacher 'forecast' plans in the forecast the student reads: it needs the "
                             "forecast observation (--observation forecast)")
        if self.model.residual_command and not (self.forecast.enabled and self.forecast.route):
            raise ValueError("model.residual_command adds the forecast's route command to the action: it needs the "
                             "forecast observation with its route block (--observation forecast, forecast.route)")
        if self.shield.escape:
            raise ValueError("shield.escape: the stuck recovery (trainer/escape.py) replaces the policy's commands, "
                             "which PPO's stored log-probabilities would not match; it is an evaluation-time layer "
                             "(trainer.evaluate --escape on), not a training setting")

    # ---- rsl-rl boundary -------------------------------------------------------------------------------------
    def to_rsl(self) -> dict[str, Any]:
        """The ``train_cfg`` dict for ``OnPolicyRunner`` (fresh each call: the runner mutates it)."""
        m = self.model
        common = {
            "class_name": POLICY_CLASS,
            "hidden_dims": list(m.hidden_dims),
            "activation": m.activation,
            "obs_normalization": m.obs_normalization,
            "rnn_type": "lstm",
            "rnn_hidden_dim": m.rnn_hidden_dim,
            "rnn_num_layers": 1,
            "box_start": m.box_start,
            "conv_channels": m.conv_channels,
            "box_features": m.box_features,
            "edge_features": m.edge_features,
        }
        actor = dict(common, distribution_cfg={"class_name": "GaussianDistribution", "init_std": m.init_std,
                                               "std_type": "scalar", "std_range": [0.05, 2.0]})
        # keys of this project's network only, given when set (rsl-rl's built-in models take the rest, unchanged)
        if self.residual_start >= 0:
            actor["residual_start"] = self.residual_start
        if self.imitation.aux_wind_weight > 0:
            actor["aux_dim"] = 2
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": 10**9,        # rsl-rl's own model_{it}.pt files are not used; we save atomically
            "obs_groups": {"actor": self.obs_groups(), "critic": self.critic_obs_groups()},
            "algorithm": dict(class_name="PPO", **dataclasses.asdict(self.ppo)),
            "actor": actor,
            "critic": dict(common),
            "check_for_nan": True,
            "logger": "tensorboard",
            "run_name": Path(self.run_dir).name,
        }

    @property
    def residual_start(self) -> int:
        """Index of the route command in the actor's concatenated observation (``model.residual_command``; the
        forecast block's last 3 values, sim_server/forecast.py), or -1."""
        if not self.model.residual_command:
            return -1
        return OBS_DIM + self.forecast.dim - 3

    def obs_groups(self) -> list[str]:
        """The observation groups the networks read: ``policy`` (the paper's 87 values), and ``forecast`` when
        ``forecast.enabled``."""
        return ["policy", FORECAST_KEY] if self.forecast.enabled else ["policy"]

    def critic_obs_groups(self) -> list[str]:
        """The critic's groups: the actor's, plus the privileged true-wind patch with ``forecast.true_patch``
        (an asymmetric actor-critic: the value may know the field flown, the pilot never)."""
        return self.obs_groups() + ([PRIVILEGED_KEY] if self.forecast.enabled and self.forecast.true_patch else [])

    @property
    def observation(self) -> str:
        """``paper87`` or ``forecast``: what a checkpoint of this config reads (every command takes it from there)."""
        return "forecast" if self.forecast.enabled else "paper87"

    # ---- JSON ------------------------------------------------------------------------------------------------
    def to_json_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_json_dict(d: dict[str, Any]) -> "TrainConfig":
        def build(cls: type, data: dict[str, Any]) -> Any:
            kwargs = dict(_ABSENT_MEANS.get(cls.__name__, {}))
            names = {f.name: f for f in dataclasses.fields(cls)}
            for k, v in data.items():
                if k in _RETIRED.get(cls.__name__, ()):
                    continue
                if k not in names:
                    raise ValueError(f"unknown key {k!r} for {cls.__name__} in the config JSON; remove it")
                sub = _NESTED.get((cls.__name__, k))
                if sub is not None:
                    kwargs[k] = build(sub, v)
                elif isinstance(v, list):
                    kwargs[k] = tuple(v)
                else:
                    kwargs[k] = v
            return cls(**kwargs)
        return build(TrainConfig, d)

    def replace(self, **changes: Any) -> "TrainConfig":
        return dataclasses.replace(self, **changes)


# keys added after configs were first saved: a JSON without them was written before the feature existed
_ABSENT_MEANS: dict[str, dict[str, Any]] = {
    "ForecastConfig": {"route": False},
    "ModelConfig": {"box_features": False, "edge_features": False, "residual_command": False},
    "TrainConfig": {"imitation": ImitationConfig(iterations=0), "shield": ShieldConfig(enabled=False),
                    "overlap_update": False},
}

# keys of configs saved before a field moved elsewhere: dropped on load (the value now comes from the env)
_RETIRED: dict[str, set[str]] = {"ShieldConfig": {"top_airspeed_ms", "district_m"}}

_NESTED: dict[tuple[str, str], type] = {
    ("TrainConfig", "forecast"): ForecastConfig,
    ("TrainConfig", "model"): ModelConfig,
    ("TrainConfig", "ppo"): PPOConfig,
    ("TrainConfig", "curriculum"): CurriculumConfig,
    ("TrainConfig", "wind"): WindConfig,
    ("TrainConfig", "imitation"): ImitationConfig,
    ("TrainConfig", "shield"): ShieldConfig,
}


def quick_config(run_dir: str = "runs/quick") -> TrainConfig:
    """The documented ``--quick`` setting: 32 envs x 32 steps x 120 iterations (123 k samples): 80 DAgger
    iterations then 40 PPO, the same network at half width (128), phase 1 (still air; phase 2 would need 60 %
    success over 30 episodes and then uses the analytic wind model, so no surrogate checkpoint is needed).
    Snapshots after iterations 40 and 80 feed ``trainer.train.learning_check`` (the policy alone on the same 16
    still-air episodes at 0 / 40 / 80 / 120). Measured with `make up-quick` on the 2-core development CPU: 116 s of
    training, 145 s in all; over seeds 1-3 (min-max; one episode is 0.06) success 0.00 / 0.00-0.38 / 0.00-0.19 /
    0.12-0.19, mean reward -10.9 / 49-75 / 54-73 / 75-78 (results/quick_learning_spread.json)."""
    return TrainConfig(
        num_envs=32, num_steps_per_env=32, max_iterations=120, save_every=10, run_dir=run_dir,
        snapshot_iterations=(40, 80),
        model=ModelConfig(hidden_dims=(128, 128), conv_channels=16, rnn_hidden_dim=128),
        ppo=PPOConfig(num_mini_batches=2, num_learning_epochs=3, learning_rate=1e-3),
        curriculum=CurriculumConfig(advance_success=(0.6, 0.6, 0.6), window_episodes=30,
                                    min_iterations_per_phase=5, lr_max=1e-3, lr_min=1e-4,
                                    lr_cycle_iterations=20),
        wind=WindConfig(model="analytic"),
        imitation=ImitationConfig(iterations=80, beta_decay_iterations=40),
    )


def save_json_atomic(path: str | os.PathLike, data: dict[str, Any]) -> None:
    """Write JSON through a temporary file and ``os.replace`` (never a half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
