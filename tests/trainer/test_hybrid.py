"""trainer/hybrid.py: the policy flies until the stuck test fires, then the planner for the rest of the episode."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from sim_server.observation import DISTRICT_KEY, OBS_DIM, TARGET_SLICE
from trainer.hybrid import HybridPilot

L_M = 100.0


class _Const:
    def __init__(self, value: float) -> None:
        self.value, self.resets = value, 0

    def __call__(self, obs: TensorDict, stochastic_output: bool = False) -> torch.Tensor:
        return torch.full((obs.batch_size[0], 3), self.value)

    def reset(self, dones: object = None) -> None:
        self.resets += 1


def _obs(offsets_m: list[float]) -> TensorDict:
    raw = torch.zeros(len(offsets_m), OBS_DIM)
    raw[:, TARGET_SLICE.start] = torch.tensor(offsets_m) / L_M
    return TensorDict({"policy": raw, DISTRICT_KEY: torch.full((len(offsets_m), 1), L_M)}, batch_size=[len(offsets_m)])


def test_a_stuck_drone_is_handed_over_for_good_and_reset_by_its_episode_end() -> None:
    """1 Hz, 3 s window, 5 m: env 0 closes 6 m a step (never stuck), env 1 stays 300 m away: on step 4 (more than
    3 steps of flight without progress) it flies the planner (1.0), and keeps it even once it moves again."""
    pol, plan = _Const(0.0), _Const(1.0)
    hp = HybridPilot(pol, plan, 2, 1.0, window_s=3.0, min_progress_m=5.0, top_airspeed_ms=10.0, max_climb_ms=5.0)
    outs = [hp(_obs([300.0 - 6.0 * k, 300.0])) for k in range(5)]
    assert [float(o[1, 0]) for o in outs] == [0.0, 0.0, 0.0, 1.0, 1.0]
    assert all(float(o[0, 0]) == 0.0 for o in outs)
    assert float(hp(_obs([200.0, 100.0]))[1, 0]) == 1.0       # progress again: still the planner's
    assert hp.handovers == 1
    hp.reset(torch.tensor([0.0, 1.0]))                           # env 1's episode ended
    assert not bool(hp.handed.any()) and pol.resets == 1
    assert float(hp(_obs([200.0, 300.0]))[1, 0]) == 0.0


def test_evaluate_flies_the_hybrid_with_the_map_filter(tmp_path: Path) -> None:
    """``trainer.evaluate --pilot hybrid --map-filter 4``: real still-air episodes; eval.json records the filter
    with the map's footprints, and every episode ends."""
    import json

    from trainer.evaluate import main

    out = tmp_path / "e"
    assert main(["--pilot", "hybrid", "--map-filter", "4", "--wind", "none", "--episodes", "2", "--num-envs", "2",
                 "--plots", "0", "--no-feasibility", "--out", str(out)]) == 0
    d = json.loads((out / "eval.json").read_text())
    assert d["shield"]["map_keep"] == 4 and d["args"]["pilot"] == "hybrid"
    assert d["episodes"] == 2
