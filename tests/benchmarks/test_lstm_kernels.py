"""benchmarks.lstm_kernels: the scripted LSTM is the same function as nn.LSTM, and the quick run writes its figures."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from benchmarks.lstm_kernels import SHAPES, ScriptLSTM, main


def test_the_cell_loop_equals_nn_lstm() -> None:
    torch.manual_seed(0)
    ref = nn.LSTM(5, 3)
    loop = ScriptLSTM(ref)
    x, h0, c0 = torch.randn(4, 2, 5), torch.randn(1, 2, 3), torch.randn(1, 2, 3)
    with torch.no_grad():
        torch.testing.assert_close(loop(x, h0[0], c0[0]), ref(x, (h0, c0))[0], atol=1e-6, rtol=1e-5)


def test_quick_run_writes_every_named_figure(tmp_path: Path) -> None:
    out = tmp_path / "lstm.json"
    assert main(["--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    for name in SHAPES:
        assert res[f"speedup_{name}_onednn"] == 1.0
        assert res[f"ms_{name}_script"] > 0 and res[f"ms_{name}_eager"] > 0
