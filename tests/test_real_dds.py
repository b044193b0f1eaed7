"""The DDS transport and the ROS 2 message types, in-process on the loopback interface (see conftest)."""

import re
import time
import typing
from pathlib import Path

import numpy as np
import pytest
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import types as idl_types
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from honeybadger_gym import constants as C
from honeybadger_gym.real import TRANSPORTS, make_transport
from honeybadger_gym.real import messages as M
from honeybadger_gym.real.dds import DDSTransport, delete_entities, ros_topic_name

RELIABLE = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))
BEST_EFFORT = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10))


def wait_until(predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


@pytest.fixture
def transport(dds_domain):
    made = DDSTransport(dds_domain)
    yield made
    made.close()


@pytest.fixture
def peer(dds_domain):
    """A raw DDS participant on the transport's domain (the robot's side); entities deleted after the test."""

    class Peer:
        def __init__(self):
            self.participant = DomainParticipant(dds_domain)
            self.entities = []

        def writer(self, ros_topic, data_type, qos=RELIABLE):
            topic = Topic(self.participant, ros_topic_name(ros_topic), data_type)
            writer = DataWriter(self.participant, topic, qos)
            self.entities += [writer, topic]
            return writer

        def reader(self, ros_topic, data_type, qos=RELIABLE):
            topic = Topic(self.participant, ros_topic_name(ros_topic), data_type)
            reader = DataReader(self.participant, topic, qos)
            self.entities += [reader, topic]
            return reader

    made = Peer()
    yield made
    delete_entities(*made.entities, made.participant)


def matched(writer):
    assert wait_until(lambda: bool(writer.get_matched_subscriptions())), "the writer found no reader"
    return writer


def take_one(reader, timeout=2.0):
    got = []
    assert wait_until(lambda: got.extend(s for s in reader.take(N=10) if s.sample_info.valid_data) or got, timeout)
    return got[-1]


# ------------------------------------------------------------------------------- names and types
def test_ros_topic_name():
    assert ros_topic_name("/joint_states") == "rt/joint_states"
    assert ros_topic_name("honeybadger/reset") == "rt/honeybadger/reset"
    assert ros_topic_name(C.TOPIC_POSITION_COMMAND) == "rt/forward_position_controller/commands"
    for bad in ("", "/", "/two//slashes", "/with space", "/9lives", "/trailing/"):
        with pytest.raises(ValueError, match="topic name"):
            ros_topic_name(bad)


ROS_TYPES = {
    M.Time: "builtin_interfaces::msg::dds_::Time_", M.Header: "std_msgs::msg::dds_::Header_",
    M.String: "std_msgs::msg::dds_::String_", M.MultiArrayDimension: "std_msgs::msg::dds_::MultiArrayDimension_",
    M.MultiArrayLayout: "std_msgs::msg::dds_::MultiArrayLayout_",
    M.Float64MultiArray: "std_msgs::msg::dds_::Float64MultiArray_",
    M.Vector3: "geometry_msgs::msg::dds_::Vector3_", M.Point: "geometry_msgs::msg::dds_::Point_",
    M.Quaternion: "geometry_msgs::msg::dds_::Quaternion_", M.Pose: "geometry_msgs::msg::dds_::Pose_",
    M.Twist: "geometry_msgs::msg::dds_::Twist_",
    M.PoseWithCovariance: "geometry_msgs::msg::dds_::PoseWithCovariance_",
    M.TwistWithCovariance: "geometry_msgs::msg::dds_::TwistWithCovariance_",
    M.JointState: "sensor_msgs::msg::dds_::JointState_", M.Imu: "sensor_msgs::msg::dds_::Imu_",
    M.Odometry: "nav_msgs::msg::dds_::Odometry_", M.JointCommand: "honeybadger_msgs::msg::dds_::JointCommand_",
}
# The .msg layouts of ROS 2 (Humble): field order matters on the wire.
ROS_FIELDS = {
    M.Time: "sec nanosec", M.Header: "stamp frame_id", M.JointState: "header name position velocity effort",
    M.Imu: "header orientation orientation_covariance angular_velocity angular_velocity_covariance "
           "linear_acceleration linear_acceleration_covariance",
    M.MultiArrayDimension: "label size stride", M.MultiArrayLayout: "dim data_offset",
    M.Float64MultiArray: "layout data", M.Quaternion: "x y z w", M.Pose: "position orientation",
    M.PoseWithCovariance: "pose covariance", M.Odometry: "header child_frame_id pose twist",
}


@pytest.mark.parametrize("data_type", list(ROS_TYPES), ids=lambda t: t.__name__)
def test_ros_wire_type_names(data_type):
    assert data_type.__idl__.idl_transformed_typename == ROS_TYPES[data_type]


@pytest.mark.parametrize("data_type", list(ROS_FIELDS), ids=lambda t: t.__name__)
def test_ros_field_order(data_type):
    assert list(typing.get_type_hints(data_type)) == ROS_FIELDS[data_type].split()


def test_plain_cdr_layout():
    """ROS 2 reads plain little-endian CDR: header 00 01, then int32 sec and uint32 nanosec."""
    assert M.Time(sec=3, nanosec=7).serialize() == bytes([0, 1, 0, 0, 3, 0, 0, 0, 7, 0, 0, 0])
    imu = M.Imu.deserialize(M.Imu(orientation_covariance=[-1.0] + [0.0] * 8).serialize())
    assert len(imu.orientation_covariance) == 9 and imu.orientation_covariance[0] == -1.0
    assert len(M.Odometry().pose.covariance) == 36


def test_joint_command_msg_matches_the_idl_struct():
    """The shipped .msg (what the robot builds) and the DDS type (what we send) have the same fields, in order."""
    msg = Path(M.__file__).parent / "msg" / "JointCommand.msg"
    fields = []
    for line in msg.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            kind, name = re.fullmatch(r"(\S+)\s+(\w+)", line).groups()
            fields.append((name, kind))
    hints = typing.get_type_hints(M.JointCommand, include_extras=True)
    assert [name for name, _ in fields] == list(hints)
    for name, kind in fields:
        if kind == "std_msgs/Header":
            assert hints[name] is M.Header
        else:
            sequence = typing.get_args(hints[name])[1]  # Annotated[Sequence[x], types.sequence(x)]
            assert isinstance(sequence, idl_types.sequence) and sequence.max_length is None
            assert sequence.subtype == {"string[]": str, "float64[]": idl_types.float64}[kind]


def test_time_conversion():
    t = M.time_from_seconds(12.25)
    assert (t.sec, t.nanosec) == (12, 250_000_000)
    now = M.time_now()
    assert abs(now.sec + now.nanosec * 1e-9 - time.time()) < 1.0


# ------------------------------------------------------------------------------- keywords and factory
def test_bad_keywords(dds_domain):
    with pytest.raises(ValueError, match="domain_id"):
        DDSTransport(-1)
    with pytest.raises(ValueError, match="domain_id"):
        DDSTransport(233)
    with pytest.raises(ValueError, match="sensor_reliability"):
        DDSTransport(dds_domain, sensor_reliability="sometimes")
    with pytest.raises(ValueError, match="topic name"):
        DDSTransport(dds_domain, imu_topic="/imu data")
    with pytest.raises(ValueError, match=r"'dds', 'ros2'"):
        make_transport("zmq")
    with pytest.raises(ValueError, match="valid keywords"):
        make_transport("dds", domain=dds_domain)
    assert TRANSPORTS == ("dds", "ros2")


def test_ros2_backend_says_how_to_get_rclpy_and_refuses_a_middleware_that_is_not_installed(monkeypatch):
    import sys

    # without rclpy: what to install (the [ros2] extra's wheels) or source
    monkeypatch.setitem(sys.modules, "rclpy", None)
    with pytest.raises(ImportError, match=r'pip install "sb3-crossq-loco\[ros2\]".*or source a ROS 2 install'):
        make_transport("ros2", domain_id=0)
    monkeypatch.delitem(sys.modules, "rclpy")
    # an RMW_IMPLEMENTATION that is not installed would make rclpy exit the process (code 102): refused first
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
    with pytest.raises(ImportError, match="RMW_IMPLEMENTATION=rmw_cyclonedds_cpp is not installed"):
        make_transport("ros2", domain_id=0)


def test_make_transport_dds_and_close_twice(dds_domain):
    transport = make_transport("dds", domain_id=dds_domain, sensor_reliability="reliable")
    assert isinstance(transport, DDSTransport)
    transport.close()
    transport.close()
    with pytest.raises(RuntimeError, match="closed"):
        transport.send_positions(C.NOMINAL_JOINT_POS)


# ------------------------------------------------------------------------------- receiving
def test_joint_state_in_any_order_arrives_in_canonical_order(transport, peer):
    writer = matched(peer.writer(C.TOPIC_JOINT_STATES, M.JointState))
    order = np.random.default_rng(1).permutation(C.NUM_JOINTS)
    position = np.arange(C.NUM_JOINTS) * 0.1  # canonical joint i has angle 0.1 i
    writer.write(M.JointState(header=M.Header(stamp=M.Time(sec=5, nanosec=500_000_000)),
                              name=[C.JOINT_NAMES[i] for i in order], position=position[order].tolist(),
                              velocity=(-position[order]).tolist(), effort=(2 * position[order]).tolist()))
    assert wait_until(lambda: transport.joints.latest() is not None)
    reading = transport.joints.drain()[0]
    np.testing.assert_allclose(reading.position, position)
    np.testing.assert_allclose(reading.velocity, -position)
    np.testing.assert_allclose(reading.effort, 2 * position)
    assert reading.stamp == pytest.approx(5.5)
    assert 0 <= time.monotonic() - reading.received < 2.0
    assert transport.error is None


def test_imu_quaternion_arrives_as_wxyz(transport, peer):
    writer = matched(peer.writer(C.TOPIC_IMU, M.Imu, BEST_EFFORT))
    x, y, z, w = 0.1, 0.2, 0.3, float(np.sqrt(1 - 0.14))
    writer.write(M.Imu(orientation=M.Quaternion(x=x, y=y, z=z, w=w), angular_velocity=M.Vector3(1.0, 2.0, 3.0),
                       linear_acceleration=M.Vector3(0.0, 0.0, 9.81)))
    assert wait_until(lambda: transport.imu.latest() is not None)
    reading = transport.imu.latest()
    np.testing.assert_allclose(reading.orientation, [w, x, y, z])
    np.testing.assert_allclose(reading.angular_velocity, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(reading.linear_acceleration, [0.0, 0.0, 9.81])


def test_truth_odometry(transport, peer):
    writer = matched(peer.writer(C.TOPIC_TRUTH, M.Odometry))
    writer.write(M.Odometry(pose=M.PoseWithCovariance(pose=M.Pose(
        position=M.Point(1.0, 2.0, 0.3), orientation=M.Quaternion(x=0.0, y=0.0, z=1.0, w=0.0))),
        twist=M.TwistWithCovariance(twist=M.Twist(linear=M.Vector3(0.5, 0.0, 0.0), angular=M.Vector3(0, 0, 1.0)))))
    assert wait_until(lambda: transport.truth.latest() is not None)
    truth = transport.truth.latest()
    np.testing.assert_allclose(truth.position, [1.0, 2.0, 0.3])
    np.testing.assert_allclose(truth.orientation, [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(truth.linear_velocity, [0.5, 0.0, 0.0])
    np.testing.assert_allclose(truth.angular_velocity, [0.0, 0.0, 1.0])


def test_joint_state_missing_a_joint_is_a_clear_error(transport, peer):
    writer = matched(peer.writer(C.TOPIC_JOINT_STATES, M.JointState))
    names = list(C.JOINT_NAMES[:-1])
    writer.write(M.JointState(name=names, position=[0.0] * 11, velocity=[0.0] * 11, effort=[0.0] * 11))
    assert wait_until(lambda: transport.error is not None)
    assert "rr_j2" in transport.error
    with pytest.raises(RuntimeError, match="rr_j2"):
        transport.check()
    assert transport.joints.latest() is None


def test_joint_state_with_short_velocity_is_an_error(transport, peer):
    writer = matched(peer.writer(C.TOPIC_JOINT_STATES, M.JointState))
    writer.write(M.JointState(name=list(C.JOINT_NAMES), position=[0.0] * 12, velocity=[], effort=[0.0] * 12))
    assert wait_until(lambda: transport.error is not None)
    assert "velocity" in transport.error


def test_reliable_sensor_readers_need_reliable_writers(dds_domain, peer):
    """ROS 2's QoS rule the transport's docstring relies on: a best-effort writer does not reach a reliable reader."""
    with DDSTransport(dds_domain, sensor_reliability="reliable") as transport:
        best_effort = peer.writer(C.TOPIC_IMU, M.Imu, BEST_EFFORT)
        reliable = matched(peer.writer(C.TOPIC_JOINT_STATES, M.JointState, RELIABLE))
        time.sleep(0.2)
        assert not best_effort.get_matched_subscriptions()
        reliable.write(M.JointState(name=list(C.JOINT_NAMES), position=[0.0] * 12, velocity=[0.0] * 12,
                                    effort=[0.0] * 12))
        assert wait_until(lambda: transport.joints.latest() is not None)


# ------------------------------------------------------------------------------- sending
def test_send_positions_reaches_a_ros2_control_style_reader(transport, peer):
    reader = peer.reader(C.TOPIC_POSITION_COMMAND, M.Float64MultiArray, Qos(Policy.Reliability.Reliable(0),
                                                                            Policy.History.KeepLast(10)))
    assert reader.topic.name == "rt/forward_position_controller/commands"
    assert reader.topic.typename == "std_msgs::msg::dds_::Float64MultiArray_"
    assert transport.wait_for_subscribers(2.0, topics=("position",))
    transport.send_positions(C.NOMINAL_JOINT_POS)
    msg = take_one(reader)
    np.testing.assert_array_equal(msg.data, C.NOMINAL_JOINT_POS)
    assert list(msg.layout.dim) == [] and msg.layout.data_offset == 0
    assert transport.sent == 1
    with pytest.raises(ValueError, match="12 targets"):
        transport.send_positions(np.zeros(11))


def test_send_joint_command_and_damping(transport, peer):
    reader = peer.reader(C.TOPIC_JOINT_COMMAND, M.JointCommand)
    assert transport.wait_for_subscribers(2.0, topics=("joint_command",))
    transport.send_damping()
    msg = take_one(reader)
    assert list(msg.name) == list(C.JOINT_NAMES)
    np.testing.assert_array_equal(msg.kp, np.zeros(12))
    np.testing.assert_array_equal(msg.kd, np.full(12, C.DAMPING_KD))
    np.testing.assert_array_equal(msg.position, C.NOMINAL_JOINT_POS)  # no reading yet: the nominal pose
    assert abs(msg.header.stamp.sec - time.time()) < 5
    with pytest.raises(ValueError, match="kd"):
        transport.send_joint_command(np.zeros(12), np.zeros(12), np.zeros(12), np.zeros(12), np.zeros(3))


def test_request_reset(transport, peer):
    reader = peer.reader(C.TOPIC_RESET, M.String)
    transport.request_reset("stand")  # waits for the reader's discovery first
    assert take_one(reader).data == "stand"
    with pytest.raises(ValueError, match="crouch"):
        transport.request_reset("sit")
    with pytest.raises(ValueError, match="command topic"):
        transport.wait_for_subscribers(0.1, topics=("imu",))


def test_fast_encoders_match_serialize():
    """The twin's CDR encoders write exactly the bytes of the binding's serialiser."""
    rng = np.random.default_rng(3)
    stamp, names = M.Time(sec=1_700_000_000, nanosec=123_456_789), list(C.JOINT_NAMES[::-1])
    q, dq, tau = rng.normal(size=(3, 12))
    xyzw, gyro, acc, p, v, w = rng.normal(size=4), *rng.normal(size=(5, 3))
    quaternion = M.Quaternion(*xyzw.tolist())
    assert M.encode_joint_state(stamp, names, q, dq, tau) == M.JointState(
        header=M.Header(stamp=stamp), name=names, position=q.tolist(), velocity=dq.tolist(),
        effort=tau.tolist()).serialize()
    assert M.encode_joint_state(stamp, [], np.zeros(0), np.zeros(0), np.zeros(0), "x") == M.JointState(
        header=M.Header(stamp=stamp, frame_id="x")).serialize()
    assert M.encode_imu(stamp, "imu", xyzw, gyro, acc) == M.Imu(
        header=M.Header(stamp=stamp, frame_id="imu"), orientation=quaternion,
        angular_velocity=M.Vector3(*gyro.tolist()), linear_acceleration=M.Vector3(*acc.tolist())).serialize()
    assert M.encode_odometry(stamp, "world", "trunk", p, xyzw, v, w) == M.Odometry(
        header=M.Header(stamp=stamp, frame_id="world"), child_frame_id="trunk",
        pose=M.PoseWithCovariance(pose=M.Pose(position=M.Point(*p.tolist()), orientation=quaternion)),
        twist=M.TwistWithCovariance(twist=M.Twist(linear=M.Vector3(*v.tolist()),
                                                  angular=M.Vector3(*w.tolist())))).serialize()
