"""studies/policy_gait.py: the gait figures of known action sequences, and the command line on a saved model."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
STUDY = [sys.executable, "-m", "studies.policy_gait"]  # as the docs run it, from the checkout


@pytest.fixture(scope="module")
def gait(load_study):
    return load_study("policy_gait")


def test_a_clipped_5_hz_trot_reads_as_5_hz_at_8_steps_with_its_edges_counted(gait):
    t = np.arange(360) / 40.0
    wave = np.clip(1.3 * np.sin(2 * np.pi * 5.0 * t), -1.0, 1.0)
    actions = np.stack([wave, -wave, 0.5 * wave + 0.2, np.zeros_like(t)], axis=1)
    g = gait.gait_figures(actions, 40.0)
    assert g["frequency_hz"] == pytest.approx(5.0)
    assert g["period_steps"] == pytest.approx(8.0)
    np.testing.assert_allclose(g["half_range"][:2], 1.0)
    assert g["half_range"][2] == pytest.approx(0.5) and g["half_range"][3] == 0.0
    assert g["mean"][2] == pytest.approx(0.2, abs=1e-9)
    # sin(2 pi 5 t) at 40 Hz takes the values 0, +-0.707, +-1: 1.3 x 0.707 = 0.92 stays inside, +-1.3 clips
    assert g["saturated"][0] == pytest.approx(0.25) and g["saturated"][2] == 0.0 and g["saturated"][3] == 0.0
    assert g["saturated_all"] == pytest.approx((0.25 + 0.25) / 4)


def test_the_frequency_is_the_strongest_one_and_none_for_a_held_pose(gait):
    t = np.arange(400) / 40.0
    slow_and_fast = np.stack([0.3 * np.sin(2 * np.pi * 1.0 * t) + 0.6 * np.sin(2 * np.pi * 3.0 * t)] * 3, axis=1)
    assert gait.gait_figures(slow_and_fast, 40.0)["frequency_hz"] == pytest.approx(3.0)
    held = gait.gait_figures(np.full((100, 12), 0.4), 40.0)
    assert held["frequency_hz"] is None and held["period_steps"] is None
    assert held["saturated_all"] == 0.0
    with pytest.raises(ValueError, match="shape"):
        gait.gait_figures(np.zeros(12), 40.0)


def test_a_mirrored_trot_is_told_from_a_bound_and_from_a_turn(gait):
    """Two legs' worth of (j0, j1): the mirror swaps the legs and flips j0. A trot whose second half-cycle mirrors
    its first (period 8) is found at lag 4 with nothing left over; a bound is its own mirror; a biased trot is
    neither.
    """
    perm, sign = np.array([2, 3, 0, 1]), np.array([-1.0, 1.0, -1.0, 1.0])
    half = np.random.default_rng(0).uniform(-1, 1, (4, 4))
    cycle = np.concatenate([half, half[:, perm] * sign])  # a(t + 4) = M a(t), and M M = 1: period 8
    trot = np.tile(cycle, (20, 1))
    m = gait.mirror_figures(trot, perm, sign, max_lag=12)
    assert m["mirror_lag_steps"] == 4 and m["mirror_residual"] == pytest.approx(0.0, abs=1e-12)
    assert m["residual_at_0"] > 0.3
    bound_half = np.random.default_rng(1).uniform(-1, 1, (8, 2))
    bound = np.tile(np.concatenate([bound_half * [-1, 1], bound_half], axis=1), (20, 1))  # the left leg mirrors
    assert gait.mirror_figures(bound, perm, sign)["residual_at_0"] == pytest.approx(0.0, abs=1e-12)
    biased = trot + np.array([0.3, 0.0, 0.3, 0.0])  # both j0 to the same side: a turn, mirrored at no lag
    assert gait.mirror_figures(biased, perm, sign, max_lag=12)["mirror_residual"] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="maps"):
        gait.mirror_figures(trot, perm[:3], sign)


def test_command_line_reads_a_saved_model(tmp_path):
    import gymnasium as gym
    import yaml

    import honeybadger_gym  # noqa: F401
    from sb3_crossq_loco import CrossQ
    from sb3_crossq_loco.configs import load_hyperparams

    env_id = "HoneyBadger-MaxX-JTP-v0"
    model = CrossQ("MlpPolicy", gym.make(env_id, **load_hyperparams(env_id)[1]), seed=0)
    model.save(tmp_path / "model.zip")
    png = tmp_path / "gait.png"
    # a config of the user's: the shipped entry's env keywords with 3 s episodes, which the run must take
    config = tmp_path / "mine.yml"
    config.write_text(yaml.safe_dump({env_id: {"env_kwargs": {**load_hyperparams(env_id)[1],
                                                              "max_episode_steps": 120}}}))
    result = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "model.zip"), "--env", env_id,
                             "--seeds", "3", "--png", str(png), "--env-kwargs", '{"observation_noise": "robot"}',
                             "--path-png", str(tmp_path / "path.png"), "--config", str(config)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "seed 3: 120 steps" in result.stdout, result.stdout[-2000:]
    assert "fr_j0=" in result.stdout and "at the box's edge" in result.stdout
    assert "yaw drift" in result.stdout and "a(t + k) = M a(t) closest at k = " in result.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    missing = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "none.zip")], capture_output=True,
                             text=True, timeout=120)
    assert missing.returncode == 2 and "no model file at" in missing.stderr
    not_json = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "model.zip"), "--env-kwargs", "{noise}"],
                              capture_output=True, text=True, timeout=120)
    assert not_json.returncode == 2 and "argument --env-kwargs: not JSON" in not_json.stderr
    no_config = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "model.zip"), "--config", "crossq_nosuch"],
                               capture_output=True, text=True, timeout=120)
    assert no_config.returncode == 2 and "--config crossq_nosuch: config file" in no_config.stderr


def test_a_trackxy_model_walks_the_command_given_and_each_task_refuses_the_wrong_use(tmp_path):
    """TrackXY runs at ``--command`` (the training's curriculum left out), and needs one; the forward tasks refuse
    one.
    """
    import gymnasium as gym

    import honeybadger_gym  # noqa: F401
    from sb3_crossq_loco import CrossQ

    env_id = "HoneyBadger-TrackXY-JTP-v0"  # its config trains with the curriculum
    model = CrossQ("MlpPolicy", gym.make(env_id), seed=0)
    model.save(tmp_path / "model.zip")
    result = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "model.zip"), "--env", env_id,
                             "--seeds", "4", "--command", "0", "-0.5"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "for the command (+0.00, -0.50)" in result.stdout and "fr_j0=" in result.stdout
    no_command = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "model.zip"), "--env", env_id],
                                capture_output=True, text=True, timeout=120)
    assert no_command.returncode == 2 and "give it with --command VX VY" in no_command.stderr
    forward = subprocess.run(cwd=ROOT, args=[*STUDY, str(tmp_path / "model.zip"), "--env",
                              "HoneyBadger-TrackX-JTP-v0", "--command", "0.5", "0"], capture_output=True, text=True,
                             timeout=120)
    assert forward.returncode == 2 and "takes no command" in forward.stderr
