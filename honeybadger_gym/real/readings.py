"""ROS 2 messages to the transport's readings, for either binding, and the checks a reading passes before use.

Cyclone DDS types (:mod:`honeybadger_gym.real.messages`) and rclpy's generated messages have the
same field names, so both transports decode with this code: joints put in canonical order by name,
quaternions from ROS's (x, y, z, w) to our (w, x, y, z), stamps to seconds.

The real env checks what it reads whatever the transport (a user's own :class:`~honeybadger_gym.real.transport.
Transport` included): a quaternion's norm (:func:`unit_quaternion`) and each stream's rate (:class:`StreamRate`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.real.transport import (
    ImuReading,
    JointReading,
    TruthReading,
    VelocityCommandReading,
    canonical_order,
)


def stamp_seconds(stamp: Any) -> float:
    """:param stamp: a builtin_interfaces/Time (``sec``, ``nanosec``).
    :return: it in seconds.
    """
    return stamp.sec + stamp.nanosec * 1e-9


def quaternion_wxyz(q: Any) -> np.ndarray:
    """:param q: a geometry_msgs/Quaternion, ROS's (x, y, z, w).
    :return: ours, (w, x, y, z).
    """
    return np.array([q.w, q.x, q.y, q.z])


def vector(v: Any) -> np.ndarray:
    """:param v: a geometry_msgs/Vector3 or Point.
    :return: (x, y, z).
    """
    return np.array([v.x, v.y, v.z])


class JointStateDecoder:
    """sensor_msgs/JointState to :class:`JointReading`, in canonical order; remembers the last name order."""

    def __init__(self) -> None:
        self._names: tuple[str, ...] | None = None
        self._order: np.ndarray | None = None

    def __call__(self, msg: Any, received: float) -> JointReading:
        """:param msg: the JointState.
        :param received: when it arrived (``time.monotonic()``, s).
        :return: the reading.
        :raises ValueError: naming the missing joints, or a field whose length is not the names' (but an empty
            ``effort``: a robot that does not measure its torques; the reading's efforts are then zero, with
            ``has_effort`` False).
        """
        names = tuple(msg.name)
        if names != self._names:
            self._order = canonical_order(names)
            self._names = names
        n = len(names)
        for field in ("position", "velocity", "effort"):
            size = len(getattr(msg, field))
            if size != n and not (field == "effort" and size == 0):  # ROS: a robot without torque sensing sends none
                raise ValueError(f"joint_states has {size} {field} values for {n} joint names")
        order = self._order
        has_effort = len(msg.effort) > 0
        return JointReading(received=received, stamp=stamp_seconds(msg.header.stamp),
                            position=np.asarray(msg.position, dtype=float)[order],
                            velocity=np.asarray(msg.velocity, dtype=float)[order],
                            effort=np.asarray(msg.effort, dtype=float)[order] if has_effort else np.zeros(len(order)),
                            has_effort=has_effort)


def imu_reading(msg: Any, received: float) -> ImuReading:
    """:param msg: a sensor_msgs/Imu.
    :param received: when it arrived (``time.monotonic()``, s).
    :return: the reading.
    """
    return ImuReading(received=received, stamp=stamp_seconds(msg.header.stamp),
                      orientation=quaternion_wxyz(msg.orientation), angular_velocity=vector(msg.angular_velocity),
                      linear_acceleration=vector(msg.linear_acceleration))


def truth_reading(msg: Any, received: float) -> TruthReading:
    """:param msg: a nav_msgs/Odometry (pose in the world, twist in the body frame).
    :param received: when it arrived (``time.monotonic()``, s).
    :return: the reading.
    """
    return TruthReading(received=received, stamp=stamp_seconds(msg.header.stamp),
                        position=vector(msg.pose.pose.position),
                        orientation=quaternion_wxyz(msg.pose.pose.orientation),
                        linear_velocity=vector(msg.twist.twist.linear),
                        angular_velocity=vector(msg.twist.twist.angular))


def velocity_command_reading(msg: Any, received: float) -> VelocityCommandReading:
    """:param msg: a geometry_msgs/Twist.
    :param received: when it arrived (``time.monotonic()``, s).
    :return: the reading.
    """
    return VelocityCommandReading(received=received, linear=vector(msg.linear), angular=vector(msg.angular))


def unit_quaternion(quat: np.ndarray, tolerance: float = C.QUATERNION_NORM_TOLERANCE) -> np.ndarray | None:
    """An orientation reading, checked: renormalised if its norm is within ``tolerance`` of 1, else refused.

    A quaternion that is not of unit norm does not describe a rotation: read as one it gives wrong angles (a robot
    rolled 45 deg whose AHRS sends a norm-0.5 quaternion reads as rolled 10.8 deg), and a zero one gives NaN.

    :param quat: the reading (w, x, y, z).
    :param tolerance: the largest accepted | norm - 1 |.
    :return: the unit quaternion, or None for a refused one (not finite, or its norm off 1 by more than ``tolerance``).
    """
    w, x, y, z = (float(v) for v in quat)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not abs(norm - 1.0) <= tolerance:  # also refuses NaN
        return None
    return np.array([w, x, y, z]) / norm


class StreamRate:
    """The rate of a sensor stream: its readings per second over the last ``window`` seconds.

    :param window: the window (s).
    """

    def __init__(self, window: float = C.SENSOR_RATE_WINDOW) -> None:
        self.window = float(window)
        self._times: deque[float] = deque()
        self._first: float | None = None

    def add(self, received: Iterable[float]) -> None:
        """:param received: when each new reading arrived (``time.monotonic()``, s), oldest first."""
        for t in received:
            if self._first is None:
                self._first = t
            self._times.append(t)

    def rate(self, now: float) -> float | None:
        """:param now: the time now (``time.monotonic()``, s).
        :return: readings per second over the last ``window``, or None while the stream has been watched for less.
        """
        times, start = self._times, now - self.window
        while times and times[0] <= start:
            times.popleft()
        if self._first is None or now - self._first < self.window:
            return None
        return len(times) / self.window
