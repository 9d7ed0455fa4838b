"""The safety filter (trainer/shield.py): hand-computed projections, and real still-air episodes in which a
straight-to-target pilot, which crashes without it, does not collide with it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from sim_server.observation import DISTRICT_KEY
from trainer.config import ShieldConfig, TrainConfig
from trainer.shield import obstacle_directions
from trainer.shield import shield_actions as _shield_actions

L = 914.4
TOP = 13.4
ON = ShieldConfig(enabled=True)       # gain 0.5 /s, margin 4 m


def shield_actions(raw: torch.Tensor, actions: torch.Tensor, cfg: ShieldConfig) -> torch.Tensor:
    """The filter in the standard district (side L) with the Mavic's top airspeed."""
    return _shield_actions(raw, actions, cfg, district_m=L, top_airspeed_ms=TOP)


def _obs(box_lo_m: tuple[float, float] | None = None, box_hi_m: tuple[float, float] | None = None,
         pos_m: tuple[float, float] = (457.2, 457.2), drift_ms: tuple[float, float] = (0.0, 0.0)) -> torch.Tensor:
    """One raw observation: optionally box 0 with footprint [lo, hi] relative to the drone (z 0..100 m)."""
    o = torch.zeros(1, 87)
    if box_lo_m is not None and box_hi_m is not None:
        v = torch.zeros(8, 3)
        for k in range(8):
            v[k, 0] = box_hi_m[0] if k & 1 else box_lo_m[0]
            v[k, 1] = box_hi_m[1] if k & 2 else box_lo_m[1]
            v[k, 2] = 100.0 if k & 4 else 0.0
        o[0, :24] = (v / 100.0).reshape(-1)
    o[0, 78], o[0, 79] = pos_m[0] / L, pos_m[1] / L
    o[0, 81], o[0, 82] = drift_ms[0] / TOP, drift_ms[1] / TOP
    return o


def test_wall_ahead_limits_the_approach_speed() -> None:
    obs = _obs((10.0, -20.0), (50.0, 20.0))          # wall 10 m east: limit 0.5 * (10 - 4) = 3 m/s
    out = shield_actions(obs, torch.tensor([[1.0, 0.0, 0.3]]), ON)
    assert out[0].tolist() == pytest.approx([3.0 / TOP, 0.0, 0.3], abs=1e-6)


def test_wind_towards_the_wall_is_compensated() -> None:
    obs = _obs((10.0, -20.0), (50.0, 20.0), drift_ms=(2.0, 0.0))   # ground = airspeed + 2 m/s -> airspeed 1
    out = shield_actions(obs, torch.tensor([[1.0, 0.0, 0.0]]), ON)
    assert out[0, 0].item() == pytest.approx(1.0 / TOP, abs=1e-6)
    push = _obs((6.0, -20.0), (50.0, 20.0), drift_ms=(5.0, 0.0))   # limit 1 m/s, wind 5: fly 4 m/s away
    out = shield_actions(push, torch.zeros(1, 3), ON)
    assert out[0, 0].item() == pytest.approx(-4.0 / TOP, abs=1e-6)


def test_tangential_and_receding_commands_pass_unchanged() -> None:
    obs = _obs((10.0, -20.0), (50.0, 20.0))
    a = torch.tensor([[0.0, 1.0, 0.0], [-0.7, 0.2, 0.0]])
    assert torch.allclose(shield_actions(obs.expand(2, 87), a, ON), a)
    far = _obs((100.0, -20.0), (150.0, 20.0))        # limit 48 m/s > top speed: nothing to do
    assert torch.allclose(shield_actions(far, torch.tensor([[1.0, 0.0, 0.0]]), ON), torch.tensor([[1.0, 0.0, 0.0]]))


def test_district_edge_is_a_wall() -> None:
    obs = _obs(pos_m=(5.0, 400.0))                   # 5 m from the west edge: limit 0.5 m/s westwards
    out = shield_actions(obs, torch.tensor([[-1.0, 0.0, 0.0]]), ON)
    assert out[0, 0].item() == pytest.approx(-0.5 / TOP, abs=1e-6)
    u, d, ok = obstacle_directions(obs, L)
    assert d[0, 3].item() == pytest.approx(5.0, abs=1e-3) and not ok[0, :3].any() and ok[0, 3:].all()


def test_output_respects_the_action_bounds() -> None:
    obs = _obs((6.0, -20.0), (50.0, 20.0), drift_ms=(20.0, 0.0))   # would need 19 m/s away: clipped to 1
    out = shield_actions(obs, torch.tensor([[3.0, 0.0, -4.0]]), ON)
    assert float(out[0, :2].norm()) <= 1.0 + 1e-6 and out[0, 2].item() == -1.0


def test_config_is_saved_and_old_configs_load_without_it() -> None:
    cfg = TrainConfig(shield=ShieldConfig(enabled=True, margin_m=3.0))
    assert TrainConfig.from_json_dict(cfg.to_json_dict()) == cfg
    assert TrainConfig().shield.enabled          # new runs train and fly with the filter
    d = TrainConfig().to_json_dict()
    del d["shield"]
    assert not TrainConfig.from_json_dict(d).shield.enabled
    with pytest.raises(ValueError, match="gain_per_s > 0"):
        ShieldConfig(gain_per_s=0.0)


def _fly_straight(shield: ShieldConfig | None, blind: bool = False) -> list[str]:
    """Outcomes of 6 still-air episodes flown straight at the target (with or without the filter); ``blind``:
    the drone perceives no building (perception range 1 m)."""
    from sim_server.tasks import eval_task
    from trainer.envs import make_env, make_sim_config

    extra: dict = {"perception": {"max_range_m": 1.0}} if blind else {}
    env = make_env(make_sim_config(6, 5, eval_task("none"), "none",
                                   layout_seed0=10 ** 9 + 500, n_layouts=6, **extra), shield=shield)
    outcome: list[str | None] = [None] * 6
    obs = env.get_observations()["policy"]
    for _ in range(1000):
        to_target = obs[:, 72:74]
        a = torch.cat([to_target / to_target.norm(dim=-1, keepdim=True).clamp_min(1e-6), torch.zeros(6, 1)], -1)
        o, _, dones, extras = env.step(a)
        obs = o["policy"]
        for j, i in enumerate(np.nonzero(dones.numpy() > 0)[0]):
            if outcome[i] is None:
                log = extras["log"]
                outcome[i] = next(k for k in ("success", "collision", "timeout", "out_of_bounds")
                                  if log[f"Metrics/{k}_rate"][j] > 0.5)
        if all(x is not None for x in outcome):
            break
    env.close()
    return [x or "running" for x in outcome]


def test_straight_pilot_stops_colliding_with_the_filter() -> None:
    bare, safe = _fly_straight(None), _fly_straight(ON)
    assert bare.count("collision") >= 3, bare
    assert safe.count("collision") == 0, safe


def test_a_blind_drone_is_kept_off_the_walls_by_the_map() -> None:
    """Perceiving nothing, the filter of the drone's own senses lets the straight pilot crash; with the map's
    4 nearest footprints (``map_keep``) none of the 6 collides."""
    blind = _fly_straight(ON, blind=True)
    mapped = _fly_straight(replace(ON, map_keep=4), blind=True)
    assert blind.count("collision") >= 3, blind
    assert mapped.count("collision") == 0, mapped


def test_map_footprints_are_the_nearest_of_the_layout() -> None:
    """MapFootprints on a real env: the k nearest footprints to the observed position, by hand from the scene."""
    from sim_server.tasks import eval_task
    from trainer.envs import make_env, make_sim_config
    from trainer.shield import MapFootprints

    env = make_env(make_sim_config(2, 3, eval_task("none"), "none"))
    try:
        mf = MapFootprints(env, 3)
        obs = env.get_observations()
        rects, ok = mf.nearest(obs["policy"], obs[DISTRICT_KEY])
        st = env.privileged()
        for i, sc in enumerate(env.scenes([0, 1])):
            r = np.asarray(sc.rects_m, np.float64)
            p = st.pos_w_m[i, :2]
            d = np.linalg.norm(np.clip(p, r[:, :2], r[:, 2:]) - p, axis=1)
            want = r[np.argsort(d)[:3]]
            np.testing.assert_allclose(rects[i].numpy(), want, atol=0.05)
            assert bool(ok[i].all())
    finally:
        env.close()
    with pytest.raises(ValueError, match="map_keep"):
        ShieldConfig(map_keep=-1)


def test_stuck_recovery_flies_a_hovering_pilot_home() -> None:
    """A pilot that only hovers (zero commands) never arrives; with the stuck recovery's terminal approach
    reaching the whole district (trainer/escape.py) the filtered straight flight takes over after the 10 s window."""
    from sim_server.tasks import eval_task
    from trainer.envs import make_env, make_sim_config

    outcomes = {}
    for escape in (False, True):
        cfg = ShieldConfig(enabled=True, escape=escape, escape_detour_s=0.0, escape_terminal_m=2000.0)
        env = make_env(make_sim_config(4, 5, eval_task("none"), "none",
                                       layout_seed0=10 ** 9 + 500, n_layouts=4), shield=cfg)
        first: list[str | None] = [None] * 4
        try:
            for _ in range(905):                     # the 180 s limit is 900 steps
                _, _, dones, extras = env.step(torch.zeros(4, 3))
                for j, i in enumerate(np.nonzero(dones.numpy() > 0)[0]):
                    if first[i] is None:
                        log = extras["log"]
                        first[i] = next(k for k in ("success", "collision", "timeout", "out_of_bounds")
                                        if log[f"Metrics/{k}_rate"][j] > 0.5)
        finally:
            env.close()
        outcomes[escape] = first
    assert outcomes[False] == ["timeout"] * 4
    assert outcomes[True].count("success") >= 2 and "collision" not in outcomes[True]
