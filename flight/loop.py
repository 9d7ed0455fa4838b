"""The one flight loop: fly a pilot in a vectorised env until every env has flown its quota of episodes.

Any pilot (:class:`Pilot`: the trained policy, the planner, the hybrid) in any env with the simulator's interface
(``sim_server.vec_env.DistrictVecEnv`` or a wrapper such as ``trainer.shield.ShieldedEnv``): the env draws its own
episodes (random districts of an evaluation) or flies fixed scenarios (``flight.batch.scenario_env``, quota 1).
Episodes are assigned to the envs up front (a fixed quota per env), so short (crashing) episodes are not
over-represented. One record per counted episode: env, outcome (``sim_server.outcomes``), time_s, path_m, the
paper's reward (Eq. 4-11) summed over the episode, the inlet wind; with ``keep_scenarios`` also the
:class:`flight.scenario.Scenario` it was (for a replay by another pilot).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from flight.scenario import Scenario, scenario_of_scene
from sim_server.outcomes import outcome_of


class Pilot(Protocol):
    """What the loop flies: ``pilot(obs) -> (N, 3) actions`` and ``pilot.reset(dones)`` at episode ends."""

    def __call__(self, obs: Any, stochastic_output: bool = False) -> Any: ...

    def reset(self, dones: Any = None) -> None: ...


class Progress(Protocol):
    def update(self, n: int = 1) -> Any: ...


def fly_episodes(pilot: Pilot, env: Any, n_episodes: int, progress: Progress, *, plot_budget: int = 0,
                 max_steps: int | None = None, stochastic: bool = False, plot_envs: set[int] | None = None,
                 keep_scenarios: bool = False) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Fly ``n_episodes`` (fixed quota per env); returns (episode records, trajectory records for plots).

    ``stochastic``: actions sampled from the policy's Gaussian (torch's global generator) instead of its mean.
    ``plot_envs``: record the path of the first episode of exactly these env ids (else the first ``plot_budget``).
    ``max_steps``: a bound on the loop (default: three time limits per quota), an error if it is reached."""
    import torch

    k = env.num_envs
    quota = np.array([n_episodes // k + (1 if i < n_episodes % k else 0) for i in range(k)])
    if max_steps is None:
        max_steps = (int(quota.max()) + 2) * int(env.max_episode_length) + 10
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
            if keep_scenarios:
                scenario_of[i] = scenario_of_scene(sc, st.start_w_m[i], st.target_w_m[i])
            wanted = (i in plot_envs and done_count[i] == 0) if plot_envs is not None else (
                len(trajs) + len(live) < plot_budget and done_count[i] < quota[i])
            if wanted:
                live[i] = {"env": i, "inlet": wind_of[i], "path": [st.pos_w_m[i].copy()],
                           "target": st.target_w_m[i].copy(), "buildings": np.array(sc.rects_m),
                           "size": sc.district_size_m, "ux": sc.wind_ux_ms, "uy": sc.wind_uy_ms}

    obs = env.get_observations()
    pilot.reset()
    begin(list(range(k)))
    steps = 0
    with torch.inference_mode():
        while (done_count < quota).any():
            if steps >= max_steps:
                raise RuntimeError(f"the flight did not finish {n_episodes} episodes in {max_steps} steps; an "
                                   "episode should end by its time limit: check the sim's TaskConfig")
            actions = pilot(obs, stochastic_output=True) if stochastic else pilot(obs)
            obs, rew, dones, extras = env.step(actions)
            pilot.reset(dones)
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
                outcome = outcome_of(log, j)
                rec = {"env": int(i), "outcome": outcome, "time_s": float(log["Metrics/episode_time_s"][j]),
                       "path_m": float(log["Metrics/path_m"][j]), "reward": float(ret[i]),
                       "inlet_speed_ms": wind_of[int(i)][0], "inlet_angle_deg": wind_of[int(i)][1]}
                if keep_scenarios:
                    rec["scenario"] = scenario_of[int(i)]
                records.append(rec)
                done_count[i] += 1
                progress.update(1)
                if i in live:
                    t = live.pop(int(i))
                    t["outcome"] = outcome
                    t["steps"] = len(t["path"]) - 1
                    trajs.append(t)
            ret[ids] = 0.0
            begin([int(i) for i in ids])
    return records, trajs
