"""Evaluate a trained policy (DESIGN.md command 2).

    python -m trainer.evaluate --checkpoint checkpoints/policy.pt --episodes 200 --seed 7 \
        [--layout FILE.json] [--wind-field FILE.npz] [--wind surrogate|none|uniform|analytic] [--out results]

Episodes: random layouts drawn from layout seeds ``EVAL_LAYOUT_SEED0 + seed * 10**6 + [0, 10**6)`` (training
draws from [0, 10**6), so an evaluation never sees a training layout), or the ``--layout`` file for all.
Wind: the full phase-4 distribution of the curriculum: the episodes are split none : random : headwind =
1 : 2 : 2 (``PHASE4_CYCLE``), random = direction U(0, 360) deg and speed U(1.3, 20) m/s, headwind = against the
start-to-target direction; no retry after a timeout (a timeout counts as a failure). ``--wind none`` flies
still air only; ``--wind uniform`` uses the free stream (no server); ``--wind surrogate|analytic`` asks the wind
server (a running one at ``--wind-endpoint`` when it answers, else one started for this run and stopped after);
``--wind-field`` flies the given field (npz ``Ux``, ``Uy``, ``dx_m``) in every windy episode. A surrogate server
started here runs in float32 (``--wind-precision``), so the figures do not depend on whether the CPU has AMX.
Episodes are assigned to the vectorised envs up front (a fixed quota per env), so short (crashing) episodes
are not over-represented. The deterministic action (Gaussian mean) is used.

Output: ``OUT/eval.json`` (metrics, config, per-episode records) and ``OUT/eval_traj_KK.png`` (paths over the
wind map); the LAST stdout line is the JSON ``{"episodes", "success_rate", "collision_rate", "timeout_rate",
"out_of_bounds_rate", "mean_time_s", "mean_path_m"}``; ``mean_time_s`` / ``mean_path_m`` are over the
successful episodes (time to the target, flown path length), null when none succeeded.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from trainer.config import ShieldConfig, TrainConfig, save_json_atomic
from trainer.curriculum import PHASE4_CYCLE, PhaseTask
from trainer.eval_cli import OUTCOMES, InputError, parse_args, parse_outcomes, validate_inputs
from trainer.eval_summary import by_inlet_speed, pick_plots, split_episodes, summarize
from trainer.feasibility import Scenario

if TYPE_CHECKING:   # torch, the simulator and matplotlib load only once the inputs are checked (eval_cli)
    from tqdm import tqdm

    from sim_server.vec_env import DistrictVecEnv
    from sim_server.wind import WindSource
    from trainer.model import PaperLSTMPolicy
    from trainer.shield import ShieldedEnv

EVAL_LAYOUT_SEED0 = 1_000_000_000
__all__ = ["EVAL_LAYOUT_SEED0", "OUTCOMES", "ExpertPilot", "InputError", "evaluate", "load_actor", "main",
           "parse_args", "parse_outcomes", "run_mode", "shield_config", "split_episodes", "summarize"]


def load_actor(checkpoint: str | Path, obs: Any) -> tuple[PaperLSTMPolicy, TrainConfig]:
    """The actor of a training checkpoint (its config from the checkpoint's ``infos``), in eval mode. Loaded with
    ``weights_only=True``: a checkpoint can hold tensors and plain containers only, never code to run."""

    from trainer.model import PaperLSTMPolicy

    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} not found; train one (python -m trainer.main) or pass "
                                "--checkpoint")
    from trainer.checkpoint import read_checkpoint

    ck = read_checkpoint(path, map_location="cpu")        # CheckpointError (a ValueError) names the file
    infos = ck.get("infos") or {}
    if "train_config" not in infos:
        raise ValueError(f"{path} has no infos['train_config']; it was not written by trainer.train")
    cfg = TrainConfig.from_json_dict(infos["train_config"])
    rsl = cfg.to_rsl()
    actor_cfg = {k: v for k, v in rsl["actor"].items() if k != "class_name"}
    actor = PaperLSTMPolicy(obs, rsl["obs_groups"], "actor", 3, **actor_cfg)
    actor.load_state_dict(ck["actor_state_dict"])
    actor.eval()
    return actor, cfg


class Pilot(Protocol):
    """What ``run_mode`` flies: a ``PaperLSTMPolicy`` (``load_actor``) or an :class:`ExpertPilot`."""

    def __call__(self, obs: Any, stochastic_output: bool = False) -> Any: ...

    def reset(self, dones: Any = None) -> None: ...


class ExpertPilot:
    """The planning expert behind the actor interface ``run_mode`` uses (``pilot(obs)``, ``pilot.reset(dones)``)."""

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
        if self.expert.local_wind == "drift":     # the drift the drone measures (obs 81-82) ~ the local wind
            from sim_server.observation import DRIFT_SLICE
            raw = obs["policy"] if hasattr(obs, "keys") else obs
            self.expert.drift_ms = np.asarray(raw[:, DRIFT_SLICE][:, :2].cpu().numpy(), np.float64) * self.top_ms
        return torch.as_tensor(self.expert.actions())

    def reset(self, dones: Any = None) -> None:
        pass


def shield_config(choice: str, cfg: TrainConfig | None, escape: str = "config") -> ShieldConfig:
    """``--shield``: 'config' = the checkpoint's (off for the expert pilot), 'on' / 'off' force it; ``--escape``
    the same for the stuck recovery (trainer/escape.py), which flies inside the filter's wrapper only."""
    base = cfg.shield if cfg is not None else ShieldConfig(enabled=False)
    if choice != "config":
        base = dataclasses.replace(base, enabled=choice == "on")
    if escape != "config":
        base = dataclasses.replace(base, escape=escape == "on")
    if base.escape and not base.enabled:
        raise ValueError("--escape on needs the safety filter (its wrapper flies the recovery): use --shield on")
    return base


def eval_shield(args: argparse.Namespace, cfg: TrainConfig | None) -> ShieldConfig:
    """The filter this evaluation flies: ``--shield`` / ``--escape`` (:func:`shield_config`), ``--map-filter``."""
    base = shield_config(args.shield, cfg, args.escape)
    if args.map_filter:
        if not base.enabled:
            raise ValueError("--map-filter adds the map's footprints to the safety filter: use it with the filter on")
        base = dataclasses.replace(base, map_keep=int(args.map_filter))
    return base


def hybrid_pilot(policy: Any, env: Any, shield: ShieldConfig) -> Any:
    """``policy`` with the planner behind it (trainer/hybrid.py), the recovery's stuck test from ``shield``."""
    from trainer.hybrid import HybridPilot

    return HybridPilot(policy, ExpertPilot(env), int(env.num_envs), float(env.cfg.control_hz),
                       window_s=shield.escape_window_s, min_progress_m=shield.escape_progress_m,
                       top_airspeed_ms=float(env.cfg.drone.top_airspeed_ms),
                       max_climb_ms=float(env.cfg.drone.max_climb_ms))


def run_mode(actor: Pilot, env: DistrictVecEnv | ShieldedEnv, n_episodes: int, plot_budget: int, max_steps: int,
             bar: tqdm, stochastic: bool = False, plot_envs: set[int] | None = None, scenarios: bool = False,
             ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Fly ``n_episodes`` (fixed quota per env); returns (episode records, trajectory records for plots).
    ``stochastic``: actions sampled from the policy's Gaussian (torch's global generator) instead of its mean.
    ``plot_envs``: record the first episode of exactly these env ids (instead of the first ``plot_budget``).
    ``scenarios``: each record also holds ``"scenario"`` (trainer.feasibility.Scenario) for a planner replay."""
    k = env.num_envs
    quota = np.array([n_episodes // k + (1 if i < n_episodes % k else 0) for i in range(k)])
    done_count = np.zeros(k, np.int64)
    ret = np.zeros(k)                   # running episode return (the paper's reward, Eq. 4-11) per env
    records: list[dict[str, Any]] = []
    trajs: list[dict[str, Any]] = []
    live: dict[int, dict[str, Any]] = {}
    wind_of: dict[int, tuple[float, float]] = {}
    scenario_of: dict[int, Scenario] = {}

    def begin(ids: list[int]) -> None:
        """Episodes start in envs ``ids``: note their inlet (and scenario); record the wanted ones' paths."""
        st = env.privileged()
        for i, sc in zip(ids, env.scenes(ids)):
            wind_of[i] = (sc.inlet_speed_ms, sc.inlet_angle_deg)
            if scenarios:
                scenario_of[i] = Scenario(sc, st.start_w_m[i].copy(), st.target_w_m[i].copy())
            wanted = (i in plot_envs and done_count[i] == 0) if plot_envs is not None else (
                len(trajs) + len(live) < plot_budget and done_count[i] < quota[i])
            if wanted:
                live[i] = {"env": i, "inlet": wind_of[i], "path": [st.pos_w_m[i].copy()],
                           "target": st.target_w_m[i].copy(), "buildings": np.array(sc.rects_m),
                           "size": sc.district_size_m, "ux": sc.wind_ux_ms, "uy": sc.wind_uy_ms}

    import torch

    obs = env.get_observations()
    actor.reset()
    begin(list(range(k)))
    steps = 0
    with torch.inference_mode():
        while (done_count < quota).any():
            if steps >= max_steps:
                raise RuntimeError(f"evaluation did not finish {n_episodes} episodes in {max_steps} steps; "
                                   "an episode should end by its time limit: check the sim's TaskConfig")
            actions = actor(obs, stochastic_output=True) if stochastic else actor(obs)
            obs, rew, dones, extras = env.step(actions)
            actor.reset(dones)
            steps += 1
            ret += rew.cpu().numpy()
            d = dones.cpu().numpy() > 0
            if live:
                pos = env.privileged().pos_w_m
                for i in live:
                    if not d[i]:
                        live[i]["path"].append(pos[i].copy())
            if not d.any():
                continue
            ids = np.nonzero(d)[0]
            log = {key: v.cpu().numpy() for key, v in extras["log"].items()}
            for j, i in enumerate(ids.tolist()):
                if done_count[i] >= quota[i]:
                    continue
                outcome = next((o for o in OUTCOMES if log[f"Metrics/{o}_rate"][j] > 0.5), "unknown")
                rec = {"env": int(i), "outcome": outcome, "time_s": float(log["Metrics/episode_time_s"][j]),
                       "path_m": float(log["Metrics/path_m"][j]), "reward": float(ret[i]),
                       "inlet_speed_ms": wind_of[int(i)][0], "inlet_angle_deg": wind_of[int(i)][1]}
                if scenarios:
                    rec["scenario"] = scenario_of[int(i)]
                records.append(rec)
                done_count[i] += 1
                bar.update(1)
                if i in live:
                    t = live.pop(int(i))
                    t["outcome"] = outcome
                    trajs.append(t)
            ret[ids] = 0.0
            begin([int(i) for i in ids])
    return records, trajs


def trained_perception(checkpoint: str) -> str:
    """The perception mode a policy checkpoint was trained with (``sim_overrides.perception.mode``; oracle)."""
    from trainer.checkpoint import checkpoint_meta

    ov = checkpoint_meta(checkpoint)["train_config"].get("sim_overrides") or {}
    return str((ov.get("perception") or {}).get("mode", "oracle"))


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """Fly the episodes of ``args`` (parse_args); ``validate_inputs`` runs first, before anything heavy."""
    validate_inputs(args)
    import torch
    from tqdm import tqdm

    from trainer.envs import WindLink, make_env, make_sim_config, sim_task
    from trainer.plots import trajectory_plot
    from trainer.shield import ShieldedEnv

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    if args.wind == "none":
        plan = {"none": args.episodes}
    else:
        plan = split_episodes(args.episodes, PHASE4_CYCLE)
    plot_outcomes = parse_outcomes(args.plot_outcomes)
    feasibility = bool(args.feasibility) and args.pilot != "expert"
    perception = args.perception or (trained_perception(args.checkpoint) if args.pilot != "expert" else "oracle")
    args.perception = perception          # recorded in eval.json's args
    link = None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    records: list[dict[str, Any]] = []
    trajs: list[dict[str, Any]] = []
    bar = tqdm(total=args.episodes, desc="evaluate", unit="ep", file=sys.stderr)
    try:
        if args.wind in ("surrogate", "analytic") and args.wind_field is None:
            link = WindLink(args.wind, args.wind_endpoint, start_server=True,
                            log_path="runs/eval_wind_server.log", precision=args.wind_precision).open()
            if not link.started_server:
                tqdm.write(f"evaluate: using the {args.wind} wind server already answering at {args.wind_endpoint} "
                           "(not started by this run: its precision and checkpoint are its own, and it may stop "
                           "mid-run); pass --wind-endpoint tcp/127.0.0.1:PORT for a server of this run's own",
                           file=sys.stderr)
        cfg = None
        for m_idx, (mode, n_ep) in enumerate(plan.items()):
            task = PhaseTask(mode, False, False, (1.3, 20.0))
            n_env = max(1, min(args.num_envs, n_ep))
            wind: WindSource | None
            if args.wind_field is not None:
                from sim_server.wind import FieldFileWind
                wind = FieldFileWind(args.wind_field) if mode != "none" else None
            elif link is not None:
                wind = link.source(prefetch=True)
            else:
                from sim_server.wind import make_wind_source
                wind = make_wind_source("uniform" if args.wind == "uniform" else "none")
            extra = {"layout_seed0": EVAL_LAYOUT_SEED0 + args.seed * 10**6, "n_layouts": 10**6}
            if args.layout:
                extra["layout_file"] = args.layout
            if perception != "oracle":
                extra["perception"] = {"mode": perception}
            sim_cfg = make_sim_config(n_env, args.seed * 101 + m_idx, task, wind_source="none",
                                      workers=min(args.workers, n_env), **extra)
            if args.max_episode_s is not None:
                sim_cfg = dataclasses.replace(sim_cfg, task=sim_task(task, args.max_episode_s))
            env = make_env(sim_cfg, wind=wind)
            try:
                actor: Pilot
                if args.pilot == "expert":
                    actor = ExpertPilot(env)
                else:
                    actor, cfg = load_actor(args.checkpoint, env.get_observations())
                shield = eval_shield(args, cfg)
                if args.pilot == "hybrid":
                    actor = hybrid_pilot(actor, env, shield)
                if shield.enabled:
                    env = ShieldedEnv(env, shield)
                max_steps = (n_ep // n_env + 2) * int(env.max_episode_length) + 10
                # the first episode of every env (a failure drawn beside the successes, pick_plots), or all
                # episodes when only some outcomes are wanted
                budget = n_ep if plot_outcomes else (n_env if args.plots > 0 else 0)
                recs, tr = run_mode(actor, env, n_ep, budget, max_steps, bar, args.stochastic,
                                    scenarios=feasibility)
            finally:
                env.close()
            for r in recs:
                r["wind_mode"] = mode
            for t in tr:
                t["wind_mode"] = mode
            records += recs
            trajs += tr
    finally:
        bar.close()
        if link is not None:
            link.close()
    if feasibility:      # the planner replays every episode: which ones can be won at all
        from trainer.feasibility import planner_outcomes

        outcomes = planner_outcomes([r.pop("scenario") for r in records], args.max_episode_s,
                                    batch_envs=args.num_envs, seed=args.seed)
        for r, o in zip(records, outcomes):
            r["planner_outcome"] = o
    summary = summarize(records)
    if plot_outcomes:
        trajs = [t for t in trajs if t["outcome"] in plot_outcomes][: args.plots]
    else:
        trajs = pick_plots(trajs, args.plots)
    for k, t in enumerate(trajs):
        path = np.asarray(t["path"])
        trajectory_plot(out / f"eval_traj_{k:02d}.png", t["buildings"], t["size"], [path], [t["outcome"]],
                        [t["target"]], t["ux"], t["uy"],
                        title=f"{Path(args.checkpoint).name if args.pilot != 'expert' else 'expert'}: episode {k}, "
                              f"wind {t['wind_mode']} ({args.wind}) {t['inlet'][0]:.1f} m/s towards "
                              f"{t['inlet'][1]:.0f} deg, {t['outcome']}, {len(path) * 0.2:.0f} s")
    by_mode = {m: summarize([r for r in records if r["wind_mode"] == m]) for m in plan}
    from sim_server.config import DroneConfig
    by_speed = by_inlet_speed(records, plan, DroneConfig().top_airspeed_ms)
    save_json_atomic(out / "eval.json", {
        **summary, "by_wind_mode": by_mode, "by_inlet_speed": by_speed, "args": vars(args), "wall_s": time.monotonic() - t0,
        "train_config": cfg.to_json_dict() if cfg else None,
        "shield": dataclasses.asdict(eval_shield(args, cfg)), "episodes_detail": records})
    return summary


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        summary = evaluate(args)          # checks every input first (eval_cli.validate_inputs)
    except (FileNotFoundError, ValueError, RuntimeError, TimeoutError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if summary.get("feasible_episodes") is not None:
        print(f"feasibility: the planner wins {summary['feasible_episodes']} of {summary['episodes']} episodes "
              f"({summary['planner_success_rate']:.3f}); the policy succeeds in {summary['success_rate']:.3f} of all "
              f"and {summary['success_rate_feasible'] or 0.0:.3f} of those (eval.json: by_wind_mode, by_inlet_speed)",
              file=sys.stderr)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
