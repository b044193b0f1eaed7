"""ROS 2 messages as Cyclone DDS types, with the names and layouts ROS 2 puts on the wire.

ROS 2 over Cyclone DDS (``rmw_cyclonedds``) maps a message ``pkg/msg/Name`` to the DDS type
``pkg::msg::dds_::Name_`` and a topic ``/a/b`` to the DDS topic ``rt/a/b``; it serialises with plain
CDR (XCDR1) and final extensibility, which is what :class:`cyclonedds.idl.IdlStruct` does by
default. Each struct below lists its fields in the order of the ``.msg`` definition, as the wire
format requires (ROS 2 Humble and later; the layouts have not changed since Foxy). Only the
messages the real robot, its transports and the twin use are here.

``honeybadger_msgs/msg/JointCommand`` is the project's own message; its ROS 2 definition ships in
``honeybadger_gym/real/msg/JointCommand.msg`` (see the README there for the robot side).
"""

# No ``from __future__ import annotations``: cyclonedds reads these field types at class creation.

import struct
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cyclonedds._clayer import ddspy_write
from cyclonedds.core import DDSException
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

NANOSECONDS: int = 1_000_000_000


def _zeros(n: int) -> "callable":
    """A default factory for a fixed array of n float64 zeros."""
    return lambda: [0.0] * n


# ------------------------------------------------------------------------------- builtin_interfaces
@dataclass
class Time(IdlStruct, typename="builtin_interfaces.msg.dds_.Time_"):
    """builtin_interfaces/msg/Time.

    :param sec: whole seconds since the epoch of the clock.
    :param nanosec: nanoseconds on top of ``sec`` (0 .. 999,999,999).
    """

    sec: t.int32 = 0
    nanosec: t.uint32 = 0


def time_from_seconds(seconds: float) -> Time:
    """:param seconds: a time in seconds (e.g. ``time.time()``).
    :return: the same time as a ROS 2 Time.
    """
    nanoseconds = int(round(seconds * NANOSECONDS))
    return Time(sec=nanoseconds // NANOSECONDS, nanosec=nanoseconds % NANOSECONDS)


def time_now() -> Time:
    """:return: the system clock now (what a ROS 2 node without sim time stamps with)."""
    nanoseconds = time.time_ns()
    return Time(sec=nanoseconds // NANOSECONDS, nanosec=nanoseconds % NANOSECONDS)


# ------------------------------------------------------------------------------- std_msgs
@dataclass
class Header(IdlStruct, typename="std_msgs.msg.dds_.Header_"):
    """std_msgs/msg/Header.

    :param stamp: when the data was measured.
    :param frame_id: the frame the data is expressed in.
    """

    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs.msg.dds_.String_"):
    """std_msgs/msg/String.

    :param data: the text.
    """

    data: str = ""


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs.msg.dds_.MultiArrayDimension_"):
    """std_msgs/msg/MultiArrayDimension.

    :param label: the dimension's name.
    :param size: its number of elements.
    :param stride: the stride of this dimension in the flat data.
    """

    label: str = ""
    size: t.uint32 = 0
    stride: t.uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs.msg.dds_.MultiArrayLayout_"):
    """std_msgs/msg/MultiArrayLayout.

    :param dim: the dimensions (empty: a flat array, as ros2_control's forward controllers take it).
    :param data_offset: padding elements at the front of the data.
    """

    dim: t.sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: t.uint32 = 0


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs.msg.dds_.Float64MultiArray_"):
    """std_msgs/msg/Float64MultiArray.

    :param layout: the array's layout.
    :param data: the values, flat.
    """

    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: t.sequence[t.float64] = field(default_factory=list)


# ------------------------------------------------------------------------------- geometry_msgs
@dataclass
class Vector3(IdlStruct, typename="geometry_msgs.msg.dds_.Vector3_"):
    """geometry_msgs/msg/Vector3."""

    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs.msg.dds_.Point_"):
    """geometry_msgs/msg/Point."""

    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs.msg.dds_.Quaternion_"):
    """geometry_msgs/msg/Quaternion: ROS's order is (x, y, z, w), ours is (w, x, y, z)."""

    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs.msg.dds_.Pose_"):
    """geometry_msgs/msg/Pose.

    :param position: position (m).
    :param orientation: orientation.
    """

    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs.msg.dds_.Twist_"):
    """geometry_msgs/msg/Twist.

    :param linear: linear velocity (m/s).
    :param angular: angular velocity (rad/s).
    """

    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs.msg.dds_.PoseWithCovariance_"):
    """geometry_msgs/msg/PoseWithCovariance.

    :param pose: the pose.
    :param covariance: row-major 6 x 6 covariance of (x, y, z, rot x, rot y, rot z).
    """

    pose: Pose = field(default_factory=Pose)
    covariance: t.array[t.float64, 36] = field(default_factory=_zeros(36))


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs.msg.dds_.TwistWithCovariance_"):
    """geometry_msgs/msg/TwistWithCovariance.

    :param twist: the twist.
    :param covariance: row-major 6 x 6 covariance.
    """

    twist: Twist = field(default_factory=Twist)
    covariance: t.array[t.float64, 36] = field(default_factory=_zeros(36))


# ------------------------------------------------------------------------------- sensor_msgs
@dataclass
class JointState(IdlStruct, typename="sensor_msgs.msg.dds_.JointState_"):
    """sensor_msgs/msg/JointState: joints matched by name, in any order.

    :param header: stamp of the measurement.
    :param name: joint names.
    :param position: joint angles (rad).
    :param velocity: joint velocities (rad/s).
    :param effort: joint torques (N m).
    """

    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class Imu(IdlStruct, typename="sensor_msgs.msg.dds_.Imu_"):
    """sensor_msgs/msg/Imu. A covariance whose first element is -1 means "not provided".

    :param header: stamp of the measurement.
    :param orientation: the AHRS orientation in the world, (x, y, z, w).
    :param orientation_covariance: row-major 3 x 3.
    :param angular_velocity: the gyro (rad/s).
    :param angular_velocity_covariance: row-major 3 x 3.
    :param linear_acceleration: the accelerometer's specific force (m/s^2).
    :param linear_acceleration_covariance: row-major 3 x 3.
    """

    header: Header = field(default_factory=Header)
    orientation: Quaternion = field(default_factory=Quaternion)
    orientation_covariance: t.array[t.float64, 9] = field(default_factory=_zeros(9))
    angular_velocity: Vector3 = field(default_factory=Vector3)
    angular_velocity_covariance: t.array[t.float64, 9] = field(default_factory=_zeros(9))
    linear_acceleration: Vector3 = field(default_factory=Vector3)
    linear_acceleration_covariance: t.array[t.float64, 9] = field(default_factory=_zeros(9))


# ------------------------------------------------------------------------------- nav_msgs
@dataclass
class Odometry(IdlStruct, typename="nav_msgs.msg.dds_.Odometry_"):
    """nav_msgs/msg/Odometry: the pose in ``header.frame_id``, the twist in ``child_frame_id``.

    :param header: stamp and the pose's frame.
    :param child_frame_id: the twist's frame (the body).
    :param pose: the pose.
    :param twist: the twist.
    """

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


# ------------------------------------------------------------------------------- honeybadger_msgs
@dataclass
class JointCommand(IdlStruct, typename="honeybadger_msgs.msg.dds_.JointCommand_"):
    """honeybadger_msgs/msg/JointCommand (``msg/JointCommand.msg``): a per-joint PD command.

    Each drive applies tau = clip(kp (position - q) + kd (velocity - dq) + effort, +-torque limit).
    All arrays are as long as ``name``; joints are matched by name.

    :param header: when the command was sent.
    :param name: joint names.
    :param position: position targets q* (rad).
    :param velocity: velocity targets dq* (rad/s).
    :param effort: feed-forward torques (N m).
    :param kp: stiffness per joint (N m / rad).
    :param kd: damping per joint (N m s / rad).
    """

    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)
    kp: t.sequence[t.float64] = field(default_factory=list)
    kd: t.sequence[t.float64] = field(default_factory=list)



# ------------------------------------------------------------------------------- fast encoding
class CdrWriter:
    """Plain little-endian CDR (XCDR1), byte for byte what :meth:`IdlStruct.serialize` writes for the
    messages above, at a fraction of the cost: the twin encodes its three 200 Hz messages with it.

    Measured in one run on the 2-core machine with a trainer beside (JointState + Imu + Odometry, one
    of each, built from numpy arrays): ``serialize()`` 750-770 us, this writer 77-127 us.

    """

    _HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, no options

    def __init__(self) -> None:
        self._parts: list[bytes] = [self._HEADER]
        self._size = 0  # offset after the encapsulation header: alignment counts from there

    def _align(self, n: int) -> None:
        pad = -self._size % n
        if pad:
            self._parts.append(b"\x00" * pad)
            self._size += pad

    def raw(self, data: bytes, alignment: int = 1) -> "CdrWriter":
        """Append bytes already encoded (they must need no more than ``alignment``)."""
        self._align(alignment)
        self._parts.append(data)
        self._size += len(data)
        return self

    def time(self, stamp: Time) -> "CdrWriter":
        """Append a builtin_interfaces/Time."""
        return self.raw(struct.pack("<iI", stamp.sec, stamp.nanosec), 4)

    def string(self, text: str) -> "CdrWriter":
        """Append a string (uint32 length with the NUL, the UTF-8 bytes, NUL)."""
        data = text.encode() + b"\x00"
        return self.raw(struct.pack("<I", len(data)) + data, 4)

    def strings(self, texts: list[str]) -> "CdrWriter":
        """Append a sequence of strings."""
        self.raw(struct.pack("<I", len(texts)), 4)
        for text in texts:
            self.string(text)
        return self

    def doubles(self, values: np.ndarray) -> "CdrWriter":
        """Append a fixed array of float64 (aligned to 8)."""
        return self.raw(np.ascontiguousarray(values, dtype="<f8").tobytes(), 8)

    def double_sequence(self, values: np.ndarray) -> "CdrWriter":
        """Append a sequence of float64 (uint32 length, then the values aligned to 8)."""
        self.raw(struct.pack("<I", len(values)), 4)
        return self.doubles(values) if len(values) else self

    def getvalue(self) -> bytes:
        """:return: the encoded message."""
        return b"".join(self._parts)


_ZEROS_9 = np.zeros(9)
_ZEROS_36 = np.zeros(36)


def encode_joint_state(stamp: Time, names: list[str], position: np.ndarray, velocity: np.ndarray,
                       effort: np.ndarray, frame_id: str = "") -> bytes:
    """:return: a sensor_msgs/JointState, CDR-encoded (as ``JointState(...).serialize()``)."""
    return (CdrWriter().time(stamp).string(frame_id).strings(names).double_sequence(position)
            .double_sequence(velocity).double_sequence(effort).getvalue())


def encode_imu(stamp: Time, frame_id: str, orientation_xyzw: np.ndarray, angular_velocity: np.ndarray,
               linear_acceleration: np.ndarray) -> bytes:
    """:return: a sensor_msgs/Imu with zero covariances, CDR-encoded (as ``Imu(...).serialize()``)."""
    return (CdrWriter().time(stamp).string(frame_id).doubles(orientation_xyzw).doubles(_ZEROS_9)
            .doubles(angular_velocity).doubles(_ZEROS_9).doubles(linear_acceleration).doubles(_ZEROS_9).getvalue())


def encode_odometry(stamp: Time, frame_id: str, child_frame_id: str, position: np.ndarray,
                    orientation_xyzw: np.ndarray, linear: np.ndarray, angular: np.ndarray) -> bytes:
    """:return: a nav_msgs/Odometry with zero covariances, CDR-encoded (as ``Odometry(...).serialize()``)."""
    return (CdrWriter().time(stamp).string(frame_id).string(child_frame_id).doubles(position)
            .doubles(orientation_xyzw).doubles(_ZEROS_36).doubles(linear).doubles(angular).doubles(_ZEROS_36)
            .getvalue())


def write_encoded(writer: Any, data: bytes) -> None:
    """Publish bytes from an ``encode_*`` function on a DataWriter of that type (what ``DataWriter.write``
    does after serialising: pad to 4 bytes, hand to the C layer).

    :param writer: a ``cyclonedds.pub.DataWriter``.
    :param data: the encoded message.
    """
    data += b"\x00" * (-len(data) % 4)
    code = ddspy_write(writer._ref, data)
    if code < 0:
        raise DDSException(code, f"while writing on {writer!r}")
