"""trainer/escape.py: the stuck recovery, hand-computed on synthetic observations (1 Hz control, 3 s window)."""

from __future__ import annotations

import pytest
import torch

from sim_server.observation import DRIFT_SLICE, OBS_DIM, TARGET_SLICE
from trainer.escape import StuckEscape

L_M = 100.0        # district side of the synthetic observations
TOP, CLIMB = 10.0, 5.0


def _obs(offset_m: list[list[float]], drift_ms: list[list[float]] | None = None) -> torch.Tensor:
    raw = torch.zeros(len(offset_m), OBS_DIM)
    raw[:, TARGET_SLICE] = torch.tensor(offset_m) / L_M
    if drift_ms is not None:
        raw[:, DRIFT_SLICE.start:DRIFT_SLICE.start + 2] = torch.tensor(drift_ms) / TOP
    return raw


def _escape(n: int = 1, detour_s: float = 2.0, terminal_m: float = 50.0) -> StuckEscape:
    return StuckEscape(n, 1.0, window_s=3.0, min_progress_m=5.0, detour_s=detour_s, terminal_m=terminal_m,
                       top_airspeed_ms=TOP, max_climb_ms=CLIMB)


def _side(n: int = 1) -> torch.Tensor:
    return torch.full((n, 1), L_M)


def test_progressing_drone_is_left_alone() -> None:
    esc, policy = _escape(), torch.tensor([[0.3, -0.2, 0.1]])
    for k in range(10):                     # closes 6 m per step: 18 m per 3 s window >= 5 m
        out = esc(_obs([[300.0 - 6.0 * k, 0.0, 0.0]]), policy, _side())
        assert torch.equal(out, policy)
    assert int(esc.triggered[0]) == 0


def test_stuck_near_target_flies_straight_at_it() -> None:
    """20 m east and 4 m above, no progress for 4 steps (> the 3-step window): ground velocity 20 / 2 s = 10 m/s
    east, with a 2 m/s drift north subtracted: airspeed (10, -2) / 10 -> (1.0, -0.2), norm 1.02 -> scaled to 1;
    climb 4 m / 2 s = 2 m/s -> 0.4 of 5 m/s."""
    esc, policy = _escape(), torch.tensor([[0.0, 0.0, 0.0]])
    raw = _obs([[20.0, 0.0, 4.0]], [[0.0, 2.0]])
    outs = [esc(raw, policy, _side()) for _ in range(5)]
    assert all(torch.equal(o, policy) for o in outs[:3])
    n = (1.0 ** 2 + 0.2 ** 2) ** 0.5
    assert outs[4] == pytest.approx(torch.tensor([[1.0 / n, -0.2 / n, 0.4]]), abs=1e-6)
    assert int(esc.triggered[0]) == 1


def test_detours_alternate_sides_and_grow() -> None:
    """Target 300 m east, stuck; the drone is at the district's SW corner, so the first detour goes towards the
    centre: north (+y, the target direction turned +90 deg), even with the drift pushing south, for 2 steps, then the policy flies again; on the 4th step of a fresh window (more
    than 3 steps of policy flight without progress) the second detour goes south for ceil(2 x 1.5) = 3 steps."""
    esc, policy = _escape(detour_s=2.0), torch.tensor([[0.5, 0.0, 0.25]])
    raw = _obs([[300.0, 0.0, 0.0]], [[0.0, -1.0]])
    xy = [tuple(round(v, 6) for v in esc(raw, policy, _side())[0, :2].tolist()) for _ in range(14)]
    north, south, pol = (0.0, 1.0), (0.0, -1.0), (0.5, 0.0)
    assert xy == [pol] * 3 + [north, north] + [pol] * 3 + [south] * 3 + [pol] * 3
    out = esc(raw, policy, _side())
    assert float(out[0, 2]) == 0.25          # the climb command stays the policy's


def test_no_detours_when_disabled_and_clear_forgets() -> None:
    esc = _escape(n=2, detour_s=0.0)
    policy = torch.zeros(2, 3)
    raw = _obs([[300.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    for _ in range(5):
        out = esc(raw, policy, _side(2))
    assert torch.equal(out[0], policy[0])                     # far and stuck: no detour configured
    assert float(out[1, 0]) > 0.9                              # near and stuck: the terminal approach
    esc.clear(torch.tensor([1]))
    assert torch.equal(esc(raw, policy, _side(2))[1], policy[1])


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="window_s"):
        StuckEscape(1, 5.0, window_s=0.0, min_progress_m=5.0, detour_s=1.0, terminal_m=50.0, top_airspeed_ms=TOP,
                    max_climb_ms=CLIMB)
    with pytest.raises(ValueError, match="growth"):
        StuckEscape(1, 5.0, window_s=1.0, min_progress_m=5.0, detour_s=1.0, terminal_m=50.0, top_airspeed_ms=TOP,
                    max_climb_ms=CLIMB, growth=0.5)


def test_growth_sets_the_length_of_further_detours() -> None:
    """growth 2: the second detour lasts ceil(2 x 2) = 4 steps (1.5 would give 3); growth 1: all last 2."""
    raw, policy = _obs([[300.0, 0.0, 0.0]]), torch.tensor([[0.5, 0.0, 0.0]])
    for growth, n_second in ((2.0, 4), (1.0, 2)):
        esc = StuckEscape(1, 1.0, window_s=3.0, min_progress_m=5.0, detour_s=2.0, terminal_m=50.0,
                          top_airspeed_ms=TOP, max_climb_ms=CLIMB, growth=growth)
        ys = [round(float(esc(raw, policy, _side())[0, 1]), 6) for _ in range(16)]
        assert ys[3:5] == [1.0, 1.0] and ys[5:8] == [0.0] * 3
        assert ys[8:8 + n_second] == [-1.0] * n_second and ys[8 + n_second] == 0.0


def test_first_detour_turns_away_from_the_near_edge() -> None:
    """The same stuck drone near the NE corner (x = y = 0.9 L): the centre lies south-west, so the first detour
    goes south (the target direction, east, turned -90 deg)."""
    from sim_server.observation import POS_SLICE

    esc, policy = _escape(detour_s=2.0), torch.zeros(1, 3)
    raw = _obs([[300.0, 0.0, 0.0]])
    raw[:, POS_SLICE.start:POS_SLICE.start + 2] = 0.9
    outs = [esc(raw, policy, _side()) for _ in range(4)]
    assert outs[3][0, :2].tolist() == [0.0, -1.0]


def test_training_refuses_the_recovery() -> None:
    from trainer.config import ShieldConfig, TrainConfig

    with pytest.raises(ValueError, match="evaluation-time layer"):
        TrainConfig(shield=ShieldConfig(escape=True))
