"""The pilots a flight can fly, built in one place: the trained policy, the privileged (or map-informed) planner and
the hybrid of the two, each with the safety filter (and stuck recovery) it flies through.

    spec = PilotSpec("hybrid", checkpoint="checkpoints/policy.pt", map_keep=4)
    pilot, env, train_cfg, shield = make_pilot(spec, env, plan_fields=fields)
    records, _ = flight.loop.fly_episodes(pilot, env, n, bar)

``PilotSpec.shield`` / ``escape``: ``config`` keeps the checkpoint's setting (the planner: no filter), ``on`` /
``off`` force it; ``escape_settings`` overrides ``ShieldConfig.escape_*`` (``{"detour_s": 6.0}``); ``map_keep`` > 0
adds the district map's nearest footprints to the filter (``ShieldConfig.map_keep``). ``plan_fields`` (one (ux, uy)
pair per env) / ``local_wind``: the planner plans in these fields instead of the flown one (trainer/expert.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_server.forecast import ForecastConfig
from trainer.config import ShieldConfig, TrainConfig

if TYPE_CHECKING:
    from trainer.model import PaperLSTMPolicy

PILOT_KINDS = ("policy", "expert", "hybrid")


@dataclass(frozen=True)
class PilotSpec:
    """Which pilot flies and through which filter (module docstring)."""

    kind: str = "policy"
    checkpoint: str = "checkpoints/policy.pt"
    shield: str = "config"
    escape: str = "config"
    escape_settings: tuple[tuple[str, float], ...] = ()
    map_keep: int = 0
    local_wind: str = "truth"
    device: str = "cpu"                 # where the network runs (auto, cpu, cuda[:N]); the simulator: the CPU

    def __post_init__(self) -> None:
        if self.kind not in PILOT_KINDS:
            raise ValueError(f"PilotSpec.kind: {self.kind!r} is not one of {PILOT_KINDS}")
        for name in ("shield", "escape"):
            if getattr(self, name) not in ("config", "on", "off"):
                raise ValueError(f"PilotSpec.{name}: {getattr(self, name)!r} is not config, on or off")
        if self.map_keep < 0:
            raise ValueError(f"PilotSpec.map_keep: must be >= 0 footprints, got {self.map_keep}")


class OnDevice:
    """A network pilot on ``device``: the observations go there, the actions come back to the simulator's device
    (the CPU). Everything else (``reset``'s dones included) is forwarded."""

    def __init__(self, actor: Any, device: str) -> None:
        self.actor, self.device = actor, device

    def __call__(self, obs: Any, stochastic_output: bool = False) -> Any:
        return self.actor(obs.to(self.device), stochastic_output=stochastic_output).cpu()

    def reset(self, dones: Any = None) -> None:
        self.actor.reset(None if dones is None else dones.to(self.device))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.actor, name)


def load_actor(checkpoint: str | Path, obs: Any, device: str = "cpu") -> tuple[PaperLSTMPolicy | OnDevice, TrainConfig]:
    """The actor of a training checkpoint (its config from the checkpoint's ``infos``), in eval mode, on
    ``device`` (``auto`` / ``cuda[:N]``: wrapped in ``OnDevice``; ``cpu``: the plain module). Loaded with
    ``weights_only=True``: a checkpoint can hold tensors and plain containers only, never code to run."""
    from trainer.checkpoint import read_checkpoint
    from trainer.model import PaperLSTMPolicy

    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} not found; train one (python -m trainer.main) or pass "
                                "--checkpoint")
    ck = read_checkpoint(path, map_location="cpu")        # CheckpointError (a ValueError) names the file
    infos = ck.get("infos") or {}
    if "train_config" not in infos:
        raise ValueError(f"{path} has no infos['train_config']; it was not written by trainer.train")
    cfg = TrainConfig.from_json_dict(infos["train_config"])
    missing = [g for g in cfg.obs_groups() if g not in obs.keys()]
    if missing:
        raise ValueError(f"{path} reads the {cfg.observation} observation (groups {missing} too), which this "
                         "simulator does not give; fly it where its forecast is served (sim_server/forecast.py)")
    rsl = cfg.to_rsl()
    actor_cfg = {k: v for k, v in rsl["actor"].items() if k != "class_name"}
    actor = PaperLSTMPolicy(obs, rsl["obs_groups"], "actor", 3, **actor_cfg)
    actor.load_state_dict(ck["actor_state_dict"])
    actor.eval()
    from protocol.device import resolve_device

    dev = resolve_device(device)
    if dev == "cpu":
        return actor, cfg
    return OnDevice(actor.to(dev), dev), cfg


def trained_forecast(checkpoint: str) -> ForecastConfig:
    """The forecast observation a policy checkpoint reads (``TrainConfig.forecast``; disabled: the 87 values)."""
    from trainer.checkpoint import checkpoint_meta

    return TrainConfig.from_json_dict(checkpoint_meta(checkpoint)["train_config"]).forecast


def trained_perception(checkpoint: str) -> str:
    """The perception mode a policy checkpoint was trained with (``sim_overrides.perception.mode``; oracle)."""
    from trainer.checkpoint import checkpoint_meta

    ov = checkpoint_meta(checkpoint)["train_config"].get("sim_overrides") or {}
    return str((ov.get("perception") or {}).get("mode", "oracle"))


class ExpertPilot:
    """The planning expert behind the pilot interface (``pilot(obs)``, ``pilot.reset(dones)``)."""

    def __init__(self, env: Any, plan_fields: Any = None, local_wind: str = "truth") -> None:
        """``plan_fields`` / ``local_wind``: the map-informed planner (trainer/expert.py); default privileged."""
        from trainer.expert import PlanningExpert

        self.expert = PlanningExpert(env, plan_fields=plan_fields, local_wind=local_wind)
        self.top_ms = float(env.cfg.drone.top_airspeed_ms)

    def __call__(self, obs: Any, stochastic_output: bool = False) -> Any:
        """The expert's actions; it has no Gaussian to sample (``stochastic_output`` is refused)."""
        import torch

        if stochastic_output:
            raise ValueError("the planning expert is deterministic; --stochastic applies to --pilot policy only")
        if self.expert.local_wind == "drift":     # the drift the drone measures ~ the local wind
            from sim_server.observation import DRIFT_SLICE
            raw = obs["policy"] if hasattr(obs, "keys") else obs
            self.expert.drift_ms = np.asarray(raw[:, DRIFT_SLICE][:, :2].cpu().numpy(), np.float64) * self.top_ms
        return torch.as_tensor(self.expert.actions())

    def reset(self, dones: Any = None) -> None:
        pass


def shield_config(choice: str, cfg: TrainConfig | None, escape: str = "config") -> ShieldConfig:
    """``shield``: 'config' = the checkpoint's (off for the planner, ``cfg`` None), 'on' / 'off' force it;
    ``escape`` the same for the stuck recovery (trainer/escape.py), which flies inside the filter's wrapper only."""
    base = cfg.shield if cfg is not None else ShieldConfig(enabled=False)
    if choice != "config":
        base = dataclasses.replace(base, enabled=choice == "on")
    if escape != "config":
        base = dataclasses.replace(base, escape=escape == "on")
    if base.escape and not base.enabled:
        raise ValueError("--escape on needs the safety filter (its wrapper flies the recovery): use --shield on")
    return base


def pilot_shield(spec: PilotSpec, cfg: TrainConfig | None) -> ShieldConfig:
    """The filter ``spec`` flies through, given its checkpoint's config (None for the planner)."""
    shield = shield_config(spec.shield, cfg, spec.escape)
    if spec.escape_settings:
        shield = dataclasses.replace(shield, **escape_settings(dict(spec.escape_settings)))
    if spec.map_keep:
        if not shield.enabled:
            raise ValueError(f"map_keep={spec.map_keep} adds the map's footprints to the safety filter, which this "
                             f"pilot flies without ({spec.checkpoint if spec.kind != 'expert' else 'the planner'}): "
                             "fly it with the filter on")
        shield = dataclasses.replace(shield, map_keep=int(spec.map_keep))
    return shield


def escape_settings(overrides: dict[str, float]) -> dict[str, Any]:
    """``{"detour_s": 6}`` -> ``{"escape_detour_s": 6.0}``, the ``ShieldConfig`` fields of the stuck recovery;
    raises ValueError naming the known keys for any other."""
    known = {f.name.removeprefix("escape_"): f for f in dataclasses.fields(ShieldConfig)
             if f.name.startswith("escape_")}
    bad = sorted(set(overrides) - set(known))
    if bad:
        raise ValueError(f"escape settings {bad} unknown; known: {sorted(known)}")
    return {f"escape_{k}": type(getattr(ShieldConfig(), f"escape_{k}"))(v) for k, v in overrides.items()}


def make_pilot(spec: PilotSpec, env: Any, plan_fields: Any = None
               ) -> tuple[Any, Any, TrainConfig | None, ShieldConfig]:
    """(pilot, the env it flies in: wrapped in the safety filter when on, the checkpoint's TrainConfig or None,
    the filter's config) for ``spec`` in ``env`` (a ``DistrictVecEnv``)."""
    cfg: TrainConfig | None = None
    pilot: Any
    if spec.kind == "expert":
        pilot = ExpertPilot(env, plan_fields=plan_fields, local_wind=spec.local_wind)
    else:
        pilot, cfg = load_actor(spec.checkpoint, env.get_observations(), spec.device)
        if spec.kind == "hybrid":
            from trainer.hybrid import HybridPilot

            sh = cfg.shield
            pilot = HybridPilot(pilot, ExpertPilot(env, plan_fields=plan_fields, local_wind=spec.local_wind),
                                int(env.num_envs), float(env.cfg.control_hz), window_s=sh.escape_window_s,
                                min_progress_m=sh.escape_progress_m,
                                top_airspeed_ms=float(env.cfg.drone.top_airspeed_ms),
                                max_climb_ms=float(env.cfg.drone.max_climb_ms))
    shield = pilot_shield(spec, cfg)
    if shield.enabled:
        from trainer.shield import ShieldedEnv

        env = ShieldedEnv(env, shield)
    return pilot, env, cfg, shield
