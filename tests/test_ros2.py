"""A robot on ROS 2's default settings: a plain rclpy node on Fast DDS, reached over both transports.

``tests/ros2_robot.py`` is the robot: the standard messages only, ROS 2's default QoS for commands, Fast DDS pinned to
loopback (``FASTDDS_DEFAULT_PROFILES_FILE``, set by ``conftest.py``). The ``"dds"`` transport (Cyclone DDS) must match
its Fast DDS writers despite their type objects, the ``"ros2"`` transport (rclpy, from the ``[ros2]`` extra) must
start with the standard messages alone, and both must take their domain from ``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401
from honeybadger_gym.real.dds import DDSTransport, resolve_domain_id

pytestmark = pytest.mark.realtime  # wall-clock loops: a failure says how loaded the machine was

ROBOT = Path(__file__).resolve().parent / "ros2_robot.py"


class StandInRobot:
    """``tests/ros2_robot.py`` in a subprocess on one domain; :meth:`stop` returns its report."""

    def __init__(self, tmp_path: Path, domain: int, *args: str) -> None:
        self.ready, self.report = tmp_path / f"ready-{domain}", tmp_path / f"report-{domain}.json"
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
        self.process = subprocess.Popen([sys.executable, str(ROBOT), "--ready-file", str(self.ready), "--report",
                                         str(self.report), *args], env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 30.0
        while not self.ready.exists():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the stand-in robot did not start: {self.process.stdout.read()}")
            time.sleep(0.05)
        self.started = float(self.ready.read_text())

    def stop(self) -> dict:
        self.process.send_signal(signal.SIGTERM)
        output = self.process.communicate(timeout=30)[0]
        assert self.process.returncode == 0, output
        return json.loads(self.report.read_text())


@pytest.fixture
def stand_in(tmp_path, dds_domain):
    robots = []

    def start(*args):
        robots.append(StandInRobot(tmp_path, dds_domain, *args))
        return robots[-1]

    yield start
    for robot in robots:
        if robot.process.poll() is None:
            robot.process.kill()
            robot.process.wait(10)


def count_positions(transport) -> list[int]:
    """Count the position commands a transport sends (from any thread)."""
    counted, lock, send = [0], threading.Lock(), transport.send_positions

    def counting(targets):
        send(targets)
        with lock:
            counted[0] += 1

    transport.send_positions = counting
    return counted


@pytest.mark.parametrize("transport", ["dds", "ros2"])
def test_a_plain_rclpy_robot_on_fast_dds_is_stood_up_driven_at_40_hz_and_its_silence_seen(stand_in, dds_domain,
                                                                                           transport):
    # silent 8 s after it started: the env's discovery and stand-up take 1 to 4 s on a loaded machine, which leaves
    # more than 80 driven steps before the silence and less than the loop's 400
    silent_after = 8.0
    robot = stand_in("--silent-after", str(silent_after))
    env = gym.make("HoneyBadger-Real-TrackX-JTP-v0", transport=transport, transport_kwargs={"domain_id": dds_domain},
                   operator=lambda env, reason: None, stand_up_duration=0.5, settle_duration=0.0)
    inner = env.unwrapped
    sent = count_positions(inner.transport)
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all() and info["stand_up_attempts"] == 1
    periods, stale_at = [], None
    for _ in range(400):
        _, _, terminated, _, info = env.step(np.zeros(12))
        if terminated:
            stale_at = time.monotonic()
            break
        periods.append(info["timing"]["period"])
    assert info["safety_trigger"] in ("stale_state:joint_states", "stale_state:imu")
    assert stale_at - (robot.started + silent_after) < 0.5  # the silence is seen within 0.5 s
    assert len(periods) > 80 and abs(np.mean(periods) - 0.025) < 0.001
    assert info["timing"]["overruns"] <= max(2, len(periods) // 50)
    time.sleep(0.3)  # what was sent reaches the robot, which still listens
    env.close()
    report = robot.stop()
    assert report["commands"] == sent[0] > 100  # every command reached the node


def test_the_rclpy_transport_drives_the_twin(dds_domain):
    from honeybadger_gym.twin import running_twin

    with running_twin(dds_domain, pose="crouch"):
        env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport="ros2", transport_kwargs={"domain_id": dds_domain},
                       operator="auto", stand_up_duration=0.5, settle_duration=0.0)
        obs, info = env.reset(seed=0)
        assert info["operator_intervention"] and np.isfinite(obs).all()
        for _ in range(40):
            _, _, terminated, _, info = env.step(np.zeros(12))
            assert not terminated, info.get("safety_trigger")
        assert "true_velocity" in info  # the twin's truth (nav_msgs/Odometry) reaches rclpy too
        assert info["sensor_rate"]["joint_states"] > 150
        env.close()


@pytest.mark.parametrize(("transport", "names"), [
    ("dds", ["eProsima Fast DDS publishes /joint_states", "best-effort writer serves only best-effort readers"]),
    ("ros2", ["stand_in_robot publishes /joint_states", "best-effort publisher serves only best-effort subscribers"]),
])
def test_participants_without_data_are_explained(stand_in, dds_domain, transport, names):
    stand_in("--qos", "sensor")
    env = gym.make("HoneyBadger-Real-TrackX-JTP-v0", transport=transport,
                   transport_kwargs={"domain_id": dds_domain, "sensor_reliability": "reliable"},
                   operator=lambda env, reason: None, state_timeout=3.0)
    with pytest.raises(RuntimeError, match="no fresh /joint_states and /imu within 3.0 s") as raised:
        env.reset(seed=0)
    for name in names:
        assert name in str(raised.value)
    env.close()


def test_an_empty_domain_says_so(dds_domain):
    env = gym.make("HoneyBadger-Real-TrackX-JTP-v0", transport_kwargs={"domain_id": dds_domain},
                   operator=lambda env, reason: None, state_timeout=0.5)
    with pytest.raises(RuntimeError, match=f"no other DDS participant is on domain {dds_domain}"):
        env.reset(seed=0)
    env.close()


def test_every_node_takes_its_domain_from_ros_domain_id(monkeypatch, dds_domain, tmp_path):
    from honeybadger_gym.real.ros2 import ROS2Transport
    from sb3_crossq_loco.onrobot import OnRobotSession

    monkeypatch.setenv("ROS_DOMAIN_ID", str(dds_domain))
    assert resolve_domain_id() == dds_domain and resolve_domain_id(3) == 3  # an explicit domain wins
    for transport in (DDSTransport(), ROS2Transport()):
        assert transport.domain_id == dds_domain
        transport.close()
    explicit = DDSTransport(domain_id=7)
    assert explicit.domain_id == 7
    explicit.close()
    session = OnRobotSession("HoneyBadger-Real-TrackX-JTP-v0", log_dir=tmp_path / "run", total_steps=10,
                             console="none", log_formats=("csv",))  # --domain-id not given
    assert session.env.unwrapped.transport.domain_id == dds_domain
    session.env.close()
    twin = subprocess.run([sys.executable, "-m", "honeybadger_gym.twin", "--duration", "0.5"], capture_output=True,
                          text=True, timeout=60, env={**os.environ})
    assert f"twin ready domain={dds_domain}" in twin.stdout, twin.stderr
    monkeypatch.setenv("ROS_DOMAIN_ID", "robot")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be a whole number in 0..232, got 'robot'"):
        DDSTransport()


def test_position_mode_damping_follows_a_fresh_reading_and_sends_nothing_without_one(dds_domain):
    """Without honeybadger_msgs the rclpy transport damps with position targets at the measured angles; with no
    fresh, finite reading of every joint it sends nothing (the drives' own time-out damps), never an old pose."""
    from honeybadger_gym import constants as C
    from honeybadger_gym.real.ros2 import ROS2Transport
    from honeybadger_gym.real.transport import JointReading

    transport = ROS2Transport(domain_id=dds_domain)
    sent = []
    transport.send_positions = sent.append
    with pytest.warns(RuntimeWarning, match="sends nothing|and nothing when it has no fresh"):
        transport.send_damping()
    assert sent == []  # no reading yet: not the nominal pose
    now = time.monotonic()
    pose = C.NOMINAL_JOINT_POS + 0.1
    transport.joints.put(JointReading(now, now, pose, np.zeros(12), np.zeros(12)))
    transport.send_damping()
    np.testing.assert_array_equal(sent[-1], pose)
    faulty = pose.copy()
    faulty[3] = np.nan
    transport.joints.put(JointReading(time.monotonic(), now, faulty, np.zeros(12), np.zeros(12)))
    transport.send_damping()
    assert len(sent) == 1  # a NaN angle: nothing, rather than a stiff target at its old angle
    transport.close()
