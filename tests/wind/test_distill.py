"""Distillation data: the symmetry-averaged teacher (TTA8) and the pseudo-labelled districts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from protocol.layout import WindCondition, random_layout
from wind_server.data.augment import transform_layout, transform_scalar, transform_vector, transform_wind
from wind_server.geometry import solid_mask
from wind_server.surrogate.distill import predict_ensemble_tta, predict_tta, pseudo_cases
from wind_server.surrogate.inference import Surrogate


def test_tta_is_exactly_equivariant(tiny_checkpoint: Path) -> None:
    """The average over the whole symmetry group commutes with every symmetry, whatever the network: for each s,
    TTA(s(layout), s(wind)) == s(TTA(layout, wind)) (vectors rotate, the pressure moves as a scalar)."""
    model = Surrogate.load(tiny_checkpoint)
    layout, wind = random_layout(5), WindCondition(37.0, 1.0)
    base = predict_tta(model, layout, wind)
    for s in (1, 3, 4, 6):
        moved = predict_tta(model, transform_layout(layout, s), transform_wind(wind, s))
        ux, uy = transform_vector(base[0], base[1], s)
        np.testing.assert_allclose(moved[0], ux, atol=2e-5)
        np.testing.assert_allclose(moved[1], uy, atol=2e-5)
        np.testing.assert_allclose(moved[2], transform_scalar(base[2], s), atol=2e-5)


def test_tta_with_identity_only_is_the_model(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    layout, wind = random_layout(6), WindCondition(200.0, 7.0)
    one, _ = model.predict_world_normalised([layout], [WindCondition(200.0, 1.0)])
    np.testing.assert_allclose(predict_tta(model, layout, wind, symmetries=(0,)), one[0], atol=1e-6)


def test_ensemble_of_one_model_twice_is_its_tta_and_empty_is_refused(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    layout, wind = random_layout(7), WindCondition(123.0, 1.0)
    np.testing.assert_allclose(predict_ensemble_tta([model, model], layout, wind), predict_tta(model, layout, wind),
                               atol=1e-6)
    with pytest.raises(ValueError, match="at least one model"):
        predict_ensemble_tta([], layout, wind)


def test_pseudo_cases_are_seeded_and_refuse_real_layouts(tiny_checkpoint: Path) -> None:
    model = Surrogate.load(tiny_checkpoint)
    a = pseudo_cases(model, 2, seed0=123, progress=False)
    b = pseudo_cases(model, 2, seed0=123, progress=False)
    assert [c.name for c in a] == ["pseudo_123", "pseudo_124"]
    assert [c.wind.angle_deg for c in a] == [c.wind.angle_deg for c in b]
    assert 0.0 <= a[0].wind.angle_deg < 360.0 and a[0].wind.speed_ms == 1.0
    np.testing.assert_array_equal(a[0].solid, solid_mask(a[0].layout, 128))
    assert np.all(a[0].ux[a[0].solid > 0] == 0.0)
    np.testing.assert_array_equal(a[1].ux, b[1].ux)
    with pytest.raises(ValueError, match="equals a CFD layout"):
        pseudo_cases(model, 1, seed0=123, exclude_keys={a[0].layout_key}, progress=False)


def test_train_with_pseudo_cases_and_init_from(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """One epoch of the real training loop on 2 CFD cases (x 8 symmetries) + 2 pseudo districts, started from a
    checkpoint: the samples add up, the start's normalisation is kept, and a pseudo file holding a CFD layout is
    refused."""
    import json

    import torch

    from wind_server.data.store import load_all_cases, save_store
    from wind_server.surrogate.model import ModelConfig
    from wind_server.surrogate.train import TrainConfig, train

    model = Surrogate.load(tiny_checkpoint)
    pseudo = tmp_path / "pseudo.npz"
    save_store(pseudo_cases(model, 2, seed0=321, progress=False), pseudo)
    blob = torch.load(tiny_checkpoint, weights_only=True)
    mcfg = ModelConfig.from_json_dict(blob["model_config"])
    tcfg = TrainConfig(epochs=1, max_train_cases=2, pseudo=str(pseudo), init_from=str(tiny_checkpoint), lr=1e-4)
    ck = tmp_path / "student.pt"
    res = train(tcfg, mcfg, False, ck, tmp_path / "state.pt")
    assert res["epochs_done"] == 1
    info = json.loads(ck.with_suffix(".json").read_text())
    assert info["pseudo_cases"] == 2 and info["samples_per_epoch"] == 2 * 8 + 2
    assert info["init_from"] == str(tiny_checkpoint)
    np.testing.assert_allclose(info["normalisation"]["in_mean"], blob["state_dict"]["in_mean"].tolist())

    leak = tmp_path / "leak.npz"
    save_store([load_all_cases()[0]], leak)
    with pytest.raises(ValueError, match="equal CFD layouts"):
        train(TrainConfig(epochs=1, max_train_cases=2, pseudo=str(leak)), mcfg, False, tmp_path / "x.pt",
              tmp_path / "xs.pt")
