"""The small interface between the real-robot env and the robot's ROS 2 graph.

The env never touches DDS or rclpy: it drains the readings a :class:`Transport` collected since
the last tick and hands it commands. Two backends implement it: ``"dds"``
(:class:`honeybadger_gym.real.dds.DDSTransport`, Eclipse Cyclone DDS speaking ROS 2's wire
protocol, no ROS install needed) and ``"ros2"`` (:class:`honeybadger_gym.real.ros2.ROS2Transport`,
rclpy). Readings arrive on the backend's own threads; everything here is thread-safe.

Joints are matched by name: a ``/joint_states`` message may list them in any order, and is put
into the canonical order of :data:`honeybadger_gym.constants.JOINT_NAMES` before it is stored.
Commands always go out in canonical order.
"""

from __future__ import annotations

import abc
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from honeybadger_gym import constants as C


@dataclass(frozen=True)
class JointReading:
    """One ``/joint_states`` message, in canonical joint order.

    :param received: when it arrived (``time.monotonic()``, s).
    :param stamp: its header stamp (s, the robot's clock).
    :param position: joint angles (rad).
    :param velocity: joint velocities (rad/s).
    :param effort: joint torques (N m); zero when the robot sends none.
    :param has_effort: whether the robot sent its torques (the velocity estimator then tells the standing feet by
        them; without, by the feet's heights; the energy penalty and the torque trigger read zero).
    """

    received: float
    stamp: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    has_effort: bool = True


@dataclass(frozen=True)
class ImuReading:
    """One ``/imu`` message.

    :param received: when it arrived (``time.monotonic()``, s).
    :param stamp: its header stamp (s, the robot's clock).
    :param orientation: the AHRS orientation in the world, (w, x, y, z).
    :param angular_velocity: the gyro, body frame (rad/s).
    :param linear_acceleration: the accelerometer's specific force, body frame (m/s^2; +9.81 z at rest).
    """

    received: float
    stamp: float
    orientation: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray


@dataclass(frozen=True)
class TruthReading:
    """The twin's ground truth (its debug topic); the real robot has none.

    :param received: when it arrived (``time.monotonic()``, s).
    :param stamp: its header stamp (s).
    :param position: trunk position in the world (m).
    :param orientation: trunk orientation in the world, (w, x, y, z).
    :param linear_velocity: trunk velocity, body frame (m/s).
    :param angular_velocity: trunk angular velocity, body frame (rad/s).
    """

    received: float
    stamp: float
    position: np.ndarray
    orientation: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray


@dataclass(frozen=True)
class VelocityCommandReading:
    """One ``geometry_msgs/Twist`` on the velocity-command topic (``/cmd_vel``: a joystick, a keyboard teleop, a
    planner).

    :param received: when it arrived (``time.monotonic()``, s).
    :param linear: the commanded linear velocity, body frame (m/s).
    :param angular: the commanded angular velocity, body frame (rad/s).
    """

    received: float
    linear: np.ndarray
    angular: np.ndarray


def canonical_order(names: Sequence[str]) -> np.ndarray:
    """Where each canonical joint lies in a message's name list.

    :param names: the message's joint names.
    :return: indices ``idx`` such that ``values[idx]`` is in canonical order.
    :raises ValueError: naming the joints that are missing (extra joints are ignored), or those of ours that are
        listed more than once (which of two readings of a joint is the true one cannot be told).
    """
    where: dict[str, int] = {}
    repeated = []
    for i, name in enumerate(names):
        if name in where and name in C.JOINT_NAMES and name not in repeated:
            repeated.append(name)
        where.setdefault(name, i)
    if repeated:
        raise ValueError(f"joint_states lists joint(s) {repeated} more than once; it has {list(names)}")
    missing = [name for name in C.JOINT_NAMES if name not in where]
    if missing:
        raise ValueError(f"joint_states lacks joint(s) {missing}; it has {list(names)}")
    return np.array([where[name] for name in C.JOINT_NAMES])


class ReadingQueue:
    """Readings of one stream since the last drain, plus the newest one (thread-safe).

    :param maxlen: the most readings kept between two drains (older ones are dropped and counted).
    """

    def __init__(self, maxlen: int = 256) -> None:
        self._lock = threading.Lock()
        self._items: deque = deque(maxlen=maxlen)
        self._latest = None
        self.count = 0
        self.dropped = 0

    def put(self, reading: object) -> None:
        """Store a reading (called on the backend's thread)."""
        with self._lock:
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(reading)
            self._latest = reading
            self.count += 1

    def drain(self) -> list:
        """:return: the readings since the last drain, oldest first."""
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items

    def latest(self) -> object | None:
        """:return: the newest reading ever stored, or None."""
        with self._lock:
            return self._latest


class Transport(abc.ABC):
    """What the real env needs from the robot's ROS 2 graph.

    Subclasses subscribe to the sensor topics and fill :attr:`joints`, :attr:`imu`, :attr:`truth` and
    :attr:`velocity_commands`; an error found on a receive thread (a ``/joint_states`` without our joints, say)
    is stored in :attr:`error` and raised by :meth:`check`.
    """

    def __init__(self) -> None:
        self.joints = ReadingQueue()
        self.imu = ReadingQueue()
        self.truth = ReadingQueue()
        #: ``geometry_msgs/Twist`` commands on the velocity-command topic (``/cmd_vel``), for running a policy
        self.velocity_commands = ReadingQueue(maxlen=8)
        self.error: str | None = None
        self.sent = 0
        self._damping_position = C.NOMINAL_JOINT_POS.copy()

    # ------------------------------------------------------------------ lifecycle
    @abc.abstractmethod
    def close(self) -> None:
        """Leave the ROS 2 graph (idempotent)."""

    def check(self) -> None:
        """Raise the error a receive thread met, once: the error is cleared as it is raised, so that a robot that
        sends good messages again can be used again (a message that keeps being bad raises again).

        :raises RuntimeError: if a receive thread met an error since the last check (the message says which).
        """
        error, self.error = self.error, None
        if error is not None:
            raise RuntimeError(f"transport error: {error}")

    def wait_for_state(self, timeout: float) -> bool:
        """Wait until both sensor streams have delivered at least one reading.

        :param timeout: how long to wait (s).
        :return: whether both did.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.check()
            if self.joints.latest() is not None and self.imu.latest() is not None:
                return True
            time.sleep(0.005)
        return False

    def diagnose(self, streams: Sequence[str] = ("joint_states", "imu")) -> str | None:
        """Why sensor streams may deliver nothing, as far as the transport can tell (which middleware the robot's
        side runs, a publication that did not match and why); the env adds it to its "no fresh readings" error.

        :param streams: the silent streams (``"joint_states"``, ``"imu"``).
        :return: the diagnosis, or None (this base class knows nothing of the graph).
        """
        return None

    # ------------------------------------------------------------------ commands
    @abc.abstractmethod
    def send_positions(self, targets: np.ndarray) -> None:
        """Publish 12 position targets, canonical order, on the position-command topic.

        :param targets: joint targets (rad); the caller has checked they are finite and in range.
        """

    @abc.abstractmethod
    def send_joint_command(self, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray,
                           kp: np.ndarray, kd: np.ndarray) -> None:
        """Publish a per-joint PD command (honeybadger_msgs/msg/JointCommand), canonical order.

        :param position: position targets (rad).
        :param velocity: velocity targets (rad/s).
        :param effort: feed-forward torques (N m).
        :param kp: stiffness per joint (N m / rad).
        :param kd: damping per joint (N m s / rad).
        """

    def send_damping(self, kd: float = C.DAMPING_KD) -> None:
        """Send the safe damping mode: kp = 0, the given kd, no feed-forward (on the joint-command topic).

        The position field carries the measured joint angles (with kp = 0 the drives do not act on it). A joint whose
        newest reading is not finite keeps its last finite angle (the nominal pose before any), so a NaN never goes
        out, even while the robot sends NaN.

        :param kd: the damping gain (N m s / rad): finite and positive.
        :raises ValueError: for a kd that is not a finite positive number (nothing is sent).
        """
        if not (isinstance(kd, (int, float)) and np.isfinite(kd) and kd > 0):
            raise ValueError(f"refusing to send damping with kd {kd!r}: it must be a finite positive number")
        zeros = np.zeros(C.NUM_JOINTS)
        self.send_joint_command(self.damping_position(), zeros, zeros, zeros, np.full(C.NUM_JOINTS, float(kd)))

    def damping_position(self) -> np.ndarray:
        """The angles damping is sent with: the newest measured ones, a joint whose newest reading is not finite
        keeping its last finite angle (the nominal pose before any reading).

        :return: 12 finite angles (rad), canonical order.
        """
        latest = self.joints.latest()
        if latest is not None:
            measured = np.asarray(latest.position, dtype=float)
            self._damping_position = np.where(np.isfinite(measured), measured, self._damping_position)
        return self._damping_position.copy()

    @property
    def supports_joint_command(self) -> bool:
        """Whether :meth:`send_joint_command` can send (``command_mode="pd"`` needs it)."""
        return True

    @abc.abstractmethod
    def request_reset(self, pose: str = "crouch") -> None:
        """Ask the twin to put the robot back on the ground (a real robot has no one listening).

        :param pose: ``"crouch"`` (upright, legs folded, as an operator sets it down) or ``"stand"``.
        """
