"""On-robot sessions through the real-robot env (an in-process fake robot here; the digital twin over DDS below)."""

import time

import gymnasium as gym
import numpy as np
import pytest
from test_real_env import FakeRobot

import honeybadger_gym  # noqa: F401
from honeybadger_gym import constants as C
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession

pytestmark = pytest.mark.realtime  # wall-clock loops: a failure says how loaded the machine was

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


def _slow_learner_session(tmp_path, monkeypatch, name, on_update=None, wrap=None, **session_kwargs):
    """A session on the fake robot whose every update takes 40 ms (longer than the 25 ms tick: a slow laptop), with
    40-step episodes that run to their time limit (the robot is standing when each ends)."""
    robot = FakeRobot()

    def operator(env, reason):
        robot.quat = np.array([1.0, 0.0, 0.0, 0.0])  # put the robot back upright

    env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport=robot, stand_up_duration=0.1, settle_duration=0.0,
                   operator=operator, max_episode_steps=40)
    if wrap is not None:
        env = wrap(env, robot)
    session = OnRobotSession("HoneyBadger-Real-TrackX-CPG-v0", env=env, log_dir=tmp_path / name, total_steps=160,
                             hyperparams=SMALL, checkpoint_every=1000, console="none", log_formats=("csv",), seed=0,
                             **session_kwargs)
    train, damped_during_update = CrossQ.train, []

    def slow_train(model, *args, **kwargs):
        damped_during_update.append(env.unwrapped.damped)
        if on_update is not None:
            on_update(session)
        time.sleep(0.04)
        return train(model, *args, **kwargs)

    monkeypatch.setattr(CrossQ, "train", slow_train)
    return session, session.run(), damped_during_update, robot


def _is_damping(command):
    kind, payload = command
    return kind == "pd" and not payload["kp"].any()


def _targets_before_damping(robot):
    """The last position targets before each switch from position control to damping."""
    return [robot.commands[i - 1][1] for i in range(1, len(robot.commands))
            if _is_damping(robot.commands[i]) and robot.commands[i - 1][0] == "position"]


def test_a_learner_slower_than_the_tick_catches_up_between_episodes_with_the_robot_damped(tmp_path, monkeypatch):
    session, summary, damped_during_update, robot = _slow_learner_session(tmp_path, monkeypatch, "catch_up",
                                                                          catch_up_lag=5)
    assert summary["episodes"] == 4 and summary["steps"] == summary["timed_ticks"] == 160
    assert abs(summary["tick_period"]["mean"] - 0.025) < 0.002  # the loop itself was never slowed down
    assert summary["updates"] == 120 and summary["utd"] == 1.0  # every owed update done by the end
    # learning starts at the first episode's end (step 40); waits after the second and third (each owes ~15
    # updates, more than the lag of 5) and at the end
    assert summary["catch_ups"] == 3 and summary["catch_up_seconds"] > 1.0
    assert 0 < sum(damped_during_update) < len(damped_during_update)  # some updates ran with the robot damped
    # each time the standing robot was sat down under position control (to the crouch), never dropped
    before_damping = _targets_before_damping(robot)
    assert len(before_damping) == 3
    for targets in before_damping:
        np.testing.assert_allclose(targets, C.CROUCH_JOINT_POS, atol=1e-9)
    assert robot.last_is_damping()
    log = (tmp_path / "catch_up" / "progress.csv").read_text().splitlines()
    assert "onrobot/catch_up_seconds" in log[0].split(",")


def test_without_catch_up_a_slow_learner_lags_and_the_ratio_says_so(tmp_path, monkeypatch):
    session, summary, damped_during_update, _ = _slow_learner_session(tmp_path, monkeypatch, "no_catch_up",
                                                                      catch_up=0)
    assert summary["catch_ups"] == 0 and summary["catch_up_seconds"] == 0.0
    assert summary["utd"] < 0.85  # 40 ms updates in 25 ms ticks: about 0.6 of the owed updates
    assert summary["utd"] == summary["updates"] / (160 - SMALL["learning_starts"])


def test_a_standing_robot_is_not_put_down_for_a_small_lag(tmp_path, monkeypatch):
    """Below ``catch_up_lag`` owed updates (here 100; the ~15 to 30 owed after each 40-step episode) a standing
    robot is not put down for the learner: only the session's end waits."""
    session, summary, _, robot = _slow_learner_session(tmp_path, monkeypatch, "small_lag", catch_up_lag=100)
    assert summary["catch_ups"] == 1 and summary["utd"] == 1.0
    assert len(_targets_before_damping(robot)) == 1  # only the end's sit-down


def test_after_a_fall_every_owed_update_is_done_and_the_robot_is_not_moved(tmp_path, monkeypatch):
    """A fall (the robot tipped at step 60) ends the episode in damping: the session waits for the learner even
    with a lag it would tolerate from a standing robot, sends no sit-down, and the operator then puts it back."""

    class TipOver(gym.Wrapper):
        def __init__(self, env, robot):
            super().__init__(env)
            self.robot, self.steps = robot, 0

        def step(self, action):
            self.steps += 1
            if self.steps == 60:
                self.robot.quat = np.array([np.cos(0.5), np.sin(0.5), 0.0, 0.0])  # 57 deg of roll
            return super().step(action)

    session, summary, _, robot = _slow_learner_session(tmp_path, monkeypatch, "fall", wrap=TipOver,
                                                       catch_up_lag=1000)
    assert summary["falls"] == 1 and summary["steps"] == 160, summary["end_causes"]
    assert summary["end_causes"] == {"fall:tilt": 1}
    assert summary["catch_ups"] == 2 and summary["utd"] == 1.0  # after the fall and at the end
    before_damping = _targets_before_damping(robot)
    assert len(before_damping) == 2  # the fall's own damping (no sit-down there), then the end's sit-down
    assert np.abs(before_damping[0] - C.CROUCH_JOINT_POS).max() > 0.5
    np.testing.assert_allclose(before_damping[1], C.CROUCH_JOINT_POS, atol=1e-9)


def test_ctrl_c_while_the_learner_catches_up_stops_without_standing_the_robot_up(tmp_path, monkeypatch):
    """A stop request (what Ctrl-C does) during a wait ends it; the robot, sat down and damped, is not stood up
    again, and the session stops cleanly with its checkpoint."""

    def stop_while_catching_up(session):
        if session._status == "catching up" and not session._stop_requested:
            session.request_stop("test: stop while catching up")

    session, summary, _, robot = _slow_learner_session(tmp_path, monkeypatch, "stopped", catch_up_lag=5,
                                                       on_update=stop_while_catching_up)
    assert summary["stopped"] == "test: stop while catching up" and summary["steps"] == 80
    first_damping = next(i for i, c in enumerate(robot.commands) if _is_damping(c) and i > 0
                         and robot.commands[i - 1][0] == "position")
    assert all(_is_damping(c) for c in robot.commands[first_damping:])  # nothing but damping after the sit-down
    assert CheckpointManager(tmp_path / "stopped" / "checkpoints").latest().step == 80
