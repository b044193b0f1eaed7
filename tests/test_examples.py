"""Every example runs, with a tiny budget, and writes what it promises."""

import json
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_train_example_trains_saves_evaluates_and_plots(tmp_path):
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / "train.py"), "--env", "HoneyBadger-TrackX-CPG-v0", "--steps", "300",
         "--learning-starts", "100", "--eval-episodes", "1", "--out", str(tmp_path), "--no-progress-bar"],
        capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr
    stem = tmp_path / "HoneyBadger-TrackX-CPG-v0_crossq_s0"
    assert stem.with_suffix(".zip").stat().st_size > 10_000
    assert stem.with_name(stem.name + "_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(stem.with_name(stem.name + "_eval.json").read_text())
    assert summary["train_steps"] == 300 and summary["episodes"] == 1
    assert 0 <= summary["tracking_error"] < 2 and summary["mean_episode_steps"] > 0
    assert '"mean_vx"' in result.stdout


def _run(args, tmp_path, timeout=300):
    result = subprocess.run([sys.executable, *args], cwd=tmp_path, capture_output=True, text=True, timeout=timeout,
                            check=False)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return result.stdout


def test_quickstart_then_plot_gait_then_export(tmp_path):
    out = tmp_path / "qs"
    stdout = _run([str(EXAMPLES / "quickstart.py"), "--steps", "250", "--learning-starts", "100", "--out", str(out)],
                  tmp_path)
    assert "reloaded policy acts the same: True" in stdout
    assert (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    model = out / "crossq.zip"
    stdout = _run([str(EXAMPLES / "plot_gait.py"), "--model", str(model), "--seconds", "1", "--out",
                   str(tmp_path / "gait.png")], tmp_path)
    assert (tmp_path / "gait.png").read_bytes()[:4] == b"\x89PNG" and "duty factor per foot" in stdout
    for out in ("p.pt", "p.onnx"):
        stdout = _run([str(EXAMPLES / "export_policy.py"), "--model", str(model), "--env", "HoneyBadger-TrackX-CPG-v0",
                       "--out", str(tmp_path / out)], tmp_path)
        assert "largest action difference" in stdout and (tmp_path / out).stat().st_size > 1000


def test_the_bare_trot_is_a_trot():
    """plot_gait's rollout of the zero action on a CPG env: diagonal feet land together, pairs alternate."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        import plot_gait
    finally:
        sys.path.remove(str(EXAMPLES))
    data = plot_gait.rollout("HoneyBadger-TrackX-CPG-v0", None, 3.0, None, seed=0)
    c = data["contacts"][20:].astype(int)  # after the first half second
    fr, fl, rl, rr = c.T
    assert (fr == rl).mean() > 0.8 and (fl == rr).mean() > 0.8  # diagonal pairs move together
    assert ((fr & fl) == 0).mean() > 0.6  # and the pairs take turns
    assert 0.3 < c.mean() < 0.7  # duty factor about one half
