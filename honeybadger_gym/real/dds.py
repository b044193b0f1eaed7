"""The ``"dds"`` transport: Eclipse Cyclone DDS speaking ROS 2's wire protocol, no ROS install needed.

A ROS 2 node on the robot (``rmw_cyclonedds``) and this transport meet on the same DDS topics: ROS
topic ``/joint_states`` is DDS topic ``rt/joint_states`` with type
``sensor_msgs::msg::dds_::JointState_`` (see :mod:`honeybadger_gym.real.messages`), plain CDR.

Quality of service, and why (ROS 2's rules: a reliable writer serves both best-effort and
reliable readers; a best-effort writer serves only best-effort readers):

- Sensor readers (``/joint_states``, ``/imu``, the twin's truth): keep the last
  :data:`SENSOR_DEPTH` samples, best effort by default (ROS 2's sensor-data profile: a late sample
  is worth less than the next one), so they match whatever the robot's broadcasters publish with.
  ``sensor_reliability="reliable"`` asks for reliable delivery; it then only matches reliable writers
  (ros2_control's broadcasters and the twin are).
- Command writers (position targets, joint commands, resets): reliable, keep last 1. ros2_control's
  forward command controller subscribes with ROS 2's default QoS (reliable), which a best-effort
  writer would not match; keep-last 1 means a new command replaces an undelivered old one instead of
  queueing behind it.

Readings are taken on one receive thread that blocks in a DDS wait-set (no polling, no GIL held
while waiting) and put into the :class:`~honeybadger_gym.real.transport.Transport` queues.

Cyclone DDS reads its configuration from ``CYCLONEDDS_URI`` when the first participant of a domain
is created: tests and the twin pin it to the loopback interface with the repository's
``assets/cyclonedds-loopback.xml`` (see :func:`honeybadger_gym.twin.loopback_config_uri`).

A robot on ROS 2's default settings runs Fast DDS, not Cyclone DDS. Fast DDS 3 sends XTypes type
objects that Cyclone DDS 11 rejects as invalid (the collections' element flags are 0), so the
types never resolve and no JointState or Imu reader matches a Fast DDS writer (a String, which
needs no type lookup, goes through). Every participant of the project
(:func:`domain_participant`) therefore joins its domain with :data:`INTEROP_CONFIG` added to
``CYCLONEDDS_URI``: Cyclone ignores the type information of Fast DDS participants (DDSI vendor
1.15) and matches by type name, as ROS 2's own middlewares do. Nothing changes on the robot's side.

The domain is ``domain_id`` when given, else ``ROS_DOMAIN_ID``, else 0, as for every ROS 2 node
(:func:`resolve_domain_id`).
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from cyclonedds.core import (
    DDSException,
    Entity,
    GuardCondition,
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from honeybadger_gym import constants as C
from honeybadger_gym.real import messages as M
from honeybadger_gym.real.readings import JointStateDecoder, imu_reading, truth_reading, velocity_command_reading
from honeybadger_gym.real.transport import Transport

#: Values of the ``sensor_reliability`` keyword.
SENSOR_RELIABILITY = ("best_effort", "reliable")
#: Samples a sensor reader keeps between two takes (ROS 2's sensor-data profile keeps 5).
SENSOR_DEPTH = 5
#: Samples a sensor writer keeps for reliable readers (ROS 2's default profile keeps 10).
SENSOR_WRITER_DEPTH = 10
#: The largest DDS domain id Cyclone's default port mapping allows.
MAX_DOMAIN_ID = 232


#: eProsima Fast DDS's DDSI vendor id (ROS 2's default middleware); Cyclone DDS's is 1.16.
FAST_DDS_VENDOR_ID = "1.15"
#: What the project's participants add to ``CYCLONEDDS_URI``: ignore Fast DDS's type information (see the module
#: docstring). A configuration fragment, merged into whatever configuration the user's ``CYCLONEDDS_URI`` names.
INTEROP_CONFIG = (f"<Compatibility><IgnoreTypeInformation>{FAST_DDS_VENDOR_ID}</IgnoreTypeInformation>"
                  "</Compatibility>")
#: Names of the DDSI vendor ids a participant's GUID starts with.
DDS_VENDORS = {(1, 1): "RTI Connext DDS", (1, 3): "OpenDDS", (1, 15): "eProsima Fast DDS",
               (1, 16): "Eclipse Cyclone DDS", (1, 17): "GurumNetworks GurumDDS"}


def check_domain_id(domain_id: object, source: str = "domain_id") -> int:
    """:param domain_id: a DDS domain id. :param source: where it came from, for the message.
    :return: it, checked.
    :raises ValueError: unless it is a whole number in 0..MAX_DOMAIN_ID.
    """
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"{source} must be a whole number in 0..{MAX_DOMAIN_ID}, got {domain_id!r}")
    return domain_id


def resolve_domain_id(domain_id: int | None = None) -> int:
    """The domain a node joins, as for every ROS 2 node: ``domain_id`` if given, else ``ROS_DOMAIN_ID``, else 0.

    :param domain_id: an explicit domain (``--domain-id``, ``transport_kwargs={"domain_id": ...}``), or None.
    :return: the domain id.
    :raises ValueError: for an explicit or an environment value that is not a domain id (naming which).
    """
    if domain_id is not None:
        return check_domain_id(domain_id)
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID must be a whole number in 0..{MAX_DOMAIN_ID}, got {text!r}") from None
    return check_domain_id(value, "ROS_DOMAIN_ID")


_DOMAINS: dict[int, Domain] = {}  # kept alive for the process: deleting one would end its participants' domain


def domain_participant(domain_id: int) -> DomainParticipant:
    """A participant in ``domain_id``, the domain configured from ``CYCLONEDDS_URI`` plus :data:`INTEROP_CONFIG`
    (once per domain and process, before its first participant), so that it matches Fast DDS robots too.

    :param domain_id: the domain.
    :return: the participant.
    """
    if domain_id not in _DOMAINS:
        config = ",".join(part for part in (os.environ.get("CYCLONEDDS_URI", "").strip(), INTEROP_CONFIG) if part)
        try:
            _DOMAINS[domain_id] = Domain(domain_id, config)
        except DDSException as error:  # the domain exists already (a participant made elsewhere): use it as it is
            warnings.warn(f"DDS domain {domain_id} was created before the project's first participant in it, without "
                          f"its Fast DDS interoperability setting ({error}): Fast DDS robots may not be seen",
                          RuntimeWarning, stacklevel=2)
            _DOMAINS[domain_id] = None  # type: ignore[assignment]
    return DomainParticipant(domain_id)


def vendor_name(guid: Any) -> str:
    """:param guid: a participant's GUID (``uuid.UUID``). :return: the middleware its vendor id names."""
    b = guid.bytes
    return DDS_VENDORS.get((b[0], b[1]), f"DDS vendor {b[0]}.{b[1]}")


#: What the receive thread takes from a reader at once.
_TAKE_BATCH = 64
#: ROS 2 serialises with plain CDR (XCDR1); say so rather than rely on the binding's default.
_CDR = Policy.DataRepresentation(use_cdrv0_representation=True)


def ros_topic_name(name: str) -> str:
    """The DDS topic a ROS 2 topic travels on: ``"/joint_states"`` -> ``"rt/joint_states"``.

    :param name: a ROS 2 topic name, absolute (``/a/b``) or relative to the root namespace (``a/b``).
    :return: the DDS topic name.
    :raises ValueError: if the name is empty or holds characters ROS 2 does not allow.
    """
    if not isinstance(name, str):
        raise ValueError(f"a topic name must be a string, got {name!r}")
    bare = name[1:] if name.startswith("/") else name
    parts = bare.split("/")
    if not bare or any(not part or not all(c.isalnum() or c == "_" for c in part) or part[0].isdigit()
                       for part in parts):
        raise ValueError(f"{name!r} is not a valid ROS 2 topic name (need /word/word..., letters, digits, _)")
    return "rt/" + bare


def sensor_reader_qos(reliability: str = "best_effort") -> Qos:
    """:param reliability: ``"best_effort"`` or ``"reliable"``.
    :return: the QoS of a sensor reader (keep last :data:`SENSOR_DEPTH`).
    """
    if reliability not in SENSOR_RELIABILITY:
        raise ValueError(f"unknown sensor_reliability {reliability!r}; choose one of {list(SENSOR_RELIABILITY)}")
    policy = Policy.Reliability.BestEffort if reliability == "best_effort" else Policy.Reliability.Reliable(0)
    return Qos(policy, Policy.History.KeepLast(SENSOR_DEPTH), _CDR)


def sensor_writer_qos() -> Qos:
    """:return: the QoS of a sensor writer (the twin's): reliable, so both kinds of reader match it."""
    return Qos(Policy.Reliability.Reliable(duration(milliseconds=10)), Policy.History.KeepLast(SENSOR_WRITER_DEPTH),
               _CDR)


def command_qos() -> Qos:
    """:return: the QoS of command writers and readers: reliable, keep last 1."""
    return Qos(Policy.Reliability.Reliable(duration(milliseconds=10)), Policy.History.KeepLast(1), _CDR)


def latched_qos() -> Qos:
    """:return: the QoS of a status a late reader still gets: reliable, transient local, keep last 1."""
    return Qos(Policy.Reliability.Reliable(duration(milliseconds=10)), Policy.History.KeepLast(1),
               Policy.Durability.TransientLocal, _CDR)


def delete_entities(*entities: Entity | None) -> None:
    """Delete DDS entities now, in the order given (children before their participant), not at garbage collection.

    :param entities: the entities (None is skipped).
    """
    for entity in entities:
        if entity is not None:
            Entity.__del__(entity)  # the binding's own deletion; a second call (at GC) is a no-op


class DDSTransport(Transport):
    """The real env's transport over Cyclone DDS, interoperable with ROS 2 nodes using ``rmw_cyclonedds``.

    Subscribes to the joint states, the IMU and (the twin's) ground truth and publishes position
    targets (std_msgs/Float64MultiArray, 12 values in canonical order, the ros2_control forward
    controller's convention), per-joint PD commands (honeybadger_msgs/JointCommand) and reset requests
    (std_msgs/String). See the module docstring for the QoS.

    :param domain_id: the DDS domain, 0 .. 232; None (the default) takes ``ROS_DOMAIN_ID``, else 0.
    :param joint_states_topic: sensor_msgs/JointState, any joint order (matched by name).
    :param imu_topic: sensor_msgs/Imu, orientation (x, y, z, w) as ROS sends it.
    :param position_command_topic: std_msgs/Float64MultiArray position targets.
    :param joint_command_topic: honeybadger_msgs/JointCommand.
    :param reset_topic: std_msgs/String reset requests (``"crouch"`` or ``"stand"``).
    :param truth_topic: nav_msgs/Odometry ground truth (only the twin publishes it).
    :param velocity_command_topic: geometry_msgs/Twist velocity commands for a running policy (read best effort, so
        any writer matches), into :attr:`~honeybadger_gym.real.transport.Transport.velocity_commands`.
    :param sensor_reliability: ``"best_effort"`` (matches any writer) or ``"reliable"``.
    :param match_timeout: how long :meth:`request_reset` waits for a listener it has not yet
        discovered (s); a real robot has none, so it gives up after this.
    :raises ValueError: on a bad domain id, topic name or reliability.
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
        match_timeout: float = 1.0,
    ) -> None:
        super().__init__()
        domain_id = resolve_domain_id(domain_id)
        if match_timeout < 0:
            raise ValueError(f"match_timeout must be >= 0, got {match_timeout}")
        reader_qos = sensor_reader_qos(sensor_reliability)
        names = {key: ros_topic_name(topic) for key, topic in (
            ("joint_states", joint_states_topic), ("imu", imu_topic), ("truth", truth_topic),
            ("position", position_command_topic), ("joint_command", joint_command_topic), ("reset", reset_topic),
            ("velocity_command", velocity_command_topic))}
        self.domain_id = domain_id
        self.topics = names
        self.match_timeout = float(match_timeout)

        self.sensor_reliability = sensor_reliability
        self.participant = domain_participant(domain_id)
        p = self.participant
        self._topics = [Topic(p, names["joint_states"], M.JointState), Topic(p, names["imu"], M.Imu),
                        Topic(p, names["truth"], M.Odometry), Topic(p, names["position"], M.Float64MultiArray),
                        Topic(p, names["joint_command"], M.JointCommand), Topic(p, names["reset"], M.String),
                        Topic(p, names["velocity_command"], M.Twist)]
        joint_topic, imu_topic_, truth_topic_, position_topic, command_topic, reset_topic_, twist_topic = self._topics
        self._readers = [DataReader(p, joint_topic, reader_qos), DataReader(p, imu_topic_, reader_qos),
                         DataReader(p, truth_topic_, reader_qos),
                         DataReader(p, twist_topic, sensor_reader_qos("best_effort"))]
        qos = command_qos()
        self._position_writer = DataWriter(p, position_topic, qos)
        self._command_writer = DataWriter(p, command_topic, qos)
        self._reset_writer = DataWriter(p, reset_topic_, qos)

        self._decoders = ((JointStateDecoder(), self.joints), (imu_reading, self.imu), (truth_reading, self.truth),
                          (velocity_command_reading, self.velocity_commands))
        self._waitset = WaitSet(p)
        any_state = SampleState.Any | ViewState.Any | InstanceState.Any
        self._conditions = [ReadCondition(reader, any_state) for reader in self._readers]
        for condition in self._conditions:
            self._waitset.attach(condition)
        self._wake = GuardCondition(p)
        self._waitset.attach(self._wake)
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name="dds-transport-receive", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ receiving (on the receive thread)
    def _receive(self) -> None:
        while not self._closed:
            self._waitset.wait(duration(milliseconds=200))
            if self._closed:
                break
            for reader, (decode, queue) in zip(self._readers, self._decoders):
                samples = reader.take(N=_TAKE_BATCH)
                if not samples:
                    continue
                received = time.monotonic()
                for sample in samples:
                    if not sample.sample_info.valid_data:
                        continue
                    try:
                        queue.put(decode(sample, received))
                    except ValueError as exc:  # a message we cannot use: check() raises it on the env's thread
                        self._fail(str(exc))
                    except Exception as exc:  # noqa: BLE001 - the receive thread must not die
                        self._fail(f"{type(exc).__name__} decoding a {type(sample).__name__}: {exc}")

    def _fail(self, message: str) -> None:
        if self.error is None:  # keep the first: later ones are usually its consequences
            self.error = message

    # ------------------------------------------------------------------ commands
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the DDS transport is closed")

    def send_positions(self, targets: np.ndarray) -> None:
        """Publish 12 position targets, canonical order (std_msgs/Float64MultiArray, flat layout).

        :param targets: joint targets (rad).
        :raises ValueError: if there are not 12 of them.
        """
        self._check_open()
        values = np.asarray(targets, dtype=float).ravel()
        if values.shape != (C.NUM_JOINTS,):
            raise ValueError(f"send_positions needs {C.NUM_JOINTS} targets, got {values.size}")
        self._position_writer.write(M.Float64MultiArray(data=values.tolist()))
        self.sent += 1

    def send_joint_command(self, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray,
                           kp: np.ndarray, kd: np.ndarray) -> None:
        """Publish a per-joint PD command (honeybadger_msgs/JointCommand), canonical order, with the joint names.

        :param position: position targets (rad).
        :param velocity: velocity targets (rad/s).
        :param effort: feed-forward torques (N m).
        :param kp: stiffness per joint (N m / rad).
        :param kd: damping per joint (N m s / rad).
        :raises ValueError: if an array does not hold 12 values.
        """
        self._check_open()
        arrays = {}
        for field, values in (("position", position), ("velocity", velocity), ("effort", effort), ("kp", kp),
                              ("kd", kd)):
            values = np.asarray(values, dtype=float).ravel()
            if values.shape != (C.NUM_JOINTS,):
                raise ValueError(f"send_joint_command needs {C.NUM_JOINTS} {field} values, got {values.size}")
            arrays[field] = values.tolist()
        self._command_writer.write(M.JointCommand(header=M.Header(stamp=M.time_now()), name=list(C.JOINT_NAMES),
                                                  **arrays))
        self.sent += 1

    def request_reset(self, pose: str = "crouch") -> None:
        """Ask the twin to put the robot back on the ground (std_msgs/String on the reset topic).

        If no reset listener has been discovered yet (a twin just started), waits up to
        ``match_timeout`` for one first, so the request is not lost to discovery.

        :param pose: ``"crouch"`` or ``"stand"``.
        :raises ValueError: on another pose.
        """
        self._check_open()
        if pose not in C.RESET_POSES:
            raise ValueError(f"unknown reset pose {pose!r}; choose one of {list(C.RESET_POSES)}")
        self.wait_for_subscribers(self.match_timeout, topics=("reset",))
        self._reset_writer.write(M.String(data=pose))

    def wait_for_subscribers(self, timeout: float,
                             topics: Sequence[str] = ("position", "joint_command", "reset")) -> bool:
        """Wait until command topics have a reader (DDS discovery takes a few ms to a few 100 ms).

        :param timeout: how long to wait (s).
        :param topics: which of ``"position"``, ``"joint_command"``, ``"reset"`` (a real robot has no
            reset listener, and may have no JointCommand one).
        :return: whether each has at least one matched reader.
        """
        writers = {"position": self._position_writer, "joint_command": self._command_writer,
                   "reset": self._reset_writer}
        unknown = set(topics) - set(writers)
        if unknown:
            raise ValueError(f"unknown command topic(s) {sorted(unknown)}; choose from {list(writers)}")
        deadline = time.monotonic() + timeout
        while True:
            if all(writers[topic].get_matched_subscriptions() for topic in topics):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)

    # ------------------------------------------------------------------ diagnosis
    def diagnose(self, streams: Sequence[str] = ("joint_states", "imu")) -> str | None:
        """What the DDS graph shows about sensor streams that deliver nothing: which middleware the other
        participants run, and, for each publication of those topics that did not match our reader, its type and its
        reliability, with what to do.

        :param streams: the silent streams (``"joint_states"``, ``"imu"``).
        :return: the diagnosis, or None if there is nothing to say.
        """
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication

        p = self.participant
        participants = [s for s in BuiltinDataReader(p, BuiltinTopicDcpsParticipant).read(N=256) if s.key != p.guid]
        if not participants:
            return (f"no other DDS participant is on domain {self.domain_id}: is the robot (or the twin) on this "
                    "domain (ROS_DOMAIN_ID), and CYCLONEDDS_URI set to the network interface that reaches it?")
        vendors = sorted({vendor_name(s.key) for s in participants})
        found = f"{len(participants)} other participant(s) on domain {self.domain_id} ({', '.join(vendors)})"
        publications = BuiltinDataReader(p, BuiltinTopicDcpsPublication).read(N=1024)
        readers = dict(zip(("joint_states", "imu"), self._readers))
        ours = {"joint_states": M.JointState.__idl_typename__.replace(".", "::"),
                "imu": M.Imu.__idl_typename__.replace(".", "::")}
        notes = []
        for stream in streams:
            reader, topic = readers[stream], self.topics[stream]
            matched = {reader.get_matched_publication_data(h).key for h in reader.get_matched_publications()}
            writers = [s for s in publications if s.topic_name == topic]
            if not writers:
                notes.append(f"none of them publishes {topic[2:]!r} (is the robot's topic named otherwise? see the "
                             f"{stream}_topic keyword)")
                continue
            for writer in writers:
                if writer.key in matched:
                    continue
                reliable = isinstance(writer.qos[Policy.Reliability], Policy.Reliability.Reliable)
                what = (f"{vendor_name(writer.participant_key)} publishes /{topic[3:]} as {writer.type_name} "
                        f"({'reliable' if reliable else 'best effort'}), which our reader did not match")
                if writer.type_name != ours[stream]:
                    what += f": its type is not {ours[stream]}"
                elif not reliable and self.sensor_reliability == "reliable":
                    what += (": a best-effort writer serves only best-effort readers; use "
                             "transport_kwargs={'sensor_reliability': 'best_effort'}")
                elif vendor_name(writer.participant_key) == DDS_VENDORS[(1, 15)]:
                    what += (": Cyclone DDS must ignore Fast DDS's type information; keep INTEROP_CONFIG in the "
                             "domain's configuration (honeybadger_gym.real.dds.domain_participant adds it unless the "
                             "domain was created before)")
                notes.append(what)
        return found + ("; " + "; ".join(notes) if notes else "")

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Stop the receive thread and delete the participant with all its readers and writers (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._wake.set(True)
        self._thread.join(timeout=2.0)
        delete_entities(self._waitset, *self._conditions, self._wake, *self._readers, self._position_writer,
                        self._command_writer, self._reset_writer, *self._topics, self.participant)

    def __enter__(self) -> DDSTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
