"""studies/action_amplitude.py: the trot held inside the box, a policy stretched, and what is measured of them."""

import sys

import gymnasium as gym
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401


@pytest.fixture(scope="module")
def amplitude(load_study):
    return load_study("action_amplitude")


def test_the_trot_is_clipped_and_a_policy_stretched(amplitude):
    params = amplitude.gait_params(amplitude.FAST_TROT)
    dt = 0.025
    full, held = amplitude.clipped_trot(params, 1.0, dt), amplitude.clipped_trot(params, 0.5, dt)
    for k in range(16):
        np.testing.assert_array_equal(full(None, k), amplitude.jtp_action(params, k * dt))
        np.testing.assert_array_equal(held(None, k), np.clip(full(None, k), -0.5, 0.5))
    assert np.abs(full(None, 2)).max() == 1.0  # the 5 Hz trot is at the edge: its knee is a square wave
    policy = amplitude.stretched(lambda obs: obs, 1.2)
    np.testing.assert_allclose(policy(np.array([0.5, -0.5, 0.9, -0.9]), 0), [0.6, -0.6, 1.0, -1.0])


def test_measure_reads_speed_edge_share_and_falls(amplitude, monkeypatch, tmp_path, capsys):
    env = gym.make("HoneyBadger-MaxX-JTP-v0", max_episode_steps=40)
    params = amplitude.gait_params(amplitude.FAST_TROT)
    trot = amplitude.measure(env, amplitude.clipped_trot(params, 1.0, 0.025), [10_000, 10_001])
    still = amplitude.measure(env, lambda obs, k: np.zeros(12), [10_000, 10_001])
    assert still["edge"] == 0.0 and abs(still["speed"]) < 0.05 and still["falls"] == 0
    # the trot's knees sit at the edge most of the time, and it moves forward within its first second
    assert 0.4 < trot["edge"] < 1.0 and trot["speed"] > 0.3 and len(trot["speeds"]) == 2
    # the command line: a wrong limit is named, and the plot is written
    monkeypatch.setattr(sys, "argv", ["action_amplitude.py", "--limits", "1.5"])
    with pytest.raises(SystemExit) as stopped:
        amplitude.main()
    assert stopped.value.code == 2 and "need limits in (0, 1]" in capsys.readouterr().err
    results = {1.0: trot, 0.5: still}
    amplitude.plot(results, {"a model": results}, tmp_path / "a.png")
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
