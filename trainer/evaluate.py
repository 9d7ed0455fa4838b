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

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flight.config import EvalConfig
from sim_server.forecast import ForecastConfig, calm_forecaster
from sim_server.outcomes import parse_outcomes
from trainer.config import ShieldConfig, TrainConfig, save_json_atomic
from trainer.curriculum import PHASE4_CYCLE
from trainer.eval_cli import InputError, parse_config, validate_inputs
from trainer.eval_summary import by_inlet_speed, pick_plots, split_episodes, summarize
from trainer.pilots import PilotSpec, pilot_shield, trained_perception

if TYPE_CHECKING:   # torch, the simulator and matplotlib load only once the inputs are checked (eval_cli)
    from protocol.schemas import WindField
    from sim_server.wind import WindSource

EVAL_LAYOUT_SEED0 = 1_000_000_000
__all__ = ["EVAL_LAYOUT_SEED0", "EvalConfig", "InputError", "evaluate", "main", "pilot_spec", "resolve"]


def pilot_spec(cfg: EvalConfig) -> PilotSpec:
    """The pilot an evaluation flies: ``--pilot``, its checkpoint, ``--shield`` / ``--escape`` / ``--map-filter``."""
    return PilotSpec(cfg.pilot, checkpoint=cfg.checkpoint, shield=cfg.shield, escape=cfg.escape,
                     map_keep=int(cfg.map_filter), device=cfg.device)


def resolve(cfg: EvalConfig) -> EvalConfig:
    """``cfg`` with its defaults made explicit: the perception the checkpoint was trained with (oracle for the
    planner), recorded in eval.json."""
    if cfg.perception is not None:
        return cfg
    return dataclasses.replace(cfg, perception=trained_perception(cfg.checkpoint) if cfg.pilot != "expert"
                               else "oracle")


def eval_forecast(cfg: EvalConfig) -> ForecastConfig:
    """The forecast observation the evaluated pilot reads: its checkpoint's, with ``--forecast-error`` if given
    (disabled for the planner and for paper-87 pilots)."""
    from sim_server.forecast import parse_forecast_error
    from trainer.pilots import trained_forecast

    if cfg.pilot == "expert":
        return ForecastConfig()
    fc = trained_forecast(cfg.checkpoint)
    if fc.enabled and cfg.forecast_error is not None:
        deg, pct = parse_forecast_error(cfg.forecast_error)
        fc = dataclasses.replace(fc, error_deg=deg, error_pct=pct)
    return fc


def _field_with_inlet(cfg: EvalConfig) -> WindField:
    """The ``--wind-field`` file, its inlet named from the layout JSON's ``wind`` when its meta_json has none."""
    from protocol.schemas import WindField
    from trainer.eval_cli import field_inlet

    assert cfg.wind_field is not None
    field = WindField.from_npz(cfg.wind_field)
    if field.wind is None:
        inlet = field_inlet(cfg.wind_field, cfg.layout)
        if inlet is not None:
            field = dataclasses.replace(field, wind=inlet)
    return field


def evaluate(cfg: EvalConfig) -> dict[str, Any]:
    """Fly the episodes of ``cfg``; ``validate_inputs`` runs first, before anything heavy."""
    validate_inputs(cfg)
    import torch
    from tqdm import tqdm

    from trainer.envs import WindLink, make_sim_config
    from trainer.fly import fly_drawn
    from trainer.plots import trajectory_plot

    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    plan = {"none": cfg.episodes} if cfg.wind == "none" else split_episodes(cfg.episodes, PHASE4_CYCLE)
    plot_outcomes = parse_outcomes(cfg.plot_outcomes)
    feasibility = bool(cfg.feasibility) and cfg.pilot != "expert"
    cfg = resolve(cfg)
    spec = pilot_spec(cfg)
    link = None
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    records: list[dict[str, Any]] = []
    trajs: list[dict[str, Any]] = []
    train_cfg: TrainConfig | None = None
    shield: ShieldConfig | None = None
    bar = tqdm(total=cfg.episodes, desc="evaluate", unit="ep", file=sys.stderr)
    forecast, forecast_link = eval_forecast(cfg), None
    try:
        if forecast.enabled and (cfg.wind_field is not None or cfg.wind == "uniform"):
            # the pilot's forecast: the surrogate served for the weather report of the inlet flown
            forecast_link = WindLink("surrogate", cfg.wind_endpoint, start_server=True,
                                     log_path="runs/eval_wind_server.log", precision=cfg.wind_precision).open()
        if cfg.wind in ("surrogate", "analytic") and cfg.wind_field is None:
            link = WindLink(cfg.wind, cfg.wind_endpoint, start_server=True,
                            log_path="runs/eval_wind_server.log", precision=cfg.wind_precision).open()
            if not link.started_server:
                tqdm.write(f"evaluate: using the {cfg.wind} wind server already answering at {cfg.wind_endpoint} "
                           "(not started by this run: its precision and checkpoint are its own, and it may stop "
                           "mid-run); pass --wind-endpoint tcp/127.0.0.1:PORT for a server of this run's own",
                           file=sys.stderr)
        from sim_server.tasks import eval_task

        for m_idx, (mode, n_ep) in enumerate(plan.items()):
            n_env = max(1, min(cfg.num_envs, n_ep))
            wind: WindSource | None
            if cfg.wind_field is not None:
                from sim_server.wind import FieldFileWind
                wind = FieldFileWind(_field_with_inlet(cfg)) if mode != "none" else None
            elif link is not None:
                wind = link.source(prefetch=True)
            else:
                from sim_server.wind import make_wind_source
                wind = make_wind_source("uniform" if cfg.wind == "uniform" else "none")
            extra: dict[str, Any] = {"layout_seed0": EVAL_LAYOUT_SEED0 + cfg.seed * 10**6, "n_layouts": 10**6}
            if cfg.layout:
                extra["layout_file"] = cfg.layout
            if cfg.perception != "oracle":
                extra["perception"] = {"mode": cfg.perception}
            sim_cfg = make_sim_config(n_env, cfg.seed * 101 + m_idx,
                                      eval_task(mode, max_episode_s=cfg.max_episode_s), wind_source="none",
                                      workers=min(cfg.workers, n_env), forecast=forecast, **extra)
            served = forecast_link or link
            forecaster = None
            if forecast.enabled:     # still air: every report is calm, nothing is asked
                forecaster = served.forecaster() if served is not None else calm_forecaster
            # the first episode of every env (a failure drawn beside the successes, pick_plots), or all
            # episodes when only some outcomes are wanted
            budget = n_ep if plot_outcomes else (n_env if cfg.plots > 0 else 0)
            recs, tr, train_cfg, shield = fly_drawn(spec, sim_cfg, wind, n_ep, bar, plot_budget=budget,
                                                    stochastic=cfg.stochastic, keep_scenarios=feasibility,
                                                    forecaster=forecaster)
            for r in recs:
                r["wind_mode"] = mode
            for t in tr:
                t["wind_mode"] = mode
            records += recs
            trajs += tr
    finally:
        bar.close()
        for lk in (link, forecast_link):
            if lk is not None:
                lk.close()
    if feasibility:      # the planner replays every episode: which ones can be won at all
        from trainer.feasibility import planner_outcomes

        outcomes = planner_outcomes([r.pop("scenario") for r in records], cfg.max_episode_s,
                                    batch_envs=cfg.num_envs, seed=cfg.seed)
        for r, o in zip(records, outcomes):
            r["planner_outcome"] = o
    summary = summarize(records)
    if plot_outcomes:
        trajs = [t for t in trajs if t["outcome"] in plot_outcomes][: cfg.plots]
    else:
        trajs = pick_plots(trajs, cfg.plots)
    from sim_server.config import DroneConfig, SimConfig

    dt_s = SimConfig().dt_control_s
    for k, t in enumerate(trajs):
        path = np.asarray(t["path"])
        trajectory_plot(out / f"eval_traj_{k:02d}.png", t["buildings"], t["size"], [path], [t["outcome"]],
                        [t["target"]], t["ux"], t["uy"],
                        title=f"{Path(cfg.checkpoint).name if cfg.pilot != 'expert' else 'expert'}: episode {k}, "
                              f"wind {t['wind_mode']} ({cfg.wind}) {t['inlet'][0]:.1f} m/s towards "
                              f"{t['inlet'][1]:.0f} deg, {t['outcome']}, {len(path) * dt_s:.0f} s")
    by_mode = {m: summarize([r for r in records if r["wind_mode"] == m]) for m in plan}
    by_speed = by_inlet_speed(records, plan, DroneConfig().top_airspeed_ms)
    save_json_atomic(out / "eval.json", {
        **summary, "by_wind_mode": by_mode, "by_inlet_speed": by_speed, "args": dataclasses.asdict(cfg),
        "wall_s": time.monotonic() - t0, "train_config": train_cfg.to_json_dict() if train_cfg else None,
        "shield": dataclasses.asdict(shield if shield is not None else pilot_shield(spec, train_cfg)),
        "episodes_detail": records})
    return summary


def main(argv: list[str] | None = None) -> int:
    cfg = parse_config(argv)
    try:
        summary = evaluate(cfg)          # checks every input first (eval_cli.validate_inputs)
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
