"""Low-fidelity labels: the fidelity tag through case files and stores, and the two-head surrogate."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from wind_server.data.augment import transform_layout, transform_scalar
from wind_server.data.cases import Case
from wind_server.data.store import load_store, save_store
from wind_server.surrogate.inference import Surrogate
from wind_server.surrogate.model import ModelConfig, SurrogateNet
from wind_server.surrogate.start import load_init
from wind_server.surrogate.train import TrainConfig, train


def _steady_copy(c: Case, k: int) -> Case:
    """A stand-in low-fidelity case on a rotated copy of the layout (a real steady label needs OpenFOAM)."""
    return replace(c, name=f"steady_{k}", layout=transform_layout(c.layout, 1), fidelity="steady",
                   solid=transform_scalar(c.solid, 1), ux=0.5 * c.ux, uy=0.5 * c.uy)


def test_store_keeps_fidelity_and_refuses_mixing(tmp_path: Path) -> None:
    from wind_server.data.store import load_all_cases
    real = load_all_cases()[:2]
    low = [_steady_copy(real[0], 0)]
    path = save_store(low, tmp_path / "steady.npz")
    assert [c.fidelity for c in load_store(path)] == ["steady"]
    assert {c.fidelity for c in real} == {"urans"}
    with pytest.raises(ValueError, match="never mix recipes"):
        save_store(real + low, tmp_path / "mixed.npz")


def test_two_heads_start_as_the_one_head_and_inference_uses_urans(tiny_checkpoint: Path) -> None:
    """A one-head checkpoint starting a two-head model: both heads give the old prediction; forward() (what the
    service traces) is the URANS head."""
    blob = torch.load(tiny_checkpoint, weights_only=True)
    cfg = replace(ModelConfig.from_json_dict(blob["model_config"]), fidelity_heads=True)
    two = SurrogateNet(cfg)
    load_init(two, str(tiny_checkpoint))
    one = Surrogate.load(tiny_checkpoint, precision="fp32").net
    x, air = torch.randn(2, 10, 128, 128), torch.ones(2, 1, 128, 128)
    with torch.inference_mode():
        ref, both, head0 = one(x, air), two.forward_heads(x, air), two(x, air)
    assert both.shape == (2, 6, 128, 128) and head0.shape == (2, 3, 128, 128)
    torch.testing.assert_close(both[:, :3], ref, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(both[:, 3:], ref, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(head0, ref, atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="does not fit"):
        load_init(SurrogateNet(replace(cfg, out_channels=2)), str(tiny_checkpoint))


def test_train_two_heads_on_low_fidelity_labels(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """One epoch of the real loop: 2 URANS cases x 8 + 2 steady districts x 8 on their own head; the exported
    model loads in the service's Surrogate and predicts 3 channels. pseudo_only trains on the steady ones alone."""
    from wind_server.data.store import load_all_cases
    real = load_all_cases()[:2]
    steady = tmp_path / "steady.npz"
    save_store([_steady_copy(real[0], 0), _steady_copy(real[1], 1)], steady)
    blob = torch.load(tiny_checkpoint, weights_only=True)
    mcfg = replace(ModelConfig.from_json_dict(blob["model_config"]), fidelity_heads=True)
    tcfg = TrainConfig(epochs=1, max_train_cases=2, pseudo=str(steady), pseudo_symmetries=8,
                       init_from=str(tiny_checkpoint), lr=1e-4)
    ck = tmp_path / "two.pt"
    train(tcfg, mcfg, False, ck, tmp_path / "state.pt")
    info = json.loads(ck.with_suffix(".json").read_text())
    assert info["samples_per_epoch"] == 2 * 8 + 2 * 8 and info["model_config"]["fidelity_heads"] is True
    assert len(info["normalisation"]["out_std"]) == 6
    s = Surrogate.load(ck, precision="fp32")
    out, _ = s.predict_world_normalised([real[0].layout], [real[0].wind])
    assert out.shape == (1, 3, 128, 128) and np.isfinite(out).all()

    pre = tmp_path / "pre.pt"
    train(replace(tcfg, pseudo_only=True), mcfg, False, pre, tmp_path / "state2.pt")
    assert json.loads(pre.with_suffix(".json").read_text())["samples_per_epoch"] == 2 * 8
    with pytest.raises(ValueError, match="pseudo_only needs"):
        train(replace(tcfg, pseudo="", pseudo_only=True), mcfg, False, tmp_path / "x.pt", tmp_path / "xs.pt")


def test_gradient_loss_hand_computed() -> None:
    """A 1 x 3 strip, all air: truth u_x = (0, 1, 0) has differences (1, -1); a flat prediction (1/3 each) has
    (0, 0): relative gradient error ||(-1, 1)|| / ||(1, -1)|| = 1. The exact field scores 0."""
    from wind_server.surrogate.losses import rel_l2_velocity_gradient
    y = torch.zeros(1, 3, 1, 3)
    y[0, 0, 0] = torch.tensor([0.0, 1.0, 0.0])
    flat = torch.zeros_like(y)
    flat[0, 0] = 1.0 / 3.0
    air = torch.ones(1, 1, 1, 3)
    assert float(rel_l2_velocity_gradient(flat, y, air)) == pytest.approx(1.0)
    assert float(rel_l2_velocity_gradient(y, y, air)) == pytest.approx(0.0)
    air[0, 0, 0, 2] = 0.0          # the last pair leaves the air: only the first difference counts
    half = y.clone()
    half[0, 0, 0, 1] = 0.5         # differences (0.5, -0.5) against (1, -1); only the first: 0.5 / 1
    assert float(rel_l2_velocity_gradient(half, y, air)) == pytest.approx(0.5)


def test_service_runs_the_urans_head_alone(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """Surrogate.load of a two-head checkpoint serves a one-head network with the URANS head's output."""
    from wind_server.surrogate.inference import urans_head_only
    from wind_server.surrogate.train import export
    blob = torch.load(tiny_checkpoint, weights_only=True)
    cfg = replace(ModelConfig.from_json_dict(blob["model_config"]), fidelity_heads=True)
    torch.manual_seed(1)
    two = SurrogateNet(cfg)
    one = urans_head_only(two)
    assert not one.net.cfg.fidelity_heads and one.out_std.shape == (3,)
    x, air = torch.randn(1, 10, 128, 128), torch.ones(1, 1, 128, 128)
    with torch.inference_mode():
        torch.testing.assert_close(one(x, air), two(x, air), atol=1e-5, rtol=1e-5)
    path = tmp_path / "two.pt"
    export(two, cfg, TrainConfig(), {}, path)
    assert not Surrogate.load(path, precision="fp32").net.net.cfg.fidelity_heads


def test_store_build_can_exclude_a_frozen_store(tmp_path: Path) -> None:
    """``store build --exclude F`` writes only the folder's cases that F does not hold."""
    import shutil

    from wind_server.data.cases import GENERATED_DIR
    from wind_server.data.store import main
    files = sorted(GENERATED_DIR.glob("case_*.npz"))[:3]
    folder = tmp_path / "cases"
    folder.mkdir()
    for f in files:
        shutil.copy(f, folder)
    frozen = tmp_path / "frozen.npz"
    assert main(["build", "--dirs", str(folder), "--out", str(frozen)]) == 0
    (folder / files[0].name).unlink()
    shutil.copy(sorted(GENERATED_DIR.glob("case_*.npz"))[3], folder)
    more = tmp_path / "more.npz"
    assert main(["build", "--dirs", str(folder), "--out", str(more), "--exclude", str(frozen)]) == 0
    assert [c.name for c in load_store(more)] == [sorted(GENERATED_DIR.glob("case_*.npz"))[3].stem]


def test_pseudo_accepts_several_stores_and_refuses_repeats(tmp_path: Path) -> None:
    """``--pseudo a.npz,b.npz`` trains on both stores' districts; a district held twice, a missing file or
    stores of two fidelities are refused with a message that names the fix."""
    from wind_server.data.store import load_all_cases
    from wind_server.surrogate.train import load_pseudo_stores
    real = load_all_cases()[:2]
    a = save_store([_steady_copy(real[0], 0)], tmp_path / "a.npz")
    b = save_store([_steady_copy(real[1], 1)], tmp_path / "b.npz")
    assert [c.name for c in load_pseudo_stores(f"{a},{b}")] == ["steady_0", "steady_1"]
    with pytest.raises(ValueError, match="held twice"):
        load_pseudo_stores(f"{a},{a}")
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_pseudo_stores(f"{a},{tmp_path / 'missing.npz'}")
    teacher = save_store([replace(real[1], name="teacher_1", layout=transform_layout(real[1].layout, 2))],
                         tmp_path / "teacher.npz")
    with pytest.raises(ValueError, match="mix fidelities"):
        load_pseudo_stores(f"{a},{teacher}")


def test_strong_zone_loss_hand_computed() -> None:
    """A 1 x 4 strip, all air, threshold 1.0 U_in: truth u_x = (0.5, 2, 0.5, 0.5), prediction (0.5, 1, 0.5, 1.5).
    The zone is cell 1 (strong in both) and cell 3 (a jet the prediction invents): error (1 - 2)^2 + (1.5 - 0.5)^2
    = 2 over the truth's 2^2 + 0.5^2 = 4.25 there, sqrt(2 / 4.25). A case without strong wind scores 0, and the
    loss adds the term to rel_l2 with STRONG_WEIGHT."""
    from wind_server.surrogate.losses import STRONG_WEIGHT, loss_fn, rel_l2_strong_zone
    y = torch.zeros(1, 3, 1, 4)
    y[0, 0, 0] = torch.tensor([0.5, 2.0, 0.5, 0.5])
    pred = torch.zeros_like(y)
    pred[0, 0, 0] = torch.tensor([0.5, 1.0, 0.5, 1.5])
    air = torch.ones(1, 1, 1, 4)
    assert float(rel_l2_strong_zone(pred, y, air)) == pytest.approx((2.0 / 4.25) ** 0.5)
    calm = torch.full_like(y, 0.5)
    assert float(rel_l2_strong_zone(calm * 0.9, calm, air)) == 0.0
    std = torch.ones(3)
    gap = float(loss_fn("rel_l2_strong", pred, y, air, std)) - float(loss_fn("rel_l2", pred, y, air, std))
    assert gap == pytest.approx(STRONG_WEIGHT * (2.0 / 4.25) ** 0.5)
    # the weight and threshold of TrainConfig: at 1.8 U_in only cell 1 is strong: (1 - 2)^2 / 2^2 -> 0.5, x 2
    gap = float(loss_fn("rel_l2_strong", pred, y, air, std, strong_weight=2.0, strong_zone_u=1.8)) - \
        float(loss_fn("rel_l2", pred, y, air, std))
    assert gap == pytest.approx(2.0 * 0.5)
