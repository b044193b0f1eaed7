"""The digital twin as a subprocess, driven over DDS on the loopback interface (see conftest)."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from honeybadger_gym import constants as C
from honeybadger_gym.estimation import scripted_trot_action
from honeybadger_gym.locomotion import orientation
from honeybadger_gym.real import messages as M
from honeybadger_gym.real.dds import DDSTransport, delete_entities, latched_qos, ros_topic_name
from honeybadger_gym.twin import Twin, running_twin, start_twin_process, stop_twin, twin_stderr

pytestmark = pytest.mark.realtime  # wall-clock loops: a failure says how loaded the machine was

#: Standing under kp 60 / kd 3 (the PD sags a little below the home keyframe's 0.3139 m).
STANDING_HEIGHT = 0.30


class Client:
    """What the real env sees (a DDS transport) plus the twin's debug topics (mode, status)."""

    def __init__(self, domain_id):
        self.transport = DDSTransport(domain_id)
        self.participant = DomainParticipant(domain_id)
        qos = latched_qos()
        self._topics = [Topic(self.participant, ros_topic_name(name), M.String) for name in (C.TOPIC_MODE,
                                                                                              C.TOPIC_STATUS)]
        self._mode, self._status = (DataReader(self.participant, topic, qos) for topic in self._topics)
        self.modes = []  # (monotonic time received, mode)
        self.last_status = None

    def poll(self):
        for sample in self._mode.take(N=32):
            if sample.sample_info.valid_data:
                self.modes.append((time.monotonic(), sample.data))
        for sample in self._status.take(N=32):
            if sample.sample_info.valid_data:
                self.last_status = json.loads(sample.data)

    def mode(self):
        self.poll()
        return self.modes[-1][1] if self.modes else None

    def status(self, timeout=1.0):
        self.last_status = None
        deadline = time.monotonic() + timeout
        while self.last_status is None and time.monotonic() < deadline:
            self.poll()
            time.sleep(0.01)
        assert self.last_status is not None, "no status from the twin"
        return self.last_status

    def height(self):
        return self.transport.truth.latest().position[2]

    def tilt(self):
        roll, pitch, _ = orientation(self.transport.truth.latest().orientation)
        return max(abs(roll), abs(pitch))

    def hold(self, targets, seconds, rate=C.CONTROL_FREQUENCY, between=None):
        """Send position targets at the policy rate for a while (calling ``between`` after each)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.transport.send_positions(targets)
            self.last_sent = time.monotonic()
            if between is not None:
                between()
            time.sleep(1.0 / rate)
            self.transport.check()

    def wait(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.005)
        return predicate()

    def close(self):
        self.transport.close()
        delete_entities(self._mode, self._status, *self._topics, self.participant)


@pytest.fixture
def twin(dds_domain):
    """Start a twin (keywords of start_twin_process) and a client on its domain; both stopped after the test."""
    processes, clients = [], []

    def start(**kwargs):
        process = start_twin_process(dds_domain, **kwargs)
        processes.append(process)
        client = Client(dds_domain)
        clients.append(client)
        assert client.transport.wait_for_state(5.0), "no state from the twin"
        assert client.transport.wait_for_subscribers(5.0)
        assert client.wait(lambda: client.transport.truth.latest() is not None, 2.0)
        assert client.wait(lambda: client.mode() is not None, 2.0), "no mode from the twin"
        return process, client

    try:
        yield start
    finally:
        for process in processes:
            stop_twin(process)
        for client in clients:
            client.close()


def test_publishes_at_the_sensor_rate_and_stands_on_position_commands(twin):
    _, client = twin(joint_order="shuffled", noise="none")
    transport = client.transport
    client.hold(C.NOMINAL_JOINT_POS, 0.5)
    for queue in (transport.joints, transport.imu, transport.truth):
        queue.drain()
    client.hold(C.NOMINAL_JOINT_POS, 1.0)
    counts = [len(queue.drain()) for queue in (transport.joints, transport.imu, transport.truth)]
    assert min(counts) >= 190, counts
    client.hold(C.NOMINAL_JOINT_POS, 1.0)
    assert client.mode() == "position"
    assert client.height() == pytest.approx(STANDING_HEIGHT, abs=0.015)
    assert client.tilt() < math.radians(3)
    # the twin published its joints shuffled: matched by name they are the commanded pose
    joints = transport.joints.latest()
    np.testing.assert_allclose(joints.position, C.NOMINAL_JOINT_POS, atol=0.1)
    imu = transport.imu.latest()
    assert imu.orientation[0] > 0.99  # (w, x, y, z) of an upright trunk
    assert imu.linear_acceleration[2] == pytest.approx(9.81, abs=0.3)
    assert abs(joints.stamp - time.time()) < 1.0


def test_no_command_means_damping_within_the_timeout(twin):
    _, client = twin()
    assert client.mode() == "damping"  # a fresh twin waits for its first command
    client.hold(C.NOMINAL_JOINT_POS, 0.8)
    assert client.mode() == "position"
    standing = client.height()
    assert client.wait(lambda: client.mode() == "damping", 1.0)
    switched = client.modes[-1][0] - client.last_sent
    assert C.COMMAND_TIMEOUT - 0.02 < switched < 0.15, switched
    assert client.wait(lambda: client.height() < standing - 0.03, 1.5), "the robot does not sink in damping"
    assert client.status()["timeouts"] == 1


def test_bad_position_commands_are_ignored_and_counted(twin):
    _, client = twin()
    transport = client.transport
    client.hold(C.NOMINAL_JOINT_POS, 0.6)
    bad = C.NOMINAL_JOINT_POS.copy()
    bad[4] = np.nan
    sent_bad = 0

    def send_bad():
        nonlocal sent_bad
        time.sleep(0.01)  # the twin keeps the newest command only: let it see this one
        transport._position_writer.write(M.Float64MultiArray(data=(bad if sent_bad % 2 else bad[:11]).tolist()))
        sent_bad += 1

    client.hold(C.NOMINAL_JOINT_POS, 1.0, between=send_bad)
    status = client.status()
    assert 0.5 * sent_bad <= status["rejected_commands"] <= sent_bad
    assert status["mode"] == "position"
    assert client.height() == pytest.approx(STANDING_HEIGHT, abs=0.015)
    assert client.tilt() < math.radians(3)


def test_crouch_reset_then_stand_up_interpolation_stands(twin):
    _, client = twin(pose="stand")
    transport = client.transport
    client.hold(C.NOMINAL_JOINT_POS, 0.3)
    transport.request_reset("crouch")
    assert client.wait(lambda: client.height() < 0.1, 1.0), "no crouch"
    assert client.wait(lambda: client.mode() == "damping", 0.5)
    time.sleep(0.2)
    crouched = client.height()
    assert client.tilt() < math.radians(5)
    # the real env's stand-up: joint targets from the measured pose to the nominal one, kp / kd, by JointCommand
    start = transport.joints.latest().position
    zeros, began = np.zeros(C.NUM_JOINTS), time.monotonic()
    while (s := (time.monotonic() - began) / C.STAND_UP_DURATION) < 1.0 + 0.5 / C.STAND_UP_DURATION:
        target = start + (C.NOMINAL_JOINT_POS - start) * min(s, 1.0)
        transport.send_joint_command(target, zeros, zeros, np.full(12, C.KP), np.full(12, C.KD))
        time.sleep(1.0 / C.CONTROL_FREQUENCY)
    assert client.mode() == "joint_command"
    assert crouched < 0.08
    assert client.height() == pytest.approx(STANDING_HEIGHT, abs=0.015)
    assert client.tilt() < math.radians(3)
    assert client.status()["resets"] == 1


def test_stand_reset_from_crouch(twin):
    _, client = twin(pose="crouch")
    assert client.height() < 0.08
    client.transport.request_reset("stand")
    assert client.wait(lambda: client.height() > 0.3, 1.0)
    assert client.height() == pytest.approx(C.HOME_TRUNK_HEIGHT, abs=0.01)  # at the keyframe, not yet sunk
    assert client.mode() == "damping"
    client.hold(C.NOMINAL_JOINT_POS, 0.8)
    assert client.height() == pytest.approx(STANDING_HEIGHT, abs=0.015)


def test_sigterm_exits_quickly_with_a_summary(twin):
    process, client = twin()
    client.hold(C.NOMINAL_JOINT_POS, 0.6)
    asked = time.monotonic()
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=1.0) == 0
    assert time.monotonic() - asked < 0.5
    summary = json.loads(twin_stderr(process).strip().splitlines()[-1])
    assert summary["sensor_rate_hz"] > 170  # over a short run, from its start (the rate test counts messages)
    assert 0 < summary["cpu_fraction"] < 0.6
    print("twin summary:", summary)


def test_start_twin_process_reports_the_twins_error(dds_domain):
    with pytest.raises(RuntimeError, match="sensor_rate must divide"):
        start_twin_process(dds_domain, extra_args=["--sensor-rate", "300"], timeout=20.0)


def test_twin_keywords():
    for kwargs, match in (({"noise": "loud"}, "noise"), ({"pose": "sit"}, "pose"), ({"joint_order": "abc"}, "order"),
                          ({"sensor_rate": 300.0}, "sensor_rate"), ({"topics": {"odom": "/x"}}, "topic key")):
        with pytest.raises(ValueError, match=match):
            Twin(0, **kwargs)


def test_real_env_over_dds_against_the_twin(dds_domain):
    """The real env, unchanged, over the DDS transport: the auto operator's crouch, the stand-up, 40 Hz steps."""
    import gymnasium as gym

    with running_twin(dds_domain, pose="crouch"):
        env = gym.make("HoneyBadger-Real-TrackX-JTP-v0", transport_kwargs={"domain_id": dds_domain}, operator="auto")
        try:
            _, info = env.reset(seed=0)
            assert info["operator_intervention"] and info["stand_up_attempts"] == 1
            truth = env.unwrapped.transport.truth
            assert truth.latest().position[2] == pytest.approx(STANDING_HEIGHT, abs=0.015)
            for _ in range(40):
                _, _, terminated, _, info = env.step(np.zeros(C.NUM_JOINTS))
                assert not terminated, info
            assert truth.latest().position[2] == pytest.approx(STANDING_HEIGHT, abs=0.015)
        finally:
            env.close()


# ---- the real env over DDS against the twin: the integration figures
def make_real(domain: int, env_id: str = "HoneyBadger-Real-TrackX-CPG-v0", **kwargs: object) -> gym.Env:
    return gym.make(env_id, transport_kwargs={"domain_id": domain}, operator="auto", **kwargs)


def test_200_steps_at_40_hz_and_the_estimate_tracks_the_twins_truth(dds_domain):
    """An open-loop trot for 200 steps: the tick period, the estimate against the truth, no fall."""
    with running_twin(dds_domain, pose="stand", noise="robot"):
        env = make_real(dds_domain)
        try:
            _, info = env.reset(seed=0)
            assert info["operator_intervention"]
            core = env.unwrapped.core
            periods, estimate, truth = [], [], []
            for _ in range(200):
                _, _, terminated, _, info = env.step(scripted_trot_action(core.controller.cpg.leg_phases))
                assert not terminated, info
                periods.append(info["timing"]["period"])
                estimate.append(info["velocity"])
                truth.append(info["true_velocity"])
            assert abs(np.mean(periods) - 0.025) < 1e-3, np.mean(periods)
            assert info["timing"]["overruns"] <= 10, info["timing"]  # reported: at most 5 % here, on a shared machine
            estimate, truth = np.array(estimate)[40:], np.array(truth)[40:]  # after the first second of walking
            assert np.mean(truth[:, 0]) > 0.05  # it does walk forward
            rms = np.sqrt(np.mean((estimate[:, :2] - truth[:, :2]) ** 2, axis=0))
            assert rms[0] < 0.15 and rms[1] < 0.15, rms
        finally:
            env.close()


def test_killing_the_twin_mid_episode_is_a_clear_error_within_half_a_second(dds_domain):
    with running_twin(dds_domain, pose="stand") as process:
        env = make_real(dds_domain, "HoneyBadger-Real-TrackX-JTP-v0", state_timeout=0.5)
        try:
            env.reset(seed=0)
            for _ in range(10):
                env.step(np.zeros(C.NUM_JOINTS))
            os.kill(process.pid, signal.SIGKILL)
            killed = time.monotonic()
            for _ in range(40):  # 1 s at most: never a hang
                _, _, terminated, _, info = env.step(np.zeros(C.NUM_JOINTS))
                if terminated:
                    break
            noticed = time.monotonic() - killed
            assert terminated and info["safety_trigger"].startswith("stale_state:"), info
            assert noticed < 0.5, noticed
            assert env.unwrapped.damped
            start = time.monotonic()
            with pytest.raises(RuntimeError, match="no fresh"):
                env.reset()
            assert time.monotonic() - start < 1.5
        finally:
            env.close()


@pytest.mark.parametrize("command_mode, mode", [("position", "position"), ("pd", "joint_command")])
def test_a_nan_action_never_reaches_the_twin(dds_domain, command_mode, mode):
    """A NaN or an infinite action sends nothing of itself: the twin gets damping (not its last target held), the
    episode ends, and the next reset stands the robot up again."""
    with running_twin(dds_domain, pose="stand") as _:
        client = Client(dds_domain)
        env = make_real(dds_domain, "HoneyBadger-Real-TrackX-JTP-v0", command_mode=command_mode,
                        stand_up_duration=0.5, settle_duration=0.1)
        try:
            for bad in (np.nan, np.inf):
                env.reset(seed=0)
                for _ in range(10):
                    _, _, terminated, _, info = env.step(np.zeros(C.NUM_JOINTS))
                    assert not terminated, info
                assert client.status()["mode"] == mode
                action = np.zeros(C.NUM_JOINTS)
                action[3] = bad
                with pytest.raises(ValueError, match="NaN or infinite"):
                    env.step(action)
                deadline = time.monotonic() + 0.5
                while client.mode() != "joint_command" and time.monotonic() < deadline:
                    time.sleep(0.01)
                assert client.mode() == "joint_command"  # the damping command (kp 0), not the last target held
            env.reset(seed=1)
            for _ in range(20):
                env.step(np.zeros(C.NUM_JOINTS))
            status = client.status()
            assert status["rejected_commands"] == 0, status  # nothing non-finite ever reached it
            assert status["mode"] == mode
            assert client.height() == pytest.approx(STANDING_HEIGHT, abs=0.015)
        finally:
            env.close()
            client.close()


#: Freezes a test process and the twin for a while, then lets them go on: the test process first, the twin a
#: little later (a shared machine's hypervisor stalling both, as `steal` time in /proc/stat shows it does here).
STALL_SCRIPT = """
import os, signal, sys, time
test_pid, twin_pid, times = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[5])
first, stall = float(sys.argv[3]), float(sys.argv[4])
time.sleep(first)
for _ in range(times):
    os.kill(twin_pid, signal.SIGSTOP)
    try:
        os.kill(test_pid, signal.SIGSTOP)
        time.sleep(stall)
    finally:  # whatever happens, neither stays frozen
        os.kill(test_pid, signal.SIGCONT)
        time.sleep(0.004)
        os.kill(twin_pid, signal.SIGCONT)
    time.sleep(0.5)
print("done", flush=True)
"""


def test_a_stall_of_the_whole_machine_is_not_a_lost_link(dds_domain):
    """Both processes frozen for 150 ms, the env's thawed first: when it looks, the newest reading is 150 ms old,
    but the twin publishes again within a few ms. A stale state is silence that lasts: the env gives the streams
    ``STALE_STATE_GRACE`` to speak before it calls the link lost (the killed twin above is still caught)."""
    with running_twin(dds_domain, pose="stand") as twin:
        env = make_real(dds_domain, "HoneyBadger-Real-TrackX-JTP-v0")
        try:
            env.reset(seed=0)
            stall = subprocess.Popen([sys.executable, "-c", STALL_SCRIPT, str(os.getpid()), str(twin.pid), "0.3",
                                      "0.15", "3"], stdout=subprocess.PIPE, text=True)
            longest = 0.0
            try:
                for i in range(100):  # 2.5 s: the three stalls start at 0.3 s, 0.95 s and 1.6 s
                    before = time.monotonic()
                    _, _, terminated, _, info = env.step(np.zeros(C.NUM_JOINTS))
                    longest = max(longest, time.monotonic() - before)
                    assert not terminated, (i, info)
            finally:
                out, _ = stall.communicate(timeout=10)
            assert out.strip() == "done"
            assert longest > C.STALE_STATE_TIMEOUT + 0.02, longest  # a step did span a stall
        finally:
            env.close()
