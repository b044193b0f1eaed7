"""On-robot sessions through the real-robot env (an in-process fake robot here; the digital twin over DDS below)."""

import gymnasium as gym
import numpy as np
from test_real_env import FakeRobot

import honeybadger_gym  # noqa: F401
from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession

SMALL = {"learning_starts": 40, "batch_size": 32, "policy_kwargs": {"net_arch": [64, 64]}}


def test_session_drives_the_real_env_and_leaves_the_robot_damped(tmp_path):
    robot, operator_calls = FakeRobot(), []
    env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport=robot, stand_up_duration=0.1, settle_duration=0.0,
                   operator=lambda env, reason: operator_calls.append(reason))
    session = OnRobotSession("HoneyBadger-Real-TrackX-CPG-v0", env=env, log_dir=tmp_path / "real", total_steps=120,
                             hyperparams=SMALL, checkpoint_every=60, console="none", log_formats=("csv",), seed=0)
    summary = session.run()
    assert operator_calls == ["start"] and summary["interventions"] == 1  # the first placement by the operator
    assert summary["timed_ticks"] == 120 and summary["steps"] == 120  # the env's own 40 Hz clock, never blocked
    assert summary["tick_period"]["mean"] == np.float64(summary["tick_period"]["mean"])
    assert abs(summary["tick_period"]["mean"] - 0.025) < 0.002
    assert summary["overruns"] <= 2 and summary["utd"] >= 0.95
    assert robot.last_is_damping()  # the session's damp() then close()
    assert CheckpointManager(tmp_path / "real" / "checkpoints").latest().step == 120
