"""studies/clone_gait.py: the recording labels each step with the trot's action, and the clone learns it."""

import re
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import honeybadger_gym  # noqa: F401


@pytest.fixture(scope="module")
def clone(load_study):
    return load_study("clone_gait")


@pytest.fixture
def one_thread():
    """One torch thread, as the script sets for itself; the process's own count back afterwards."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def test_recording_labels_every_step_with_the_trots_action_at_its_time(clone):
    params = clone.gait_params(clone.FAST_TROT)
    env = gym.make("HoneyBadger-MaxX-JTP-v0", max_episode_steps=40)
    dt = env.unwrapped.control_dt
    played = []

    def trot(_obs, k):
        played.append(k)
        return clone.jtp_action(params, k * dt)

    run = clone.episode(env, trot, params, seed=0)
    assert played == list(range(40)) and run["labels"].shape == (40, 12) and not run["fell"]
    np.testing.assert_allclose(run["labels"][8], clone.jtp_action(params, 8 * dt))  # 5 Hz: 8 steps a cycle
    np.testing.assert_allclose(run["labels"][8], run["labels"][0], atol=1e-9)
    # the observation each label goes with is the one the action was chosen on: the reset's, then each step's
    first, _ = env.reset(seed=0)
    np.testing.assert_allclose(run["observations"][0], first)
    # a walking trot: forward velocity recorded every step, and moving forward by the end
    assert len(run["vx"]) == 40 and run["vx"][-10:].mean() > 0.3
    # perturbed steps send another action but keep the trot's label
    noisy = clone.episode(env, trot, params, seed=0, perturb=1.0, noise=0.5, rng=np.random.default_rng(0))
    np.testing.assert_allclose(noisy["labels"], run["labels"][: len(noisy["labels"])])
    assert not np.allclose(noisy["observations"][5:10], run["observations"][5:10])


def test_fit_regresses_the_labels_and_the_mlp_has_the_actors_shape(clone, one_thread):
    net = clone.make_mlp(6, 2)
    linears = [m for m in net if isinstance(m, th.nn.Linear)]
    assert [m.out_features for m in linears] == [256, 256, 2] and isinstance(net[-1], th.nn.Tanh)
    rng = np.random.default_rng(0)
    x = rng.standard_normal((512, 6))
    y = np.stack([np.tanh(x[:, 0] - x[:, 1]), np.sign(x[:, 2]) * 0.9], axis=1)  # a smooth and a square target
    th.manual_seed(0)
    net = clone.make_mlp(6, 2, hidden=(64, 64))  # smaller, to keep the test quick
    before = float(np.mean((net(th.as_tensor(x, dtype=th.float32)).detach().numpy() - y) ** 2))
    after = clone.fit(net, x, y, updates=300, seed=0)
    assert before > 0.2 and after < 0.02


def run_main(clone, monkeypatch, capsys, *args):
    monkeypatch.setattr(sys, "argv", ["clone_gait.py", *args])
    clone.main()
    return capsys.readouterr().out


def test_gait_and_option_errors_name_the_problem(clone, monkeypatch, capsys):
    with pytest.raises(ValueError, match="needs exactly the parameters f, a1, a2, phi"):
        clone.gait_params({"f": 5.0})
    for args, message in ((["--perturb", "2"], "--perturb"), (["--gait", '{"f": 5}'], "--gait: a JTP gait"),
                          (["--env", "HoneyBadger-MaxX-CPG-v0"], "is not a JTP env")):
        with pytest.raises(SystemExit) as stopped:
            run_main(clone, monkeypatch, capsys, *args)
        assert stopped.value.code == 2 and message in capsys.readouterr().err


def test_command_line_clones_and_runs_the_clone_against_the_trot(clone, monkeypatch, capsys, one_thread):
    out = run_main(clone, monkeypatch, capsys, "--episodes", "1", "--perturb", "0", "--eval-episodes", "1",
                   "--updates", "20", "--dagger", "1")
    assert "from 400 recorded steps (0% of them with action noise" in out
    refit = re.search(r"DAgger round 1: the clone drove at (\S+) m/s; refit on (\d+) steps", out)
    assert refit is not None and 400 < int(refit.group(2)) <= 800, out
    trot_line = next(line for line in out.splitlines() if line.startswith("open-loop trot (baseline)"))
    # the trot itself, from standing, in the evaluation's env: the 5 Hz trot's 1.6 m/s
    assert 1.5 < float(trot_line.split("median ")[1].split(" m/s")[0]) < 1.8
    assert "its memoryless clone: whole-episode mean v_x median" in out
