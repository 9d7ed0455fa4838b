"""What is flyable: the privileged planner replays every evaluation episode (same layout, wind field, start and
target), so the policy's success can be read on the episodes that can be won (``success_rate_feasible``).

Why: the evaluation draws headwinds up to 20 m/s against a drone whose top airspeed is 13.4 m/s; towards a target
in the open nobody can fly them. The planner (trainer/expert.py) knows the whole layout and wind field; an episode
it wins is feasible, and the policy's share of those is the honest headline. The full distribution stays beside it.

The replay: each recorded scenario becomes one env of a batch (its layout as a file, ``SimConfig.env_layout_files``;
its field, ``PerEnvFieldWind``), the drone is put at the recorded start with the recorded target
(``DistrictVecEnv.place``), and the planner flies one episode per env with the evaluation's time limit. Results are
cached under ``runs/eval_cache/`` by a key of the scenarios and the planner's settings, so a repeated evaluation
(same seed, same episodes) pays for the planner once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from trainer.config import save_json_atomic

CACHE_DIR = Path("runs/eval_cache")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One evaluation episode as flown: its scene (``sim_server.privileged.Scene``), start and target (m)."""

    scene: Any
    start_w_m: np.ndarray
    target_w_m: np.ndarray


def scenario_key(scenarios: list[Scenario], max_episode_s: float | None, extra: str = "") -> str:
    """A hex key of the scenarios' content (layouts, fields, starts, targets) and the time limit."""
    h = hashlib.blake2b(digest_size=12)
    for s in scenarios:
        h.update(np.array([s.scene.layout_key, s.scene.field_key], np.uint64).tobytes())
        h.update(np.round(np.concatenate([s.start_w_m, s.target_w_m]), 4).tobytes())
    h.update(f"{max_episode_s}|{extra}".encode())
    return h.hexdigest()


def _layout_file(scene: Any, folder: Path) -> str:
    from protocol.layout import Layout

    path = folder / f"layout_{scene.layout_key:x}.json"
    if not path.exists():
        lay = Layout(np.asarray(scene.rects_m, np.float64), np.asarray(scene.heights_m, np.float64),
                     float(scene.district_size_m))
        path.write_text(json.dumps(lay.to_json_dict()), encoding="utf-8")
    return str(path)


def _fly_batch(batch: list[Scenario], windy: bool, folder: Path, seed: int, max_episode_s: float | None) -> list[str]:
    """Planner outcomes of one batch (all windy or all still air), in the batch's order."""
    import torch
    from tqdm import tqdm

    from protocol.layout import WindCondition
    from protocol.schemas import WindField
    from sim_server.wind import PerEnvFieldWind
    from trainer.curriculum import PhaseTask
    from trainer.envs import make_env, make_sim_config, sim_task
    from trainer.evaluate import ExpertPilot, run_mode

    n = len(batch)
    files = tuple(_layout_file(s.scene, folder) for s in batch)
    if windy:
        fields = [WindField(ux=np.array(s.scene.wind_ux_ms), uy=np.array(s.scene.wind_uy_ms),
                            dx_m=s.scene.district_size_m / s.scene.wind_ux_ms.shape[0],
                            wind=WindCondition(s.scene.inlet_angle_deg, s.scene.inlet_speed_ms), model="replay")
                  for s in batch]
    else:
        fields = [WindField.uniform(WindCondition(0.0, 0.0))]
    task = PhaseTask("random" if windy else "none", False, False, (1.3, 20.0))
    cfg = make_sim_config(n, seed, task, wind_source="none", env_layout_files=files)
    if max_episode_s is not None:
        cfg = dataclasses.replace(cfg, task=sim_task(task, max_episode_s))
    env = make_env(cfg, wind=PerEnvFieldWind(fields))
    try:
        env.place(np.arange(n), np.stack([s.start_w_m for s in batch]), np.stack([s.target_w_m for s in batch]))
        torch.manual_seed(seed)
        with tqdm(total=n, desc="planner replay", unit="ep", leave=False, dynamic_ncols=True) as bar:
            recs, _ = run_mode(ExpertPilot(env), env, n, 0, 3 * int(env.max_episode_length) + 10, bar)
    finally:
        env.close()
    out = [""] * n
    for r in recs:
        out[r["env"]] = r["outcome"]
    return out


def planner_outcomes(scenarios: list[Scenario], max_episode_s: float | None, batch_envs: int = 25, seed: int = 0,
                     cache_dir: Path | None = CACHE_DIR) -> list[str]:
    """The planner's outcome ("success", "timeout", ...) on each scenario, in order; cached by content."""
    key = scenario_key(scenarios, max_episode_s, f"batch={batch_envs}|seed={seed}")
    path = None if cache_dir is None else Path(cache_dir) / f"planner_{key}.json"
    if path is not None and path.is_file():
        cached = json.loads(path.read_text(encoding="utf-8"))
        if len(cached.get("outcomes", [])) == len(scenarios):
            return list(cached["outcomes"])
    outcomes = [""] * len(scenarios)
    with tempfile.TemporaryDirectory(prefix="windsar-replay-") as tmp:
        for windy in (False, True):
            idx = [k for k, s in enumerate(scenarios) if (s.scene.wind_ux_ms is not None) == windy]
            for b in range(0, len(idx), batch_envs):
                part = idx[b: b + batch_envs]
                for k, o in zip(part, _fly_batch([scenarios[k] for k in part], windy, Path(tmp), seed + b,
                                                 max_episode_s)):
                    outcomes[k] = o
    if path is not None:
        save_json_atomic(path, {"key": key, "episodes": len(scenarios), "outcomes": outcomes})
    return outcomes


def feasibility_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Planner success and the policy's success on the planner's wins, for records carrying ``planner_outcome``
    (empty when none do)."""
    rec = [r for r in records if r.get("planner_outcome")]
    if not rec:
        return {}
    wins = [r for r in rec if r["planner_outcome"] == "success"]
    both = sum(r["outcome"] == "success" for r in wins)
    beyond = sum(r["outcome"] == "success" and r["planner_outcome"] != "success" for r in rec)
    return {"planner_success_rate": len(wins) / len(rec), "feasible_episodes": len(wins),
            "success_rate_feasible": both / len(wins) if wins else None,
            "policy_wins_planner_lost": beyond}
