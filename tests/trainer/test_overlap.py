"""trainer/overlap.py in the real training loop (the sim's VecEnv, phase 1, no wind server): one overlapped
iteration equals the sequential one bit for bit, the lag is one update, errors surface, checkpoints are final."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from trainer.config import ImitationConfig, PPOConfig, TrainConfig
from trainer.curriculum import task_for_phase
from trainer.envs import make_env, make_sim_config
from trainer.runner import LATEST, CurriculumRunner

torch.set_num_threads(1)


def _runner(tmp: Path, overlap: bool) -> CurriculumRunner:
    cfg = TrainConfig(num_envs=4, num_steps_per_env=8, seed=0, save_every=10**9, overlap_update=overlap,
                      imitation=ImitationConfig(iterations=0), ppo=PPOConfig(num_mini_batches=2,
                                                                              num_learning_epochs=2))
    env = make_env(make_sim_config(4, 0, task_for_phase(1, 0, cfg.curriculum), wind_source="none"),
                   shield=cfg.shield)
    torch.manual_seed(0)
    return CurriculumRunner(env, cfg, tmp)


def _params(m: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in m.state_dict().values()]


def test_first_overlapped_iteration_equals_sequential(tmp_path: Path) -> None:
    """A train() call's first iteration acts with the newest weights, so one iteration is the same computation."""
    out = {}
    for overlap in (False, True):
        r = _runner(tmp_path / str(overlap), overlap)
        try:
            r.train(1, progress=False)
            out[overlap] = _params(r.alg.actor) + _params(r.alg.critic)
        finally:
            r.env.close()
    assert all(torch.equal(a, b) for a, b in zip(out[False], out[True]))


def test_lag_of_one_update_and_final_sync(tmp_path: Path) -> None:
    r = _runner(tmp_path, overlap=True)
    seen: list[tuple[bool, bool]] = []

    def probe() -> bool:
        ov = r.overlap
        same = all(torch.equal(a, b) for a, b in zip(_params(ov.behaviour.actor), _params(r.alg.actor)))
        seen.append((ov.pending, same))
        return False

    try:
        before = _params(r.alg.actor)
        r.train(3, progress=False, should_stop=probe)
        # after every iteration an update is in flight, and the behaviour copy flies the weights before it
        assert [p for p, _ in seen] == [True, True, True]
        assert not r.overlap.pending
        after = _params(r.alg.actor)
        assert not all(torch.equal(a, b) for a, b in zip(before, after))
        assert all(torch.equal(a, b) for a, b in zip(_params(r.overlap.behaviour.actor), after))
        # the checkpoint written at the end holds the finished update
        saved = torch.load(tmp_path / LATEST, weights_only=False)
        assert saved["iter"] == 3
        assert all(torch.equal(a, b) for a, b in zip(saved["actor_state_dict"].values(), after))
    finally:
        r.env.close()


def test_update_error_surfaces_in_the_loop(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    r = _runner(tmp_path, overlap=True)

    def broken() -> dict:
        raise ValueError("boom in the update")

    try:
        monkeypatch.setattr(r.alg, "update", broken)
        with pytest.raises(RuntimeError, match="overlapped PPO update failed.*boom"):
            r.train(2, progress=False)
    finally:
        r.env.close()


def test_config_refuses_two_threads_with_overlap() -> None:
    with pytest.raises(ValueError, match="torch_threads=1"):
        TrainConfig(overlap_update=True, torch_threads=2)
    assert dataclasses.replace(TrainConfig(), overlap_update=True).overlap_update


def test_overlapped_run_resumes(tmp_path: Path) -> None:
    """The CLI with --overlap-update: checkpoints after the pending update; --resume continues the count."""
    import json

    from trainer.train import main as train_main

    run = tmp_path / "ov"
    args = ["--quick", "--num-envs", "4", "--steps-per-env", "8", "--no-progress", "--imitation-iterations", "0",
            "--overlap-update", "--run-dir", str(run)]
    assert train_main(args + ["--iterations", "2"]) == 0
    assert train_main(args + ["--iterations", "2", "--resume"]) == 0
    meta = json.loads((run / "latest.json").read_text())
    assert meta["iteration"] == 4 and meta["train_config"]["overlap_update"] is True
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in lines] == [0, 1, 2, 3]


def test_cli_flags_reach_the_config(tmp_path: Path, capsys) -> None:
    """--perception, --ppo-epochs and --overlap-update land in the saved TrainConfig (and --layout keeps the
    perception override); a resumed checkpoint without them keeps its own settings."""
    from trainer.train_cli import parse_args, resolve_config

    cfg, _, _ = resolve_config(parse_args(["--run-dir", str(tmp_path / "a"), "--perception", "camera",
                                           "--ppo-epochs", "2", "--overlap-update",
                                           "--layout", "data/manhattan/manhattan.json"]))
    assert cfg.sim_overrides["perception"] == {"mode": "camera"}
    assert cfg.sim_overrides["layout_file"] == "data/manhattan/manhattan.json"
    assert cfg.ppo.num_learning_epochs == 2 and cfg.overlap_update
    plain, _, _ = resolve_config(parse_args(["--run-dir", str(tmp_path / "b")]))
    assert plain.ppo.num_learning_epochs == 4 and not plain.overlap_update and "perception" not in plain.sim_overrides
    with pytest.raises(SystemExit) as e:
        resolve_config(parse_args(["--run-dir", str(tmp_path / "c"), "--ppo-epochs", "0"]))
    assert e.value.code == 2 and "--ppo-epochs: expected an integer >= 1" in capsys.readouterr().err


def test_evaluate_uses_the_checkpoint_perception(tmp_path: Path) -> None:
    """trainer.evaluate flies a camera-trained checkpoint with the camera unless --perception says otherwise."""
    from trainer.pilots import trained_perception
    from trainer.train import main as train_main

    run = tmp_path / "cam"
    assert train_main(["--quick", "--num-envs", "2", "--steps-per-env", "4", "--no-progress", "--iterations", "1",
                       "--perception", "camera", "--run-dir", str(run)]) == 0
    assert trained_perception(str(run / LATEST)) == "camera"
    assert trained_perception("checkpoints/policy.pt") == "oracle"
