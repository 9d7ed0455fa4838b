"""The picture command writes a PNG and its JSON."""

import json

from sim_server.render_episode import main


def test_render_episode_writes_png(tmp_path):
    out = tmp_path / "ep.png"
    assert main(["--out", str(out), "--case", "none", "--seed", "1", "--max-s", "8", "--perception", "oracle"]) == 0
    assert out.stat().st_size > 10_000
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["outcome"] in ("reached", "collided", "out_of_bounds", "timeout") and meta["steps"] >= 1


def test_render_episode_rejects_bad_input(tmp_path, capsys):
    assert main(["--out", str(tmp_path / "x.png"), "--wind-field", "nothing.npz"]) == 2
    assert main(["--out", str(tmp_path / "x.png"), "--layout", str(tmp_path / "missing.json")]) == 2
    assert "render_episode:" in capsys.readouterr().err
