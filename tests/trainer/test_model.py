"""PaperLSTMPolicy: shapes, the recurrent update path with masks, TorchScript / ONNX parity with the eager policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from trainer.config import TrainConfig
from trainer.model import N_BOX_FEATURES, N_EDGE_FEATURES, OBS_DIM, PaperLSTMPolicy, box_geometry, edge_geometry

torch.set_num_threads(1)
H = TrainConfig().model.rnn_hidden_dim


def _cfgs() -> tuple[dict, dict, dict]:
    rsl = TrainConfig(num_envs=8, ppo=__import__("trainer.config", fromlist=["PPOConfig"]).PPOConfig(
        num_mini_batches=2)).to_rsl()
    actor = {k: v for k, v in rsl["actor"].items() if k != "class_name"}
    critic = {k: v for k, v in rsl["critic"].items() if k != "class_name"}
    return rsl, actor, critic


def _obs(n: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"policy": torch.randn(n, OBS_DIM, generator=g)}, batch_size=[n])


def _actor(n: int = 8) -> PaperLSTMPolicy:
    rsl, actor_cfg, _ = _cfgs()
    torch.manual_seed(0)
    m = PaperLSTMPolicy(_obs(n), rsl["obs_groups"], "actor", 3, **actor_cfg)
    # give the normaliser non-trivial statistics so that exports must carry it
    m.update_normalization(_obs(64, seed=5))
    m.eval()
    return m


def test_shapes_and_parameter_count() -> None:
    m = _actor()
    out = m(_obs(8))
    assert out.shape == (8, 3)
    sampled = m(_obs(8), stochastic_output=True)
    assert sampled.shape == (8, 3)
    assert m.get_hidden_state()[0].shape == (1, 8, H)
    assert m.trunk.hidden[0].in_features == 87 - 72 + 3 * 32 + 3 * N_BOX_FEATURES + N_EDGE_FEATURES
    rsl, _, critic_cfg = _cfgs()
    c = PaperLSTMPolicy(_obs(8), rsl["obs_groups"], "critic", 1, **critic_cfg)
    assert c(_obs(8)).shape == (8, 1)
    assert c.distribution is None


def test_recurrent_update_matches_rollout() -> None:
    """Padded [T, n_traj] update with masks reproduces the step-by-step rollout outputs and hidden states."""
    from rsl_rl.utils import split_and_pad_trajectories

    T, n = 6, 4
    m = _actor(n)
    obs_seq = torch.randn(T, n, OBS_DIM, generator=torch.Generator().manual_seed(3))
    dones = torch.zeros(T, n)
    dones[2, 1] = 1.0
    dones[4, 3] = 1.0
    m.reset()
    outs, h0 = [], None
    for t in range(T):
        td = TensorDict({"policy": obs_seq[t]}, batch_size=[n])
        if t == 0:
            m(td)  # warm the state so the first stored hidden state is non-zero
            m.reset(torch.ones(n))
            hs = m.get_hidden_state()
            h0 = (hs[0].clone(), hs[1].clone())
        outs.append(m(td))
        m.reset(dones[t])
    rollout = torch.stack(outs)  # [T, n, 3]
    # update path: trajectories split at dones, padded, starting from the stored state
    obs_td = TensorDict({"policy": obs_seq}, batch_size=[T, n])
    padded, masks = split_and_pad_trajectories(obs_td, dones.unsqueeze(-1))
    # hidden states at the start of each trajectory: h0 for the first ones, zeros after a done
    done_bool = dones.bool()
    last_was_done = torch.zeros_like(done_bool)
    last_was_done[1:] = done_bool[:-1]
    last_was_done[0] = True
    starts = last_was_done.permute(1, 0)
    h_all = torch.zeros(T, n, H)
    c_all = torch.zeros(T, n, H)
    h_all[0] = h0[0][0]
    c_all[0] = h0[1][0]
    hid = (h_all.permute(1, 0, 2)[starts].unsqueeze(0), c_all.permute(1, 0, 2)[starts].unsqueeze(0))
    upd = m(padded, masks=masks, hidden_state=hid)
    assert upd.shape == (T, n, 3)
    torch.testing.assert_close(upd, rollout, atol=1e-5, rtol=1e-5)


def test_jit_matches_eager_batch1_with_state() -> None:
    m = _actor(1)
    jit = torch.jit.script(m.as_jit())
    m.reset()
    jit.reset()
    seq = torch.randn(10, 1, OBS_DIM, generator=torch.Generator().manual_seed(7))
    with torch.inference_mode():
        for t in range(10):
            eager = m(TensorDict({"policy": seq[t]}, batch_size=[1]))
            torch.testing.assert_close(jit(seq[t]), eager, atol=1e-5, rtol=1e-5)
    jit.reset()
    m.reset()
    with torch.inference_mode():
        torch.testing.assert_close(jit(seq[0]), m(TensorDict({"policy": seq[0]}, batch_size=[1])))


def test_onnx_matches_eager(tmp_path) -> None:
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime not installed; checking with the torch wrapper")
    del onnx
    m = _actor(1)
    wrapper = m.as_onnx().eval()
    path = tmp_path / "policy.onnx"
    torch.onnx.export(wrapper, wrapper.get_dummy_inputs(), str(path), export_params=True, opset_version=18,
                      input_names=wrapper.input_names, output_names=wrapper.output_names)
    sess = ort.InferenceSession(str(path))
    h = np.zeros((1, 1, H), np.float32)
    c = np.zeros((1, 1, H), np.float32)
    m.reset()
    seq = torch.randn(5, 1, OBS_DIM, generator=torch.Generator().manual_seed(9))
    for t in range(5):
        a, h, c = sess.run(None, {"obs": seq[t].numpy(), "h_in": h, "c_in": c})
        with torch.inference_mode():
            eager = m(TensorDict({"policy": seq[t]}, batch_size=[1]))
        np.testing.assert_allclose(a, eager.numpy(), atol=1e-5)


def test_onnx_wrapper_and_export_match_eager(tmp_path) -> None:
    """Without onnxruntime: the exported graph is checked by onnx, and the wrapper's state threading by torch."""
    import onnx

    m = _actor(1)
    wrapper = m.as_onnx().eval()
    path = tmp_path / "policy.onnx"
    torch.onnx.export(wrapper, wrapper.get_dummy_inputs(), str(path), export_params=True, opset_version=18,
                      input_names=wrapper.input_names, output_names=wrapper.output_names)
    onnx.checker.check_model(onnx.load(str(path)))
    _, h, c = wrapper.get_dummy_inputs()
    m.reset()
    seq = torch.randn(5, 1, OBS_DIM, generator=torch.Generator().manual_seed(11))
    with torch.inference_mode():
        for t in range(5):
            a, h, c = wrapper(seq[t], h, c)
            torch.testing.assert_close(a, m(TensorDict({"policy": seq[t]}, batch_size=[1])), atol=1e-5, rtol=1e-5)


def test_box_geometry_hand_computed() -> None:
    """Box 0: footprint x in [10, 30] m, y in [-5, 5] m, z in [0, 100] m relative to the drone, flying +x at
    top speed: nearest point (10, 0) m, d = 10 m, direction (1, 0), exp(-1), exp(-1/4), closing speed 1.
    Box 1 sits behind-left: x in [-40, -20], y in [20, 60]: q = (-20, 20), d = 28.28 m. Box 2 is missing."""
    raw = torch.zeros(1, OBS_DIM)
    verts = raw[0, :72].view(3, 8, 3)
    for k in range(8):
        verts[0, k] = torch.tensor([30.0 if k & 1 else 10.0, 5.0 if k & 2 else -5.0, 100.0 if k & 4 else 0.0])
        verts[1, k] = torch.tensor([-20.0 if k & 1 else -40.0, 60.0 if k & 2 else 20.0, 100.0 if k & 4 else 0.0])
    raw[0, :72] = verts.reshape(-1) / 100.0
    raw[0, 75] = 1.0
    f = box_geometry(raw).view(3, N_BOX_FEATURES)
    d1 = math.hypot(20.0, 20.0)
    expect = torch.tensor([
        [1.0, 1.0, 0.0, math.exp(-1.0), math.exp(-0.25), 1.0],
        [1.0, -20.0 / d1, 20.0 / d1, math.exp(-d1 / 10), math.exp(-d1 / 40), -20.0 / d1],
        [0.0] * 6])
    assert torch.allclose(f, expect, atol=1e-4)


def test_edge_geometry_hand_computed() -> None:
    """Drone at x = 10 m, y = 457.2 m (the middle) of the 914.4 m district: west edge 10 m, east 904.4 m,
    south and north 457.2 m."""
    raw = torch.zeros(1, OBS_DIM)
    raw[0, 78], raw[0, 79] = 10.0 / 914.4, 0.5
    f = edge_geometry(raw, torch.tensor([[914.4]]))
    d = torch.tensor([10.0, 904.4, 457.2, 457.2])
    assert torch.allclose(f[0], torch.cat([torch.exp(-d / 10), torch.exp(-d / 40)]), atol=1e-5)
    # a 600 m district: the same normalised x is 6.56 m from the west edge
    f600 = edge_geometry(raw, torch.tensor([[600.0]]))
    d600 = torch.tensor([10.0 * 600 / 914.4, 600 - 10.0 * 600 / 914.4, 300.0, 300.0])
    assert torch.allclose(f600[0], torch.cat([torch.exp(-d600 / 10), torch.exp(-d600 / 40)]), atol=1e-5)


def test_box_encoding_equals_the_convolutions() -> None:
    """The matrix-product form of conv1 -> ELU -> conv2 -> ELU gives nn.Conv1d's numbers, flattened the same way
    (channel-major), for a batch whose boxes differ (so a wrong tap order or padding would show)."""
    torch.manual_seed(3)
    trunk = _actor().trunk
    box = torch.randn(5, 72)
    ref_in = box.reshape(5, 24, 3).transpose(1, 2)                          # [B, 3 coords, 24 vertices]
    ref = trunk.act_conv2(trunk.conv2(trunk.act_conv1(trunk.conv1(ref_in)))).flatten(1)
    got = trunk.box_encoding(box)
    assert got.shape == (5, 3 * 32)
    assert torch.allclose(got, ref, atol=1e-5)
    box[:, 48:] = 0.0                                                      # a missing third box: zeros in
    ref = trunk.act_conv2(trunk.conv2(trunk.act_conv1(trunk.conv1(box.reshape(5, 24, 3).transpose(1, 2)))))
    assert torch.allclose(trunk.box_encoding(box), ref.flatten(1), atol=1e-5)
