"""studies/open_loop_gait.py: its gait families are trots, and a known gait walks at its measured speed."""

import argparse
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401

ROOT = Path(__file__).resolve().parents[2]
STUDY = [sys.executable, "-m", "studies.open_loop_gait"]  # as the docs run it, from the checkout


@pytest.fixture(scope="module")
def gait(load_study):
    return load_study("open_loop_gait")


def test_rollout_scores_the_zero_action_and_a_fall(gait):
    env = gym.make("HoneyBadger-TrackX-CPG-v0", reset_noise_scale=0.0).unwrapped
    try:
        bare = gait.rollout(env, "cpg", None, (0.5, 0.0), 3.0, 0)
        # the bare trot stands its 3 s, drifting backwards slowly (results/notebook.md: 0.08 m/s)
        assert not bare["fell"] and bare["steps"] == 120
        assert -0.2 < bare["along"] < 0.05 and bare["score"] == pytest.approx(bare["along"] - bare["across"])
        assert set(bare["terms"]) == {"task", "yaw", "upright", "energy"}
        # square waves on all three axes, out of phase with each other, topple the trot within a second; a fall
        # scores -1 plus the fraction of the episode it stood
        fall = gait.rollout(env, "cpg", (3.0, 1.0, 3.0, 2.0, 3.0, 3.0), (0.5, 0.0), 6.0, 0)
        assert fall["fell"] and fall["steps"] < 60
        assert fall["score"] == pytest.approx(-1.0 + fall["steps"] / 240)
    finally:
        env.close()


def test_search_returns_its_best_trial_and_rejects_a_bad_elite(gait):
    env = gym.make("HoneyBadger-MaxX-JTP-v0", reset_noise_scale=0.0).unwrapped
    try:
        params, score, history = gait.search(env, "jtp", (0.5, 0.0), iterations=2, population=3, elite=2,
                                             seconds=2.5, seed=0, verbose=False)
        assert score == pytest.approx(gait.rollout(env, "jtp", params, (0.5, 0.0), 2.5, 0)["score"])
        # the whole episode's mean from standing: the first 2 s (80 steps) and the rest, each weighed by its steps
        # (the resets are seeded and noise-free, so both runs walk the same first 2 s)
        first, full = (gait.rollout(env, "jtp", params, (0.5, 0.0), t, 0) for t in (2.0, 4.0))
        assert first["steps"] == 80 and first["along"] == 0.0 and full["steps"] == 160 and not full["fell"]
        assert full["whole"] == pytest.approx((80 * first["whole"] + 80 * full["along"]) / 160, abs=1e-12)
        assert full["whole"] != pytest.approx(full["along"], abs=1e-3)  # the start from standing counts
        assert len(history) == 2 and history[0] <= history[1] == score  # the best so far, round by round
        with pytest.raises(ValueError, match="elite"):
            gait.search(env, "jtp", (0.5, 0.0), 1, 3, 5, 2.5, 0)
    finally:
        env.close()


def test_a_fixed_parameter_is_held_and_a_bad_one_refused(gait):
    low, high, mean, spread = gait.starting_distribution("jtp", (0.5, 0.0), {"f": 5.0, "a0": 0.0})
    names = gait.FAMILIES["jtp"]["names"]
    f, a1 = names.index("f"), names.index("a1")
    assert low[f] == high[f] == mean[f] == 5.0 and spread[f] == 0.0
    assert low[a1] < high[a1] and spread[a1] > 0.0  # the others are searched as before
    free = gait.starting_distribution("jtp", (0.5, 0.0))
    np.testing.assert_array_equal(np.delete(free[3], [f]), np.delete(spread, [f]))
    env = gym.make("HoneyBadger-MaxX-JTP-v0", reset_noise_scale=0.0).unwrapped
    try:
        params, score, _ = gait.search(env, "jtp", (0.5, 0.0), iterations=2, population=3, elite=2, seconds=2.5,
                                       seed=0, verbose=False, fixed={"f": 4.444})
        assert params[f] == 4.444  # held in every round, so in the best gait too
        assert score == pytest.approx(gait.rollout(env, "jtp", params, (0.5, 0.0), 2.5, 0)["score"])
    finally:
        env.close()
    with pytest.raises(ValueError, match="cannot fix 'freq'.*f, a1"):
        gait.starting_distribution("jtp", (0.5, 0.0), {"freq": 5.0})
    with pytest.raises(ValueError, match=r"cannot fix f at 9: outside its bounds \[1, 6\]"):
        gait.starting_distribution("jtp", (0.5, 0.0), {"f": 9.0})
    with pytest.raises(ValueError, match="cpg family"):
        gait.starting_distribution("cpg", (0.5, 0.0), {"f": 2.0})  # the CPG's clock is the env's, not searched
    assert gait.fixed_parameter(" f = 5 ") == ("f", 5.0)
    for bad in ("f", "f=fast", "=5", "f=nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            gait.fixed_parameter(bad)


def test_script_refuses_a_bad_fix_before_searching():
    result = subprocess.run(cwd=ROOT, args=[*STUDY, "--env", "HoneyBadger-MaxX-JTP-v0", "--fix", "f=0.5"],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2 and "--fix: cannot fix f at 0.5" in result.stderr
    assert "round 1" not in result.stdout


def test_a_search_still_climbing_at_its_end_is_told_from_a_settled_one(gait):
    # the sideways JTP search of 2026-12-18: 0.392 m/s at round 30 of 40, 0.413 at round 40
    climbing = [0.102 + 0.01 * k for k in range(30)] + [0.392 + 0.0021 * k for k in range(1, 11)]
    assert gait.still_rising(climbing) == pytest.approx(0.021)
    settled = [0.5, 1.2, 1.5] + [1.56] * 37
    assert gait.still_rising(settled) is None
    assert gait.still_rising([0.1, 0.2, 0.3]) is None  # too few rounds to tell
    assert gait.still_rising([-math.inf] * 5) is None


def test_script_prints_the_baseline_and_the_best_gait():
    result = subprocess.run(cwd=ROOT, args=[*STUDY, "--env", "HoneyBadger-MaxX-JTP-v0", "--iterations", "1",
                             "--population", "2", "--elite", "1", "--seconds", "2.5"],
                            capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "zero action (baseline)" in result.stdout and "best open-loop gait" in result.stdout
    assert "episode return at the config's reward scale x10" in result.stdout
    assert "over the whole episode from standing" in result.stdout


def test_the_split_family_starts_k0_at_alike(gait):
    names = gait.FAMILIES["jtp_split"]["names"]
    assert names[:8] == gait.FAMILIES["jtp"]["names"] and names[8] == "k0"
    low, high, mean, spread = gait.starting_distribution("jtp_split", (0.0, 0.5))
    assert mean[8] == 1.0 and spread[8] > 0 and spread[names.index("a0")] == pytest.approx(0.8)


def test_search_by_reward_maximises_the_reward_per_planned_step(gait):
    env = gym.make("HoneyBadger-TrackXY-JTP-v0", reset_noise_scale=0.0, reward_scale=1.0).unwrapped
    try:
        standing = gait.rollout(env, "jtp", None, (0.0, 0.5), 2.5, 0)
        # standing earns r_track-xy's 0.5 less its small penalties, every one of the 100 steps
        assert standing["steps"] == 100 and standing["reward"] == pytest.approx(standing["return"] / 100)
        assert 0.45 < standing["reward"] < 0.5
        params, best, history = gait.search(env, "jtp", (0.0, 0.5), iterations=2, population=3, elite=2,
                                            seconds=2.5, seed=0, verbose=False, score="reward")
        run = gait.rollout(env, "jtp", params, (0.0, 0.5), 2.5, 0)
        assert best == pytest.approx(run["reward"]) and best != pytest.approx(run["score"])
        with pytest.raises(ValueError, match="unknown score 'return'"):
            gait.search(env, "jtp", (0.0, 0.5), 1, 3, 2, 2.5, 0, score="return")
    finally:
        env.close()
    # a fall forfeits the steps it did not walk
    cpg = gym.make("HoneyBadger-TrackX-CPG-v0", reset_noise_scale=0.0).unwrapped
    try:
        fall = gait.rollout(cpg, "cpg", (3.0, 1.0, 3.0, 2.0, 3.0, 3.0), (0.5, 0.0), 6.0, 0)
        assert fall["fell"] and fall["reward"] == pytest.approx(fall["return"] / 240)
    finally:
        cpg.close()


def test_script_refuses_split_abduction_on_a_cpg_env():
    result = subprocess.run(cwd=ROOT, args=[*STUDY, "--env", "HoneyBadger-TrackX-CPG-v0", "--split-abduction"],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2 and "--split-abduction needs a JTP env" in result.stderr


def test_a_started_search_tries_its_start_and_keeps_searching_it(gait):
    start = {"f": 4.0, "a2": 0.8, "a0": 1.6}
    low, high, mean, spread = gait.starting_distribution("jtp", (0.0, 0.5), start=start)
    names = gait.FAMILIES["jtp"]["names"]
    for name, value in start.items():
        i = names.index(name)
        assert mean[i] == value and low[i] < value < high[i] and spread[i] > 0  # moved, not held
    free = gait.starting_distribution("jtp", (0.0, 0.5))
    np.testing.assert_array_equal(spread, free[3])
    with pytest.raises(ValueError, match="cannot start 'k0'"):
        gait.starting_distribution("jtp", (0.0, 0.5), start={"k0": 1.0})  # only jtp_split has it
    with pytest.raises(ValueError, match=r"cannot start a0 at 3: outside its bounds \[0, 2.5\]"):
        gait.starting_distribution("jtp", (0.0, 0.5), start={"a0": 3.0})
    env = gym.make("HoneyBadger-TrackXY-JTP-v0", reset_noise_scale=0.0).unwrapped
    try:
        whole = dict(zip(names, (4.0, 0.0, 0.8, -1.4, 0.3, -0.1, 1.6, -1.9)))
        started = gait.rollout(env, "jtp", list(whole.values()), (0.0, 0.5), 2.5, 0)
        _, best, _ = gait.search(env, "jtp", (0.0, 0.5), iterations=1, population=2, elite=1, seconds=2.5, seed=0,
                                 verbose=False, score="reward", start=whole)
        assert best >= started["reward"]  # the started gait itself is among the first round's trials
    finally:
        env.close()


def test_script_refuses_a_bad_start_before_searching():
    result = subprocess.run(cwd=ROOT, args=[*STUDY, "--env", "HoneyBadger-MaxX-JTP-v0", "--start", "a0=9"],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2 and "--start: cannot start a0 at 9" in result.stderr
    assert "round 1" not in result.stdout
