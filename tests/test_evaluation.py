"""sb3_crossq_loco.evaluation: the figures evaluate_locomotion reads from a known episode."""

import math

import gymnasium as gym
import numpy as np
import pytest

from sb3_crossq_loco.evaluation import evaluate_locomotion, turned


class CirclingEnv(gym.Env):
    """Walks 0.5 m/s forward and turns 0.54 rad/s for 400 steps of 1/40 s (309.4 deg), reporting what the
    HoneyBadger envs report; ``with_heading=False`` leaves the heading out, as the real robot's env does."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, with_heading: bool = True) -> None:
        self.with_heading = with_heading

    def _info(self) -> dict:
        info = {"velocity": np.array([0.5, 0.0, 0.0]), "command": np.array([0.5, 0.0]), "action_rate": 0.0}
        if self.with_heading:
            info["heading"] = math.remainder(0.3 + 0.54 * self.t / 40, 2 * math.pi)
        return info

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), self._info()

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, False, self.t >= 400, self._info()


class StandStill:
    def predict(self, obs, deterministic=True):
        return np.zeros(1, np.float32), None


gym.register("CirclingStub-v0", entry_point=CirclingEnv)


def test_a_circle_reads_as_its_whole_turn_and_a_robot_without_heading_reads_none():
    summary = evaluate_locomotion(StandStill(), "CirclingStub-v0", episodes=2)
    assert summary["yaw_drift_deg"] == pytest.approx(math.degrees(0.54 * 10), rel=1e-9)  # 309.4, not 50.6
    assert summary["tracking_error"] == pytest.approx(0.0) and summary["mean_vx"] == pytest.approx(0.5)
    assert evaluate_locomotion(StandStill(), "CirclingStub-v0", episodes=1,
                               env_kwargs={"with_heading": False})["yaw_drift_deg"] is None


def test_turned_unwraps_and_keeps_the_sign():
    headings = [math.remainder(3.0 + 0.1 * k, 2 * math.pi) for k in range(100)]  # crosses +-pi
    assert turned(headings) == pytest.approx(9.9, rel=1e-9)
    assert turned([-h for h in headings]) == pytest.approx(-9.9, rel=1e-9)
    assert turned([1.0]) == 0.0
