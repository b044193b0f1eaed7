"""The real-robot env against an in-process fake robot: loop, clock, safety, reset, shared code.

The fake (a :class:`Transport` publishing readings from a thread at 200 Hz) follows position
commands exactly, so what the env sends and what it reads can be checked; the DDS path and the
MuJoCo twin are tested in the twin's integration tests.
"""

from __future__ import annotations

import threading
import time

import gymnasium as gym
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401 - registers the ids
from honeybadger_gym import constants as C
from honeybadger_gym.locomotion import RobotState
from honeybadger_gym.real.clock import Ticker
from honeybadger_gym.real.env import HoneyBadgerRealEnv, make_transport
from honeybadger_gym.real.transport import ImuReading, JointReading, Transport, canonical_order

pytestmark = pytest.mark.realtime  # wall-clock loops: a failure says how loaded the machine was

CROUCH = np.array([q for leg in C.LEG_NAMES for q in (0.0, 1.3 * np.sign(C.NOMINAL_LEG_POSE[leg][1]),
                                                      2.4 * np.sign(C.NOMINAL_LEG_POSE[leg][2]))])


class FakeRobot(Transport):
    """A robot that is wherever its last position command put it, read at ``rate`` Hz."""

    def __init__(self, rate: float = C.SENSOR_RATE, start: np.ndarray = C.NOMINAL_JOINT_POS) -> None:
        super().__init__()
        self.q = np.array(start, dtype=float)
        self.effort = np.zeros(C.NUM_JOINTS)
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.gyro = np.zeros(3)
        self.acc = np.array([0.0, 0.0, 9.81])
        self.commands: list[tuple[str, object]] = []
        self.publishing = threading.Event()
        self.publishing.set()
        self.follow = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(1.0 / rate,), daemon=True)
        self._thread.start()

    def _run(self, period: float) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
            if not self.publishing.is_set():
                continue
            now = time.monotonic()
            self.joints.put(JointReading(now, now, self.q.copy(), np.zeros(C.NUM_JOINTS), self.effort.copy()))
            self.imu.put(ImuReading(now, now, self.quat.copy(), self.gyro.copy(), self.acc.copy()))

    def send_positions(self, targets: np.ndarray) -> None:
        self.sent += 1
        self.commands.append(("position", np.array(targets)))
        if self.follow:
            self.q = np.array(targets, dtype=float)

    def send_joint_command(self, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray,
                           kp: np.ndarray, kd: np.ndarray) -> None:
        self.sent += 1
        self.commands.append(("pd", {"position": np.array(position), "kp": np.array(kp), "kd": np.array(kd)}))
        if self.follow and np.any(kp > 0):
            self.q = np.array(position, dtype=float)

    def request_reset(self, pose: str = "crouch") -> None:
        self.commands.append(("reset", pose))
        self.q = CROUCH.copy() if pose == "crouch" else C.NOMINAL_JOINT_POS.copy()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()

    def last_is_damping(self) -> bool:
        kind, payload = self.commands[-1]
        return kind == "pd" and not payload["kp"].any() and np.allclose(payload["kd"], C.DAMPING_KD)


def make_env(robot: FakeRobot | None = None, **kwargs: object) -> tuple[HoneyBadgerRealEnv, FakeRobot, list]:
    robot = robot or FakeRobot()
    calls: list[str] = []
    kwargs.setdefault("stand_up_duration", 0.1)
    kwargs.setdefault("settle_duration", 0.0)
    env = HoneyBadgerRealEnv(transport=robot, operator=lambda env, reason: calls.append(reason), **kwargs)
    return env, robot, calls


@pytest.fixture
def env_robot():
    env, robot, calls = make_env()
    yield env, robot, calls
    env.close()


def test_registered_real_ids_share_the_sim_spaces():
    for real_id, sim_id in zip(honeybadger_gym.REAL_ENV_IDS, honeybadger_gym.SIM_ENV_IDS, strict=True):
        assert real_id == sim_id.replace("HoneyBadger-", "HoneyBadger-Real-")
        assert gym.spec(real_id).max_episode_steps == 800  # 20 s at 40 Hz
    robot = FakeRobot()
    env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport=robot, operator=lambda env, reason: None)
    sim = gym.make("HoneyBadger-TrackX-CPG-v0")
    assert env.observation_space == sim.observation_space and env.action_space == sim.action_space
    env.close()
    sim.close()


def test_observation_and_reward_are_the_sim_envs_code():
    """The same reading gives the same observation and reward in both backends' cores."""
    env, robot, _ = make_env(control="cpg", cpg_frequency=C.CPG_FREQUENCY)
    sim = gym.make("HoneyBadger-TrackX-CPG-v0", reward_scale=1.0).unwrapped  # the class's scale, as the real one here
    rng = np.random.default_rng(0)
    state = RobotState(joint_pos=C.NOMINAL_JOINT_POS + rng.normal(0, 0.05, 12), joint_vel=rng.normal(0, 1, 12),
                       joint_torque=rng.normal(0, 2, 12), quat=np.array([0.99, 0.05, -0.03, 0.1]) / 1.0065,
                       angular_velocity=rng.normal(0, 0.3, 3), linear_acceleration=np.array([0.3, -0.1, 9.7]),
                       linear_velocity=np.array([0.4, 0.05, 0.0]))
    for core in (env.core, sim.core):
        core.reset(np.array([0.5, 0.0]))
    np.testing.assert_array_equal(env.core.observe(state), sim.core.observe(state))
    assert env.core.reward(state) == sim.core.reward(state)
    env.close()
    robot.close()


def test_yaw_rate_window_reaches_the_real_envs_reward():
    """The real env's r_yaw over a window is the sim env's, reading for reading."""
    env, robot, _ = make_env(yaw_rate_window=0.5)
    sim = gym.make("HoneyBadger-TrackX-JTP-v0", yaw_rate_window=0.5).unwrapped
    state = RobotState(joint_pos=C.NOMINAL_JOINT_POS.copy(), joint_vel=np.zeros(12), joint_torque=np.zeros(12),
                       quat=np.array([1.0, 0.0, 0.0, 0.0]), angular_velocity=np.zeros(3),
                       linear_acceleration=np.array([0.0, 0.0, 9.81]), linear_velocity=np.array([0.5, 0.0, 0.0]))
    yaw = {}
    for name, core in (("real", env.core), ("sim", sim.core)):
        core.reset(np.array([0.5, 0.0]))
        yaw[name] = []
        for k in range(25):
            state.angular_velocity = np.array([0.0, 0.0, 0.2 + 0.6 * (-1) ** k])
            yaw[name].append(core.finish_step(state, state, state.linear_velocity)[3]["reward_terms"]["yaw"])
    assert yaw["real"] == yaw["sim"]
    assert yaw["real"][-1] == pytest.approx(-0.1 * 0.2)  # 20 alternating steps average to the 0.2 turn
    env.close()
    sim.close()
    robot.close()


def test_action_gain_reaches_the_real_envs_targets():
    """The real env sends the targets the sim env would for the same gained action."""
    env, robot, _ = make_env(action_gain=1.25, action_filter="none")
    sim = gym.make("HoneyBadger-TrackX-JTP-v0", action_gain=1.25, action_filter="none").unwrapped
    action = np.linspace(-1.0, 1.0, 12)
    np.testing.assert_array_equal(env.core.joint_targets(action), sim.core.joint_targets(action))
    assert env.core.action_gain == 1.25
    np.testing.assert_array_equal(env.core.action, np.clip(1.25 * action, -1.0, 1.0))
    env.close()
    sim.close()
    robot.close()


def test_a_filter_started_at_zero_eases_the_robots_first_command_as_in_the_sim():
    """With ``start="zero"`` the first targets sent after each reset are smoothed from the standing pose, as the sim
    env's are; by default (the filter starts at the first action) they are the action's in full."""
    full = np.tile(C.JTP_ACTION_SCALE, 4)
    for start, first in (("zero", 0.496), ("first", 1.0)):
        env, robot, _ = make_env(action_filter_kwargs={"start": start})
        sim = gym.make("HoneyBadger-TrackX-JTP-v0", action_filter_kwargs={"start": start}).unwrapped
        sim_targets: list[np.ndarray] = []
        targets_of = sim.core.joint_targets
        sim.core.joint_targets = lambda a, f=targets_of, kept=sim_targets: kept.append(f(a)) or kept[-1]
        for episode in range(2):  # a reset starts the filter again
            env.reset(seed=episode)
            sim.reset(seed=episode)
            env.step(np.ones(12))
            sim.step(np.ones(12))
            kind, sent = robot.commands[-1]
            assert kind == "position"
            np.testing.assert_allclose(sent - C.NOMINAL_JOINT_POS, first * full, atol=1e-3)
            np.testing.assert_array_equal(sent, sim_targets[-1])
            env.step(np.ones(12))  # the second step moves on towards the action (0.708 of it, or stays at 1)
            assert np.all(robot.commands[-1][1] - C.NOMINAL_JOINT_POS >= sent - C.NOMINAL_JOINT_POS - 1e-12)
        env.close()
        sim.close()
        robot.close()


def test_track_xy_reward_reaches_the_real_envs_reward():
    """The real env's TrackXY task term under ``track_xy_reward="release"`` is the sim env's, and standing pays 0."""
    env, robot, _ = make_env(task="track_xy", track_xy_reward="release")
    sim = gym.make("HoneyBadger-TrackXY-JTP-v0", track_xy_reward="release").unwrapped
    state = RobotState(joint_pos=C.NOMINAL_JOINT_POS.copy(), joint_vel=np.zeros(12), joint_torque=np.zeros(12),
                       quat=np.array([1.0, 0.0, 0.0, 0.0]), angular_velocity=np.zeros(3),
                       linear_acceleration=np.array([0.0, 0.0, 9.81]), linear_velocity=np.zeros(3))
    tasks = {}
    for name, core in (("real", env.core), ("sim", sim.core)):
        core.reset(np.array([0.0, -0.5]))
        tasks[name] = []
        for velocity in (np.zeros(3), np.array([0.0, -0.25, 0.0])):
            state.linear_velocity = velocity  # the reward reads the state's body velocity
            tasks[name].append(core.finish_step(state, state, velocity)[3]["reward_terms"]["task"])
    assert tasks["real"] == tasks["sim"]
    assert tasks["real"] == pytest.approx([0.0, 0.5])  # standing pays nothing, half the command half the term
    env.close()
    sim.close()
    robot.close()


def test_nan_action_is_never_sent_and_the_robot_is_damped(env_robot):
    """A broken action sends nothing of itself: the motors go to damping (the robot is not left holding its last
    target) and the episode ends; the next reset starts a new one."""
    env, robot, calls = env_robot
    for bad in (np.full(12, np.nan), np.r_[np.zeros(11), np.inf], np.zeros(5)):
        env.reset(seed=0)
        sent = len(robot.commands)
        with pytest.raises(ValueError):
            env.step(bad)
        assert len(robot.commands) == sent + 1 and robot.last_is_damping()
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(np.zeros(12))
    assert calls[-1] == "safety:invalid_action"
    env.reset(seed=0)
    sent = len(robot.commands)
    env.step(np.zeros(12))
    assert len(robot.commands) == sent + 1 and robot.commands[-1][0] == "position"


def test_targets_are_the_controllers_clipped_to_the_joint_ranges(env_robot):
    env, robot, _ = env_robot
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.ones(12) * 5.0)  # clipped to 1 first
    kind, sent = robot.commands[-1]
    assert kind == "position"
    np.testing.assert_array_equal(sent, info["targets"])
    assert np.all(sent >= C.JOINT_LOWER) and np.all(sent <= C.JOINT_UPPER)
    assert np.all(np.abs(sent - C.NOMINAL_JOINT_POS) <= np.tile(C.JTP_ACTION_SCALE, 4) + 1e-12)


def test_pd_mode_sends_gains():
    env, robot, _ = make_env(command_mode="pd", kp=40.0, kd=2.0)
    env.reset(seed=0)
    env.step(np.zeros(12))
    kind, payload = robot.commands[-1]
    assert kind == "pd"
    np.testing.assert_array_equal(payload["kp"], np.full(12, 40.0))
    np.testing.assert_array_equal(payload["kd"], np.full(12, 2.0))
    env.close()


def test_the_loop_holds_40_hz_and_counts_overruns(env_robot):
    env, robot, _ = env_robot
    env.reset(seed=0)
    periods = []
    for _ in range(40):
        _, _, terminated, _, info = env.step(np.zeros(12))
        assert not terminated
        periods.append(info["timing"]["period"])
    assert abs(np.mean(periods) - 0.025) < 1e-3
    assert info["timing"]["overruns"] == 0
    time.sleep(0.035)  # the agent took too long: this tick is late
    _, _, _, _, info = env.step(np.zeros(12))
    assert info["timing"]["overrun"] and info["timing"]["overruns"] == 1
    assert info["timing"]["busy"] >= 0.035


@pytest.mark.parametrize("cause, spoil", [
    ("joint_limit:fr_j2", lambda r: r.q.__setitem__(2, C.JOINT_UPPER[2] - 0.01)),
    ("tilt", lambda r: setattr(r, "quat", np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0]))),  # 34 deg roll
    ("angular_speed", lambda r: setattr(r, "gyro", np.array([0.0, 0.0, 4.5]))),
    ("torque:rl_j1", lambda r: r.effort.__setitem__(7, 18.5)),
    ("nan", lambda r: setattr(r, "acc", np.array([0.0, np.nan, 9.81]))),
    ("stale_state:joint_states", lambda r: r.publishing.clear()),
])
def test_each_safety_trigger_damps_and_ends_the_episode(cause, spoil):
    env, robot, calls = make_env()
    env.reset(seed=0)
    env.step(np.zeros(12))
    robot.follow = False
    spoil(robot)
    time.sleep(0.12 if cause.startswith("stale") else 0.02)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["safety_trigger"] == cause
    assert robot.last_is_damping()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(12))
    env.close()


def test_stale_state_is_seen_within_the_timeout():
    env, robot, _ = make_env()
    env.reset(seed=0)
    robot.publishing.clear()
    start = time.monotonic()
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.zeros(12))
        if terminated:
            break
    assert info["safety_trigger"] == "stale_state:joint_states"
    assert time.monotonic() - start <= C.STALE_STATE_TIMEOUT + C.STALE_STATE_GRACE + 2 * env.control_dt + 0.01
    env.close()


def test_reset_calls_the_operator_after_falls_but_not_after_timeouts(env_robot):
    env, robot, calls = env_robot
    _, info = env.reset(seed=0)
    assert calls == ["start"] and info["operator_intervention"]
    env.step(np.zeros(12))
    _, info = env.reset()  # the time limit ended the episode: the robot still stands
    assert calls == ["start"] and not info["operator_intervention"]
    robot.gyro = np.array([0.0, 0.0, 5.0])
    time.sleep(0.02)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["fell"] and info["fall_cause"] == "angular_speed"
    robot.gyro = np.zeros(3)
    env.reset()
    assert calls == ["start", "safety:angular_speed"]
    assert env.operator_interventions == 2


def test_stand_up_interpolates_smoothly_to_the_nominal_pose():
    robot = FakeRobot(start=CROUCH)
    env, robot, _ = make_env(robot, stand_up_duration=0.5, settle_duration=0.1)
    env.reset(seed=0)
    targets = np.array([c[1] for c in robot.commands if c[0] == "position"])
    assert len(targets) == 20 + 4  # 0.5 s and 0.1 s at 40 Hz
    np.testing.assert_allclose(targets[-1], C.NOMINAL_JOINT_POS)
    np.testing.assert_allclose(targets[0], CROUCH + (C.NOMINAL_JOINT_POS - CROUCH) * (3 / 400 - 2 / 8000), atol=1e-12)
    progress = (targets - CROUCH) / (C.NOMINAL_JOINT_POS - CROUCH)
    assert np.all(np.diff(progress, axis=0) >= -1e-12)  # monotone, every joint alike
    assert np.ptp(progress, axis=1).max() < 1e-9
    env.close()


def test_a_robot_that_will_not_stand_gives_up_and_damps():
    env, robot, calls = make_env(stand_up_attempts=2)
    robot.quat = np.array([np.cos(0.4), np.sin(0.4), 0.0, 0.0])  # lying on its side
    with pytest.raises(RuntimeError, match="did not stand up in 2 attempts"):
        env.reset(seed=0)
    assert calls == ["start", "safety:tilt"]
    assert robot.last_is_damping()
    env.close()


def test_no_robot_gives_a_clear_error_quickly():
    robot = FakeRobot()
    robot.publishing.clear()
    time.sleep(0.01)
    robot.joints.drain()
    env, robot, _ = make_env(robot, state_timeout=0.3)
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="no fresh /joint_states and /imu within 0.3 s"):
        env.reset(seed=0)
    assert time.monotonic() - start < 1.0
    env.close()


def test_estimator_integrates_each_imu_sample():
    """A constant forward acceleration, legs still: the estimate follows IMU, pulled back by odometry."""
    env, robot, _ = make_env(estimator_kwargs={"use_odometry": False})
    env.reset(seed=0)
    robot.acc = np.array([1.0, 0.0, 9.81])  # 1 m/s^2 forward
    t0 = time.monotonic()
    for _ in range(20):
        _, _, _, _, info = env.step(np.zeros(12))
    elapsed = time.monotonic() - t0
    assert info["velocity"][0] == pytest.approx(elapsed, abs=0.06)
    env.close()


def test_bad_keywords_are_named():
    robot = FakeRobot()
    with pytest.raises(TypeError, match="unknown keyword"):
        HoneyBadgerRealEnv(transport=robot, kpp=3)
    with pytest.raises(ValueError, match="command_mode"):
        HoneyBadgerRealEnv(transport=robot, command_mode="torque")
    with pytest.raises(ValueError, match="operator"):
        HoneyBadgerRealEnv(transport=robot, operator="robot")
    with pytest.raises(ValueError, match=r"stale_grace must be a finite number in \[0, 0.1\] s, got -0.01"):
        HoneyBadgerRealEnv(transport=robot, stale_grace=-0.01)
    robot.close()
    with pytest.raises(ValueError, match="transport"):
        make_transport("zenoh")


def test_joint_names_are_matched_in_any_order():
    names = list(reversed(C.JOINT_NAMES)) + ["extra_joint"]
    values = np.arange(13.0)
    np.testing.assert_array_equal(values[canonical_order(names)], 11.0 - np.arange(12.0))
    with pytest.raises(ValueError, match=r"lacks joint\(s\) \['fr_j0'\]"):
        canonical_order(names[:-2])


def test_ticker_has_no_drift_and_skips_after_a_long_stall():
    now = [0.0]
    ticker = Ticker(0.025, clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s + 0.0004))
    for _ in range(100):
        now[0] += 0.010  # work
        timing = ticker.wait()
    assert now[0] == pytest.approx(100 * 0.025 + 0.0004, abs=1e-9)  # sleep overshoot does not add up
    assert timing["overruns"] == 0
    now[0] += 0.080  # a stall of three periods
    timing = ticker.wait()
    assert timing["overrun"] and timing["skipped"] == 2
    now[0] += 0.001
    timing = ticker.wait()
    assert not timing["overrun"]
    assert now[0] % 0.025 == pytest.approx(0.0004, abs=1e-6)  # back on the grid


def test_console_operator_says_why_and_waits_for_enter():
    import io

    from honeybadger_gym.real.operator import console_operator, make_operator

    out, asked = io.StringIO(), []
    console_operator(None, "fall:tilt", stream=out, read=lambda prompt: asked.append(prompt) or "")
    assert "The episode ended: fall:tilt." in out.getvalue() and "press Enter" in out.getvalue()
    assert asked == [""]
    assert make_operator("console") is console_operator
    env, robot, _ = make_env()
    robot.commands.clear()
    with env.keep_damping(rate=100.0):  # the motors stay damped while the person works
        time.sleep(0.1)
    assert len(robot.commands) >= 5 and all(kind == "pd" for kind, _ in robot.commands)
    assert robot.last_is_damping()
    env.close()


def test_the_cpg_offset_box_is_the_sim_envs_for_each_task():
    for task in ("track_x", "track_xy"):
        env, robot, _ = make_env(task=task, control="cpg")
        sim = gym.make(f"HoneyBadger-{'TrackXY' if task == 'track_xy' else 'TrackX'}-CPG-v0").unwrapped
        np.testing.assert_array_equal(env.core.controller.bound, sim.core.controller.bound)
        env.close()
    np.testing.assert_array_equal(sim.core.controller.bound, C.CPG_OFFSET_BOUND_OMNI)
    real, _, _ = make_env(task="track_x", control="cpg", cpg_offset_space="joint")  # the release's variant, as in sim
    sim = gym.make("HoneyBadger-TrackX-CPG-v0", cpg_offset_space="joint").unwrapped
    assert real.core.controller.offset_space == sim.core.controller.offset_space == "joint"
    np.testing.assert_array_equal(real.core.controller.bound, sim.core.controller.bound)
    real.close()


@pytest.mark.parametrize("kwargs", [dict(control="jtp"), dict(control="cpg"),
                                    dict(control="cpg", cpg_offset_space="joint")])
def test_the_real_env_mirrors_as_the_sim_env(kwargs):
    """``mirror_maps`` (what mirrored replay reads) is the shared core's, so an on-robot run
    mirrors its transitions as the simulation does."""
    real, robot, _ = make_env(**kwargs)
    sim_id = f"HoneyBadger-TrackX-{kwargs['control'].upper()}-v0"
    sim = gym.make(sim_id, **{k: v for k, v in kwargs.items() if k != "control"}).unwrapped
    for name in ("observation_perm", "observation_sign", "action_perm", "action_sign"):
        np.testing.assert_array_equal(getattr(real.mirror_maps, name), getattr(sim.mirror_maps, name))
    cartesian = kwargs["control"] == "cpg" and "cpg_offset_space" not in kwargs
    expected = np.tile([1.0, -1.0, 1.0], 4) if cartesian else -np.ones(12)  # a foot's y, or every joint (MAB)
    np.testing.assert_array_equal(real.mirror_maps.action_sign, expected)
    real.close()
    sim.close()
    robot.close()
