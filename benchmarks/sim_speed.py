"""Simulator throughput: env-steps/s of DistrictVecEnv with wind on, oracle (1, 16, 64, 256 envs) and camera
(16 envs) perception, next to the baseline measured in the same run: a plain loop over one-env gymnasium envs
(``WindSAR-District-v0``, one PyBullet DIRECT client each, the same dynamics/perception/reward).

    flock /tmp/windsar-heavy.lock .venv/bin/python -m benchmarks.sim_speed [--quick]

Actions: a noisy goal-seeking pilot (unit vector to the target + seeded N(0, 0.7) noise, clipped by the env), so
episodes have realistic lengths (crashes, timeouts and successes all occur; pure noise crashes within ~60 steps and
then measures mostly resets). Uniform wind with per-episode direction U(0, 360) and speed U(1.3, 20) m/s,
auto-resets included. The layout pool (256 random districts) is generated before timing (~3 ms each), and
``reset_ms_per_env`` reports what a new episode costs. Writes results/sim_speed.json (keys steps_per_s_oracle_64,
steps_per_s_camera_16, baseline_steps_per_s, speedup_vs_baseline, plus every row and the config).
The headline keys take the faster of 1 and 2 worker processes (both are reported: ``*_1worker``, ``*_2workers``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from protocol.layout import DISTRICT_SIZE_M
from sim_server.config import PerceptionConfig, SimConfig, TaskConfig
from sim_server.gym_env import DistrictEnv
from sim_server.observation import POS_SLICE, TARGET_SLICE
from sim_server.vec_env import DistrictVecEnv

NOISE = 0.7


def _pilot(pos: np.ndarray, target: np.ndarray, noise: np.ndarray) -> np.ndarray:
    d = target - pos
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-6) + NOISE * noise


def _vec_rate(cfg: SimConfig, seconds: float, warmup_steps: int) -> tuple[float, int, int]:
    env = DistrictVecEnv(cfg)
    try:
        env.warm_layouts()
        rng = np.random.default_rng(cfg.seed)
        n = cfg.num_envs
        scale_pos = np.array([DISTRICT_SIZE_M, DISTRICT_SIZE_M, cfg.drone.ceiling_m])   # obs x, y / L, z / ceiling

        def act() -> torch.Tensor:
            # the pilot reads the target offset and position from the observation (works with workers too)
            o = env._obs.astype(np.float64)
            pos = o[:, POS_SLICE] * scale_pos
            return torch.from_numpy(_pilot(pos, pos + o[:, TARGET_SLICE] * DISTRICT_SIZE_M,
                                           rng.standard_normal((n, 3))))

        for _ in range(warmup_steps):
            env.step(act())
        steps, dones, t0 = 0, 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(10):
                dones += int(env.step(act())[2].sum())
            steps += 10
        dt = time.perf_counter() - t0
        return steps * n / dt, steps * n, dones
    finally:
        env.close()


def _reset_cost(cfg: SimConfig, rounds: int = 20) -> float:
    """Milliseconds per env of a new episode (new layout from the warm pool, spawn, wind field)."""
    from sim_server.core import DistrictCore

    core = DistrictCore(cfg)
    try:
        core.provider.warm()
        ids = np.arange(cfg.num_envs)
        core.reset(ids)
        t0 = time.perf_counter()
        for _ in range(rounds):
            core.reset(ids)
        return (time.perf_counter() - t0) / (rounds * cfg.num_envs) * 1e3
    finally:
        core.close()


def _baseline_rate(cfg: SimConfig, n_envs: int, seconds: float, warmup_steps: int) -> tuple[float, int]:
    envs = [DistrictEnv(replace(cfg, seed=cfg.seed + i)) for i in range(n_envs)]
    try:
        rng = np.random.default_rng(cfg.seed)
        for i, e in enumerate(envs):
            e.core.provider.warm()
            e.reset(seed=cfg.seed + i)

        def one_round() -> None:
            for e in envs:
                a = _pilot(e.core.pos, e.core.target, rng.standard_normal((1, 3)))[0].astype(np.float32)
                _, _, term, trunc, _ = e.step(np.clip(a, -1.0, 1.0))
                if term or trunc:
                    e.reset()

        for _ in range(warmup_steps):
            one_round()
        rounds, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            one_round()
            rounds += 1
        dt = time.perf_counter() - t0
        return rounds * n_envs / dt, rounds * n_envs
    finally:
        for e in envs:
            e.close()


def _camera_error(cfg: SimConfig, steps: int) -> dict[str, float]:
    """Camera boxes vs the true boxes (oracle) along random flights: vertex error (m) and wrong-building rate."""
    from sim_server.camera import compare_to_oracle
    from sim_server.core import DistrictCore

    core = DistrictCore(cfg)
    try:
        core.reset(np.arange(cfg.num_envs))
        rng = np.random.default_rng(cfg.seed)
        slots: float   # compare_to_oracle's counts are typed float
        nbox: float
        errs, wrong, slots, nbox = [], 0.0, 0, 0
        for _ in range(steps):
            _, term, trunc, _ = core.step(_pilot(core.pos, core.target, rng.standard_normal((cfg.num_envs, 3))))
            done = np.nonzero(term | trunc)[0]
            if done.size:
                core.reset(done)
            ids, verts, ok = core.perceive()
            oracle = core.oracle.visible_nearest(core.pos, core.yaw, core.rects, core.valid)
            st = compare_to_oracle(ids, verts, ok, oracle, core.rects, core.heights)
            if st["n_boxes"]:
                errs.append((st["vertex_error_m_mean"], st["n_boxes"]))
            wrong += st["wrong_building_rate"] * st["n_oracle_slots"] if st["n_oracle_slots"] else 0.0
            slots += st["n_oracle_slots"]
            nbox += st["n_boxes"]
        e = np.array(errs)
        return {"camera_vertex_error_m": float((e[:, 0] * e[:, 1]).sum() / e[:, 1].sum()),
                "camera_wrong_building_rate": wrong / max(slots, 1), "camera_boxes_compared": nbox}
    finally:
        core.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short timings (< 1 min in all)")
    ap.add_argument("--out", default="results/sim_speed.json")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    secs = 1.0 if args.quick else 4.0
    warm = 5 if args.quick else 30
    task = TaskConfig(wind_mode="random")            # the inlet speeds of INLET_SPEED_RANGE_MS
    base = SimConfig(seed=args.seed, wind_source="uniform", task=task, n_layouts=256)
    rows = []
    plan = [("oracle", n, 1) for n in (1, 16, 64, 256)] + [("oracle", 64, 2), ("oracle", 256, 2),
                                                            ("camera", 16, 1), ("camera", 16, 2), ("baseline", 16, 1)]
    for mode, n, w in tqdm(plan, desc="sim_speed"):
        if mode == "baseline":
            rate, steps = _baseline_rate(replace(base, num_envs=1), n, secs, warm)
            dones = -1
        else:
            cfg = replace(base, num_envs=n, workers=w, perception=PerceptionConfig(mode=mode))
            rate, steps, dones = _vec_rate(cfg, secs * (1.5 if n == 256 else 1.0), warm)
        rows.append({"mode": mode, "num_envs": n, "workers": w, "steps_per_s": rate, "steps_timed": steps,
                     "episodes_ended": dones})
    by1 = {(r["mode"], r["num_envs"]): r["steps_per_s"] for r in rows if r["workers"] == 1}
    by2 = {(r["mode"], r["num_envs"]): r["steps_per_s"] for r in rows if r["workers"] == 2}
    by = {k: max(v, by2.get(k, 0.0)) for k, v in by1.items()}
    reset_ms = _reset_cost(replace(base, num_envs=64))
    cam_err = _camera_error(replace(base, num_envs=16, perception=PerceptionConfig(mode="camera")),
                            20 if args.quick else 100)
    res = {
        "steps_per_s_oracle_1": by[("oracle", 1)],
        "steps_per_s_oracle_16": by[("oracle", 16)],
        "steps_per_s_oracle_64": by[("oracle", 64)],
        "steps_per_s_oracle_256": by[("oracle", 256)],
        "steps_per_s_oracle_64_1worker": by1[("oracle", 64)],
        "steps_per_s_oracle_64_2workers": by2[("oracle", 64)],
        "steps_per_s_camera_16_1worker": by1[("camera", 16)],
        "steps_per_s_camera_16_2workers": by2[("camera", 16)],
        "steps_per_s_camera_16": by[("camera", 16)],
        "baseline_steps_per_s": by[("baseline", 16)],
        "speedup_vs_baseline": by[("oracle", 64)] / by[("baseline", 16)],
        "reset_ms_per_env": reset_ms,
        **cam_err,
        "rows": rows,
        "config": {"sim": asdict(base), "quick": args.quick, "seconds_per_row": secs, "warmup_steps": warm,
                   "actions": f"goal-seeking + N(0, {NOISE}) noise, clipped in the env", "baseline": "16 x WindSAR-District-v0, "
                   "one PyBullet client each, stepped in a Python loop",
                   "torch_threads": 1, "cpu_count": os.cpu_count(), "python": platform.python_version(),
                   "load_avg_start": os.getloadavg()},
    }
    print(f"{'mode':<10}{'envs':>6}{'workers':>8}{'env-steps/s':>14}{'episodes':>10}")
    for r in rows:
        print(f"{r['mode']:<10}{r['num_envs']:>6}{r['workers']:>8}{r['steps_per_s']:>14.0f}{r['episodes_ended']:>10}")
    print(f"new episode: {reset_ms:.2f} ms per env")
    print(f"speedup oracle-64 vs baseline: {res['speedup_vs_baseline']:.2f}x")
    print(f"camera vs oracle: vertex error {res['camera_vertex_error_m']:.1f} m, wrong-building rate "
          f"{res['camera_wrong_building_rate']:.3f} over {res['camera_boxes_compared']} boxes")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=float))
    print(json.dumps({k: v for k, v in res.items() if k not in ("rows", "config")}))


if __name__ == "__main__":
    main()
