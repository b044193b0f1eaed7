"""A plain rclpy node standing in for a robot on ROS 2's default settings (Fast DDS, the standard messages).

It publishes ``sensor_msgs/JointState`` on ``/joint_states`` and ``sensor_msgs/Imu`` on ``/imu`` at ``--rate`` Hz and
listens on ``/forward_position_controller/commands`` (``std_msgs/Float64MultiArray``, ROS 2's default QoS, as
ros2_control's forward command controller does); its joints are wherever the last command put them. It knows nothing
of the project but the joint names. On SIGTERM (or after ``--duration`` s) it writes what it received to
``--report`` as JSON and exits; ``--silent-after S`` stops its publishing after S seconds while it keeps listening.

    python tests/ros2_robot.py --ready-file ready --report report.json [--qos sensor|default] [--rate 200]

Run with ``FASTDDS_DEFAULT_PROFILES_FILE`` pinned to loopback (the tests do).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time
from pathlib import Path

JOINT_NAMES = tuple(f"{leg}_j{j}" for leg in ("fr", "fl", "rl", "rr") for j in range(3))
NOMINAL = (0.05, 0.7, -1.4, -0.05, -0.7, 1.4, 0.05, -0.7, 1.4, -0.05, 0.7, -1.4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--report", type=Path, required=True)
    parser.add_argument("--ready-file", type=Path, required=True)
    parser.add_argument("--qos", choices=["sensor", "default"], default="sensor")
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--silent-after", type=float, default=None)
    args = parser.parse_args()

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("stand_in_robot")
    qos = qos_profile_sensor_data if args.qos == "sensor" else QoSProfile(depth=10)
    joints_out = node.create_publisher(JointState, "/joint_states", qos)
    imu_out = node.create_publisher(Imu, "/imu", qos)
    state = {"q": list(NOMINAL), "commands": 0, "last_command": None}
    lock = threading.Lock()

    def on_command(msg: Float64MultiArray) -> None:
        with lock:
            if len(msg.data) == len(JOINT_NAMES) and all(math.isfinite(v) for v in msg.data):
                state["q"] = list(msg.data)
            state["commands"] += 1
            state["last_command"] = list(msg.data)

    node.create_subscription(Float64MultiArray, "/forward_position_controller/commands", on_command,
                             QoSProfile(depth=10))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())

    start = time.monotonic()
    args.ready_file.write_text(str(start))
    published, k = 0, 0
    while not stop.is_set() and time.monotonic() - start < args.duration:
        k += 1
        delay = start + k / args.rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if args.silent_after is not None and time.monotonic() - start > args.silent_after:
            continue
        stamp = node.get_clock().now().to_msg()
        joint_state = JointState()
        joint_state.header.stamp = stamp
        joint_state.name = list(JOINT_NAMES)
        with lock:
            joint_state.position = list(state["q"])
        joint_state.velocity = [0.0] * len(JOINT_NAMES)
        joint_state.effort = [0.0] * len(JOINT_NAMES)
        joints_out.publish(joint_state)
        imu = Imu()
        imu.header.stamp = stamp
        imu.orientation.w = 1.0
        imu.linear_acceleration.z = 9.81
        imu_out.publish(imu)
        published += 1
    with lock:
        report = {"commands": state["commands"], "last_command": state["last_command"], "published": published}
    args.report.write_text(json.dumps(report))
    executor.shutdown()
    spinner.join(timeout=2.0)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
