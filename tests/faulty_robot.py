"""A stand-in robot that misbehaves on request: every fault a real robot (or its network) can send, as a test fixture.

:class:`FaultyRobot` is a :class:`~honeybadger_gym.real.transport.Transport` that follows position commands exactly
(a ``test_real_env.FakeRobot``) and publishes ``sensor_msgs/JointState`` and ``sensor_msgs/Imu``-shaped
messages at ``rate`` Hz, decoded on its own thread by the transports' own decoders
(:mod:`honeybadger_gym.real.readings`), so a malformed message meets the same code it meets over DDS or rclpy. Faults
are scheduled on it while an env or a session runs:

- :meth:`joints_nan` / :meth:`zero_quaternion` / :meth:`scale_quaternion`: bad values for a while;
- :meth:`send_bad_joint_states`: the next messages list a joint twice, lack one, or have fields of the wrong length;
- :attr:`rate` (settable): publish slower (``robot.rate = 20.0``);
- ``publishing`` (an Event): clear it and the robot goes silent.
"""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
from test_real_env import FakeRobot

from honeybadger_gym import constants as C
from honeybadger_gym.real.readings import JointStateDecoder, imu_reading

#: The malformed JointState messages :meth:`FaultyRobot.send_bad_joint_states` can send.
BAD_JOINT_STATES = ("duplicate_name", "missing_joint", "short_position")


def _stamp(t: float) -> SimpleNamespace:
    return SimpleNamespace(sec=int(t), nanosec=int((t % 1.0) * 1e9))


def _vector(v: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(x=float(v[0]), y=float(v[1]), z=float(v[2]))


class FaultyRobot(FakeRobot):
    """A robot that is wherever its last position command put it, read at ``rate`` Hz (settable while it runs), with
    faults on request; its messages go through the transports' decoders (``test_real_env.FakeRobot`` puts readings in
    directly).

    :param rate: the sensor streams' rate (Hz)
    """

    def __init__(self, rate: float = C.SENSOR_RATE) -> None:
        self.rate = float(rate)
        self.published = 0
        self._lock = threading.Lock()
        self._faults: dict[str, tuple[float, object]] = {}  # fault -> (until, value)
        self._bad_messages: list[str] = []
        self._decode_joints = JointStateDecoder()
        super().__init__(rate)  # starts the publishing thread (this class's _run)

    # ------------------------------------------------------------------ faults
    def _schedule(self, fault: str, duration: float, value: object = None) -> None:
        with self._lock:
            self._faults[fault] = (time.monotonic() + duration, value)

    def _active(self, fault: str, now: float) -> tuple[bool, object]:
        with self._lock:
            until, value = self._faults.get(fault, (0.0, None))
        return now < until, value

    def joints_nan(self, duration: float) -> None:
        """Every joint position reads NaN for ``duration`` s (a drive's encoder fault)."""
        self._schedule("joints_nan", duration)

    def zero_quaternion(self, duration: float) -> None:
        """The IMU's orientation reads (0, 0, 0, 0) for ``duration`` s (an AHRS that has not converged)."""
        self._schedule("quaternion_scale", duration, 0.0)

    def scale_quaternion(self, factor: float, duration: float) -> None:
        """The IMU's orientation is sent ``factor`` times too long for ``duration`` s (a driver's scaling bug)."""
        self._schedule("quaternion_scale", duration, float(factor))

    def send_bad_joint_states(self, kind: str, count: int = 1) -> None:
        """The next ``count`` JointState messages are malformed.

        :param kind: one of :data:`BAD_JOINT_STATES`
        :param count: how many
        """
        if kind not in BAD_JOINT_STATES:
            raise ValueError(f"unknown bad JointState {kind!r}; choose one of {BAD_JOINT_STATES}")
        with self._lock:
            self._bad_messages.extend([kind] * count)

    # ------------------------------------------------------------------ publishing
    def _joint_state(self, now: float) -> SimpleNamespace:
        names, position = list(C.JOINT_NAMES), self.q.copy()
        if self._active("joints_nan", now)[0]:
            position[:] = np.nan
        velocity, effort = np.zeros(C.NUM_JOINTS), np.zeros(C.NUM_JOINTS)
        with self._lock:
            bad = self._bad_messages.pop(0) if self._bad_messages else None
        if bad == "duplicate_name":
            names[5] = names[4]
        elif bad == "missing_joint":
            names, position, velocity, effort = names[1:], position[1:], velocity[1:], effort[1:]
        elif bad == "short_position":
            position = position[:-1]
        return SimpleNamespace(header=SimpleNamespace(stamp=_stamp(now)), name=names, position=list(position),
                               velocity=list(velocity), effort=list(effort))

    def _imu(self, now: float) -> SimpleNamespace:
        scaled, factor = self._active("quaternion_scale", now)
        w, x, y, z = self.quat * (factor if scaled else 1.0)
        return SimpleNamespace(header=SimpleNamespace(stamp=_stamp(now)),
                               orientation=SimpleNamespace(x=x, y=y, z=z, w=w),
                               angular_velocity=_vector(self.gyro), linear_acceleration=_vector(self.acc))

    def _receive(self, decode: object, queue: object, msg: object, now: float) -> None:
        """What a transport's receive thread does with a message: decode it, or keep the first error."""
        try:
            queue.put(decode(msg, now))  # type: ignore[operator, attr-defined]
        except ValueError as error:
            if self.error is None:
                self.error = str(error)

    def _run(self, period: float) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            deadline += 1.0 / self.rate
            time.sleep(max(0.0, deadline - time.monotonic()))
            now = time.monotonic()
            if now - deadline > 0.5:  # re-anchor after a stall (or a rate change), as the twin does
                deadline = now
            if not self.publishing.is_set():
                continue
            self._receive(self._decode_joints, self.joints, self._joint_state(now), now)
            self._receive(imu_reading, self.imu, self._imu(now), now)
            self.published += 1

    def request_reset(self, pose: str = "crouch") -> None:
        self.commands.append(("reset", pose))

    # ------------------------------------------------------------------ what was sent
    def damping_commands(self) -> list[dict]:
        """Every damping command sent so far."""
        return [payload for kind, payload in self.commands if kind == "pd" and not payload["kp"].any()]
