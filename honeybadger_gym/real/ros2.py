"""The ``"ros2"`` transport: rclpy, ROS 2's own client library, on whatever middleware ROS 2 runs (Fast DDS by default).

It mirrors :class:`honeybadger_gym.real.dds.DDSTransport` (same topics, same QoS, same decoding in
:mod:`honeybadger_gym.real.readings`) through a ROS 2 node spun on its own thread. rclpy comes from a sourced ROS 2
install, or from the package index: ``pip install "sb3-crossq-loco[ros2]"`` installs ROS 2's client wheels
(``ros-rclpy``, the standard messages and ``ros-rmw-fastrtps-cpp``; no ROS install needed).

Only standard messages are needed in position mode: ``sensor_msgs/JointState`` and ``sensor_msgs/Imu`` in,
``std_msgs/Float64MultiArray`` out, ``nav_msgs/Odometry`` for the twin's truth when nav_msgs is there. The
project's own ``honeybadger_msgs/JointCommand`` (built from ``honeybadger_gym/real/msg``, see the README there) is
needed for ``command_mode="pd"`` and for true damping. Without it, damping is sent as position targets that follow
the measured angles (each one the newest measured pose, refreshed with every damping command, 20 Hz while the env
waits): the drives then resist motion through their own PD law instead of holding a pose, the nearest a robot that
takes only position targets comes to damping. With no fresh, finite reading of every joint it sends nothing: the
robot's drives must then fall back to damping on their own command time-out (as the HoneyBadger's and the twin's
do), never hold a stale pose stiffly. The transport warns once when it damps this way.
"""

from __future__ import annotations

import importlib.metadata
import os
import threading
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.real.dds import SENSOR_DEPTH, SENSOR_RELIABILITY, resolve_domain_id
from honeybadger_gym.real.readings import JointStateDecoder, imu_reading, truth_reading, velocity_command_reading
from honeybadger_gym.real.transport import Transport


def _check_rmw() -> None:
    """Refuse an ``RMW_IMPLEMENTATION`` that is not installed before rclpy is imported: rclpy then ends the whole
    process (exit code 102) instead of raising.
    """
    rmw = os.environ.get("RMW_IMPLEMENTATION", "").strip()
    if not rmw or os.environ.get("AMENT_PREFIX_PATH"):  # a sourced ROS 2 install knows its own middlewares
        return
    try:
        importlib.metadata.distribution("ros-" + rmw.replace("_", "-"))
    except importlib.metadata.PackageNotFoundError:
        raise ImportError(f"RMW_IMPLEMENTATION={rmw} is not installed (rclpy would exit the process): unset it to use "
                          f"rmw_fastrtps_cpp, or pip install ros-{rmw.replace('_', '-')}") from None


def _import_rclpy() -> Any:
    _check_rmw()
    try:
        import rclpy
    except ImportError as exc:
        raise ImportError("the 'ros2' transport needs rclpy: pip install \"sb3-crossq-loco[ros2]\" (ROS 2's client "
                          "wheels), or source a ROS 2 install (e.g. 'source /opt/ros/jazzy/setup.bash'); the 'dds' "
                          "transport needs neither") from exc
    return rclpy


class ROS2Transport(Transport):
    """The real env's transport as a ROS 2 node (rclpy).

    :param domain_id: the ROS 2 domain, 0 .. 232; None (the default) takes ``ROS_DOMAIN_ID``, else 0.
    :param joint_states_topic: sensor_msgs/JointState.
    :param imu_topic: sensor_msgs/Imu.
    :param position_command_topic: std_msgs/Float64MultiArray position targets.
    :param joint_command_topic: honeybadger_msgs/JointCommand (used only if honeybadger_msgs is importable).
    :param reset_topic: std_msgs/String reset requests.
    :param truth_topic: nav_msgs/Odometry (the twin's ground truth; read only if nav_msgs is importable).
    :param velocity_command_topic: geometry_msgs/Twist velocity commands for a running policy (read best effort), into
        :attr:`~honeybadger_gym.real.transport.Transport.velocity_commands`.
    :param sensor_reliability: ``"best_effort"`` or ``"reliable"``.
    :param node_name: the ROS 2 node's name.
    :param match_timeout: how long :meth:`request_reset` waits for a reset listener it has not discovered yet (s).
    :raises ImportError: without rclpy, or with an ``RMW_IMPLEMENTATION`` that is not installed.
    :raises ValueError: on a bad domain id or reliability.
    """

    def __init__(
        self,
        domain_id: int | None = None,
        *,
        joint_states_topic: str = C.TOPIC_JOINT_STATES,
        imu_topic: str = C.TOPIC_IMU,
        position_command_topic: str = C.TOPIC_POSITION_COMMAND,
        joint_command_topic: str = C.TOPIC_JOINT_COMMAND,
        reset_topic: str = C.TOPIC_RESET,
        truth_topic: str = C.TOPIC_TRUTH,
        velocity_command_topic: str = C.TOPIC_VELOCITY_COMMAND,
        sensor_reliability: str = "best_effort",
        node_name: str = "honeybadger_env",
        match_timeout: float = 1.0,
    ) -> None:
        super().__init__()
        domain_id = resolve_domain_id(domain_id)
        if sensor_reliability not in SENSOR_RELIABILITY:
            raise ValueError(f"unknown sensor_reliability {sensor_reliability!r}; "
                             f"choose one of {list(SENSOR_RELIABILITY)}")
        if not match_timeout >= 0:
            raise ValueError(f"match_timeout must be >= 0, got {match_timeout}")
        rclpy = _import_rclpy()
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import Float64MultiArray, String

        self.domain_id, self.sensor_reliability, self.match_timeout = domain_id, sensor_reliability, match_timeout
        self.topics = {"joint_states": joint_states_topic, "imu": imu_topic, "truth": truth_topic,
                       "position": position_command_topic, "joint_command": joint_command_topic, "reset": reset_topic,
                       "velocity_command": velocity_command_topic}
        self._Float64MultiArray, self._String = Float64MultiArray, String
        try:
            from honeybadger_msgs.msg import JointCommand

            self._JointCommand: Any = JointCommand
        except ImportError:
            self._JointCommand = None
        self._warned_damping = False
        self._context = rclpy.Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self.node = rclpy.create_node(node_name, context=self._context)
        reliability = (ReliabilityPolicy.BEST_EFFORT if sensor_reliability == "best_effort"
                       else ReliabilityPolicy.RELIABLE)
        sensor_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SENSOR_DEPTH, reliability=reliability)
        command_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
        decode_joints = JointStateDecoder()
        self._subscriptions = [
            self.node.create_subscription(JointState, joint_states_topic,
                                          self._callback(decode_joints, self.joints), sensor_qos),
            self.node.create_subscription(Imu, imu_topic, self._callback(imu_reading, self.imu), sensor_qos),
        ]
        try:
            from geometry_msgs.msg import Twist
        except ImportError:  # (a ROS install without geometry_msgs: no velocity commands)
            pass
        else:
            best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SENSOR_DEPTH,
                                     reliability=ReliabilityPolicy.BEST_EFFORT)
            self._subscriptions.append(self.node.create_subscription(
                Twist, velocity_command_topic, self._callback(velocity_command_reading, self.velocity_commands),
                best_effort))
        try:
            from nav_msgs.msg import Odometry
        except ImportError:  # the truth is the twin's; a robot has none
            pass
        else:
            self._subscriptions.append(self.node.create_subscription(
                Odometry, truth_topic, self._callback(truth_reading, self.truth), sensor_qos))
        self._position = self.node.create_publisher(Float64MultiArray, position_command_topic, command_qos)
        self._reset = self.node.create_publisher(String, reset_topic, command_qos)
        self._command = (self.node.create_publisher(self._JointCommand, joint_command_topic, command_qos)
                         if self._JointCommand is not None else None)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._closed = False
        self._thread = threading.Thread(target=self._executor.spin, name="ros2-transport-spin", daemon=True)
        self._thread.start()

    @property
    def supports_joint_command(self) -> bool:
        """Whether per-joint PD commands can be sent (honeybadger_msgs is importable)."""
        return self._command is not None

    def _callback(self, decode: Any, queue: Any) -> Any:
        def receive(msg: Any) -> None:
            try:
                queue.put(decode(msg, time.monotonic()))
            except ValueError as exc:
                if self.error is None:
                    self.error = str(exc)
            except Exception as exc:  # noqa: BLE001 - the executor's thread must not die on one message
                if self.error is None:
                    self.error = f"{type(exc).__name__} decoding a {type(msg).__name__}: {exc}"

        return receive

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the ROS 2 transport is closed")

    def send_positions(self, targets: np.ndarray) -> None:
        """Publish 12 position targets, canonical order (std_msgs/Float64MultiArray).

        :param targets: joint targets (rad).
        """
        self._check_open()
        values = np.asarray(targets, dtype=float).ravel()
        if values.shape != (C.NUM_JOINTS,):
            raise ValueError(f"send_positions needs {C.NUM_JOINTS} targets, got {values.size}")
        msg = self._Float64MultiArray()
        msg.data = values.tolist()
        self._position.publish(msg)
        self.sent += 1

    def send_joint_command(self, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray,
                           kp: np.ndarray, kd: np.ndarray) -> None:
        """Publish a per-joint PD command (honeybadger_msgs/JointCommand), canonical order, with the names.

        :param position: position targets (rad).
        :param velocity: velocity targets (rad/s).
        :param effort: feed-forward torques (N m).
        :param kp: stiffness per joint (N m / rad).
        :param kd: damping per joint (N m s / rad).
        :raises ImportError: if honeybadger_msgs is not built and sourced.
        """
        self._check_open()
        if self._command is None:
            raise ImportError("honeybadger_msgs is not importable: build honeybadger_gym/real/msg into a ROS 2 "
                              "package (see the README there) and source its workspace; position mode needs only "
                              "the standard messages")
        msg = self._JointCommand()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(C.JOINT_NAMES)
        for field, values in (("position", position), ("velocity", velocity), ("effort", effort), ("kp", kp),
                              ("kd", kd)):
            values = np.asarray(values, dtype=float).ravel()
            if values.shape != (C.NUM_JOINTS,):
                raise ValueError(f"send_joint_command needs {C.NUM_JOINTS} {field} values, got {values.size}")
            setattr(msg, field, values.tolist())
        self._command.publish(msg)
        self.sent += 1

    def send_damping(self, kd: float = C.DAMPING_KD) -> None:
        """Damping: a JointCommand with kp = 0 when honeybadger_msgs is there, else position targets at the
        measured angles (see the module docstring; warned once).

        :param kd: the damping gain (N m s / rad), for the JointCommand.
        """
        if self._command is not None:
            super().send_damping(kd)
            return
        if not self._warned_damping:
            self._warned_damping = True
            warnings.warn("honeybadger_msgs is not importable, so the ros2 transport cannot send damping (kp = 0): it "
                          "sends position targets at the measured angles instead, which the robot's drives follow "
                          "compliantly, and nothing when it has no fresh finite reading of every joint (then the "
                          "drives' own command time-out must damp; see honeybadger_gym.real.ros2)", RuntimeWarning,
                          stacklevel=2)
        latest = self.joints.latest()
        if latest is None or time.monotonic() - latest.received > C.STALE_STATE_TIMEOUT or not np.isfinite(
                latest.position).all():
            return  # a stale or a faulty reading is no pose to hold: never a stiff target at an old angle
        self.send_positions(np.asarray(latest.position, dtype=float))

    def request_reset(self, pose: str = "crouch") -> None:
        """Ask the twin for a reset (std_msgs/String); waits up to ``match_timeout`` for a listener first.

        :param pose: ``"crouch"`` or ``"stand"``.
        """
        self._check_open()
        if pose not in C.RESET_POSES:
            raise ValueError(f"unknown reset pose {pose!r}; choose one of {list(C.RESET_POSES)}")
        deadline = time.monotonic() + self.match_timeout
        while self._reset.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.005)
        msg = self._String()
        msg.data = pose
        self._reset.publish(msg)

    def diagnose(self, streams: Sequence[str] = ("joint_states", "imu")) -> str | None:
        """What the ROS 2 graph shows about silent sensor streams: their publishers, their types and reliability.

        :param streams: the silent streams (``"joint_states"``, ``"imu"``).
        :return: the diagnosis.
        """
        from rclpy.qos import ReliabilityPolicy

        nodes = [name for name, _ in self.node.get_node_names_and_namespaces() if name != self.node.get_name()]
        if not nodes:
            return (f"no other ROS 2 node is on domain {self.domain_id}: is the robot (or the twin) on this domain "
                    "(ROS_DOMAIN_ID), and its middleware reachable from here?")
        notes = [f"{len(nodes)} other node(s) on domain {self.domain_id}"]
        types = {"joint_states": "sensor_msgs/msg/JointState", "imu": "sensor_msgs/msg/Imu"}
        for stream in streams:
            topic = self.topics[stream]
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:
                notes.append(f"none publishes {topic}")
            for info in publishers:
                best_effort = info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                what = f"{info.node_name} publishes {topic} as {info.topic_type} "
                what += "(best effort)" if best_effort else "(reliable)"
                if info.topic_type != types[stream]:
                    what += f": its type is not {types[stream]}"
                elif best_effort and self.sensor_reliability == "reliable":
                    what += (": a best-effort publisher serves only best-effort subscribers; use "
                             "transport_kwargs={'sensor_reliability': 'best_effort'}")
                notes.append(what)
        return "; ".join(notes)

    def close(self) -> None:
        """Stop spinning, destroy the node and shut its context down (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._executor.shutdown()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        self._context.try_shutdown()
