"""studies/tracking_breakdown.py: a walked velocity split along and across its command, and the CLI's refusals."""

import math
import sys
from pathlib import Path

import pytest

from sb3_crossq_loco.evaluation import COMPASS_DIRECTIONS, compass


def test_a_velocity_splits_along_and_across_the_command(load_study):
    tb = load_study("tracking_breakdown")
    assert tb.command_split((0.0, 0.5), (0.1, 0.3)) == pytest.approx((0.3, -0.1))  # v_x is to the right of "left"
    assert tb.command_split((0.5, 0.0), (0.4, 0.2)) == pytest.approx((0.4, 0.2))
    diagonal = compass(0.5)[1]
    assert tb.command_split(diagonal, diagonal) == pytest.approx((0.5, 0.0), abs=1e-12)
    assert tb.command_split(diagonal, (0.3, 0.0)) == pytest.approx((0.3 / math.sqrt(2), -0.3 / math.sqrt(2)))
    assert tb.command_split((0.0, -0.2), (0.1, -0.1)) == pytest.approx((0.1, 0.1))  # its length scales nothing
    with pytest.raises(ValueError, match="zero command"):
        tb.command_split((0.0, 0.0), (0.1, 0.0))


def test_a_model_is_named_after_its_env_and_seed(load_study, tmp_path, monkeypatch, capsys):
    tb = load_study("tracking_breakdown")
    assert tb.model_name(Path("out/HoneyBadger-TrackXY-CPG-v0_s12.zip")) == ("HoneyBadger-TrackXY-CPG-v0", 12)
    with pytest.raises(ValueError, match="<env>_s<seed>.zip"):
        tb.model_name(Path("best_model.zip"))
    forward, unnamed = tmp_path / "HoneyBadger-TrackX-CPG-v0_s0.zip", tmp_path / "model.zip"
    forward.write_bytes(b"")
    unnamed.write_bytes(b"")
    for argv, message in (([str(tmp_path / "HoneyBadger-TrackXY-CPG-v0_s1.zip")], "no model file"),
                          ([str(forward)], "only TrackXY models"), ([str(unnamed)], "is not named <env>_s<seed>.zip"),
                          ([str(forward), "--speeds", "0.5", "-0.1"], "--speeds must be positive")):
        monkeypatch.setattr(sys, "argv", ["tracking_breakdown.py", *argv])
        with pytest.raises(SystemExit):
            tb.main()
        assert message in capsys.readouterr().err


def test_the_speed_plot_draws_every_direction_and_skips_an_episode_that_ended(load_study, tmp_path):
    tb = load_study("tracking_breakdown")
    results = []
    for speed in (0.2, 0.5):
        per_command = [{"along": min(speed, 0.35), "across": 0.0} for _ in COMPASS_DIRECTIONS]
        per_command[4] = {"along": None, "across": None}  # backward ended within the first second
        results.append({"speed": speed, "per_command": per_command})
    tb.plot_speeds(results, tmp_path / "speeds.png", "test")
    assert (tmp_path / "speeds.png").read_bytes()[:4] == b"\x89PNG"
