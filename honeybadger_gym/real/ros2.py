"""The ``"ros2"`` transport: rclpy, for a machine with a ROS 2 install (source its ``setup.bash`` first).

It mirrors :class:`honeybadger_gym.real.dds.DDSTransport` (same topics, same QoS, same decoding in
:mod:`honeybadger_gym.real.readings`) through a ROS 2 node spun on its own thread. It is **not
tested here**: this machine has no ROS 2 (the DDS transport, which speaks the same wire protocol, is);
keep it small and change it together with ``dds.py``. ``honeybadger_msgs`` (built from
``honeybadger_gym/real/msg``, see the README there) is only needed for :meth:`send_joint_command`.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.real.dds import SENSOR_DEPTH, SENSOR_RELIABILITY, check_domain_id
from honeybadger_gym.real.readings import JointStateDecoder, imu_reading, truth_reading
from honeybadger_gym.real.transport import Transport


def _import_rclpy() -> Any:
    try:
        import rclpy
    except ImportError as exc:
        raise ImportError("the 'ros2' transport needs rclpy: source a ROS 2 install (e.g. "
                          "'source /opt/ros/humble/setup.bash'), or use the 'dds' transport, which needs no ROS"
                          ) from exc
    return rclpy


class ROS2Transport(Transport):
    """The real env's transport as a ROS 2 node (rclpy). Untested here: see the module docstring.

    :param domain_id: ROS_DOMAIN_ID, 0 .. 232.
    :param joint_states_topic: sensor_msgs/JointState.
    :param imu_topic: sensor_msgs/Imu.
    :param position_command_topic: std_msgs/Float64MultiArray position targets.
    :param joint_command_topic: honeybadger_msgs/JointCommand.
    :param reset_topic: std_msgs/String reset requests.
    :param truth_topic: nav_msgs/Odometry (the twin's ground truth).
    :param sensor_reliability: ``"best_effort"`` or ``"reliable"``.
    :param node_name: the ROS 2 node's name.
    :raises ImportError: without rclpy (source a ROS 2 install).
    :raises ValueError: on a bad domain id or reliability.
    """

    def __init__(
        self,
        domain_id: int = 0,
        *,
        joint_states_topic: str = C.TOPIC_JOINT_STATES,
        imu_topic: str = C.TOPIC_IMU,
        position_command_topic: str = C.TOPIC_POSITION_COMMAND,
        joint_command_topic: str = C.TOPIC_JOINT_COMMAND,
        reset_topic: str = C.TOPIC_RESET,
        truth_topic: str = C.TOPIC_TRUTH,
        sensor_reliability: str = "best_effort",
        node_name: str = "honeybadger_env",
    ) -> None:
        super().__init__()
        check_domain_id(domain_id)
        if sensor_reliability not in SENSOR_RELIABILITY:
            raise ValueError(f"unknown sensor_reliability {sensor_reliability!r}; "
                             f"choose one of {list(SENSOR_RELIABILITY)}")
        rclpy = _import_rclpy()
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import Float64MultiArray, String

        self._Float64MultiArray, self._String = Float64MultiArray, String
        try:
            from honeybadger_msgs.msg import JointCommand

            self._JointCommand = JointCommand
        except ImportError:
            self._JointCommand = None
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
            self.node.create_subscription(Odometry, truth_topic, self._callback(truth_reading, self.truth), sensor_qos),
        ]
        self._position = self.node.create_publisher(Float64MultiArray, position_command_topic, command_qos)
        self._reset = self.node.create_publisher(String, reset_topic, command_qos)
        self._command = (self.node.create_publisher(self._JointCommand, joint_command_topic, command_qos)
                         if self._JointCommand is not None else None)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._closed = False
        self._thread = threading.Thread(target=self._executor.spin, name="ros2-transport-spin", daemon=True)
        self._thread.start()

    def _callback(self, decode: Any, queue: Any) -> Any:
        def receive(msg: Any) -> None:
            try:
                queue.put(decode(msg, time.monotonic()))
            except ValueError as exc:
                if self.error is None:
                    self.error = str(exc)

        return receive

    def send_positions(self, targets: np.ndarray) -> None:
        """Publish 12 position targets, canonical order (std_msgs/Float64MultiArray).

        :param targets: joint targets (rad).
        """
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
        if self._command is None:
            raise ImportError("honeybadger_msgs is not importable: build honeybadger_gym/real/msg into a ROS 2 "
                              "package (see the README there) and source its workspace")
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

    def request_reset(self, pose: str = "crouch") -> None:
        """Ask the twin for a reset (std_msgs/String).

        :param pose: ``"crouch"`` or ``"stand"``.
        """
        if pose not in C.RESET_POSES:
            raise ValueError(f"unknown reset pose {pose!r}; choose one of {list(C.RESET_POSES)}")
        msg = self._String()
        msg.data = pose
        self._reset.publish(msg)

    def close(self) -> None:
        """Stop spinning, destroy the node and shut its context down (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._executor.shutdown()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        self._context.try_shutdown()
