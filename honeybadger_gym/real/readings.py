"""ROS 2 messages to the transport's readings, for either binding.

Cyclone DDS types (:mod:`honeybadger_gym.real.messages`) and rclpy's generated messages have the
same field names, so both transports decode with this code: joints put in canonical order by name,
quaternions from ROS's (x, y, z, w) to our (w, x, y, z), stamps to seconds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from honeybadger_gym.real.transport import ImuReading, JointReading, TruthReading, canonical_order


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
        :raises ValueError: naming the missing joints, or a field whose length is not the names'.
        """
        names = tuple(msg.name)
        if names != self._names:
            self._order = canonical_order(names)
            self._names = names
        n = len(names)
        for field in ("position", "velocity", "effort"):
            size = len(getattr(msg, field))
            if size != n:
                raise ValueError(f"joint_states has {size} {field} values for {n} joint names")
        order = self._order
        return JointReading(received=received, stamp=stamp_seconds(msg.header.stamp),
                            position=np.asarray(msg.position, dtype=float)[order],
                            velocity=np.asarray(msg.velocity, dtype=float)[order],
                            effort=np.asarray(msg.effort, dtype=float)[order])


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
