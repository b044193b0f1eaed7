"""The digital twin: the project's MuJoCo HoneyBadger served over ROS 2's DDS topics, in real time.

It stands where the robot stands in the ROS 2 graph, so the real-robot env, its transports and the
on-robot runner can be exercised without the robot::

    python -m honeybadger_gym.twin --domain-id 42   # DDS on loopback unless CYCLONEDDS_URI says otherwise

What it does, and what the robot does the same way:

- Physics at :data:`~honeybadger_gym.constants.DRIVE_RATE` (1 ms steps) of the shipped scene
  (:data:`~honeybadger_gym.constants.SCENE_XML`). At every step the drives' PD law
  tau = clip(kp (q* - q) + kd (dq* - dq) + effort, +-TORQUE_LIMIT) runs inside ``mj_step`` (the
  MJCF's torque motors become affine actuators whose gains are set per joint from the command), so
  the physics costs no Python per step.
- Commands: std_msgs/Float64MultiArray on the position-command topic (12 targets, canonical order;
  kp = KP, kd = KD, dq* = 0, no feed-forward) or honeybadger_msgs/JointCommand (per joint, matched
  by name). A command that is not 12 finite values (or, for JointCommand, lacks a joint or has a
  negative gain) is ignored and counted. The newest command is picked up once per sensor period.
- Damping (kp = 0, kd = DAMPING_KD) at start, after a reset, and by itself when no command came for
  COMMAND_TIMEOUT, as the robot's drives do.
- Publishes at ``--sensor-rate``: sensor_msgs/JointState (position, velocity, effort; the joint
  names in ``--joint-order``), sensor_msgs/Imu (orientation = the true trunk orientation, as the
  VN-100's AHRS gives it; gyro and accelerometer from the MJCF's IMU sensors), both with the robot's
  sensor noise under ``--noise robot``, stamped with the system clock; and the truth the robot lacks,
  nav_msgs/Odometry (world pose, body-frame twist). The mode ("damping", "position",
  "joint_command") goes out on change and a JSON status (counters) at 10 Hz, both kept for late
  readers.
- Resets on std_msgs/String requests: ``"crouch"`` (legs folded, settled in damping: trunk upright,
  resting low) or ``"stand"`` (the home keyframe), then damping until the next command.
- Real time on the monotonic clock with absolute deadlines (no drift); when late it catches up
  without sleeping and counts the lag (re-anchoring after a stall of more than a second).

Cyclone DDS must be pinned to the loopback interface for tests and local runs: the twin is started
with the package's ``assets/cyclonedds-loopback.xml`` (by :func:`main` and :func:`start_twin_process`);
a ``CYCLONEDDS_URI`` already in the environment is kept.

Measured (2-core machine, a trainer on the other core): see the README's real-robot section.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.locomotion import rotate_to_body
from honeybadger_gym.real import messages as M
from honeybadger_gym.real.dds import (
    command_qos,
    delete_entities,
    domain_participant,
    latched_qos,
    resolve_domain_id,
    ros_topic_name,
    sensor_writer_qos,
)
from honeybadger_gym.real.transport import canonical_order

NOISE = ("robot", "none")
JOINT_ORDERS = ("canonical", "reversed", "shuffled")
MODES = ("damping", "position", "joint_command")
#: The line the twin prints on stdout once it publishes.
READY_LINE = "twin ready domain={domain_id}"
#: How often the status (counters) goes out (Hz).
STATUS_RATE = 10.0
#: Late by more than this, the clock re-anchors instead of catching up (s).
MAX_CATCH_UP = 1.0
#: The package's Cyclone DDS configuration that keeps all traffic on the loopback interface.
LOOPBACK_CONFIG = Path(__file__).resolve().parent / "assets" / "cyclonedds-loopback.xml"


class Twin:
    """The simulated robot behind the ROS 2 topics (see the module docstring).

    :param domain_id: the DDS domain; None takes ``ROS_DOMAIN_ID``, else 0 (as every ROS 2 node).
    :param noise: ``"robot"`` (the robot's sensor noise on joints, gyro and accelerometer) or ``"none"``.
    :param seed: seeds the noise and the shuffled joint order.
    :param sensor_rate: publishing rate (Hz); DRIVE_RATE / sensor_rate must be whole.
    :param pose: the start pose, ``"crouch"`` or ``"stand"``.
    :param joint_order: the order of the joints in the published JointState: ``"canonical"``,
        ``"reversed"`` or ``"shuffled"`` (a fixed random order; readers must match by name).
    :param topics: topic overrides, by key: ``joint_states``, ``imu``, ``truth``, ``position_command``,
        ``joint_command``, ``reset``, ``mode``, ``status``.
    :param xml_file: the scene MJCF (default: the shipped one).
    :raises ValueError: on a bad keyword.
    """

    def __init__(
        self,
        domain_id: int | None = None,
        *,
        noise: str = "robot",
        seed: int = 0,
        sensor_rate: float = C.SENSOR_RATE,
        pose: str = "stand",
        joint_order: str = "canonical",
        topics: dict[str, str] | None = None,
        xml_file: str | None = None,
    ) -> None:
        if noise not in NOISE:
            raise ValueError(f"unknown noise {noise!r}; choose one of {list(NOISE)}")
        if pose not in C.RESET_POSES:
            raise ValueError(f"unknown pose {pose!r}; choose one of {list(C.RESET_POSES)}")
        if joint_order not in JOINT_ORDERS:
            raise ValueError(f"unknown joint_order {joint_order!r}; choose one of {list(JOINT_ORDERS)}")
        domain_id = resolve_domain_id(domain_id)
        steps = C.DRIVE_RATE / sensor_rate if sensor_rate > 0 else 0.0
        if steps < 1 or abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"sensor_rate must divide the drive rate {C.DRIVE_RATE:g} Hz into whole steps, "
                             f"got {sensor_rate:g} Hz")
        self.domain_id = domain_id
        self.noise = noise
        self.period = 1.0 / sensor_rate
        self.steps_per_period = int(round(steps))
        self.rng = np.random.default_rng(seed)

        # ---- physics: the shipped scene at 1 ms, motors turned into the drives' PD law
        self.model = mujoco.MjModel.from_xml_path(str(xml_file or C.SCENE_XML))
        m = self.model
        m.opt.timestep = 1.0 / C.DRIVE_RATE
        joints = tuple(m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu))
        if joints != C.JOINT_NAMES:
            raise ValueError(f"the MJCF's motors drive {joints}, not the canonical {C.JOINT_NAMES}")
        m.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
        m.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_AFFINE
        m.actuator_ctrllimited[:] = 1
        m.actuator_ctrlrange[:] = np.stack([C.JOINT_LOWER, C.JOINT_UPPER], axis=1)
        m.actuator_forcelimited[:] = 1
        m.actuator_forcerange[:] = (-C.TORQUE_LIMIT, C.TORQUE_LIMIT)
        self.data = mujoco.MjData(m)
        self._gyro = self._sensor_slice("imu_gyro")
        self._acc = self._sensor_slice("imu_acc")
        self._home_key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        self._crouch_state = self._settled_crouch()
        self._noise_std = np.concatenate([
            np.full(C.NUM_JOINTS, C.NOISE_JOINT_POS), np.full(C.NUM_JOINTS, C.NOISE_JOINT_VEL),
            np.full(C.NUM_JOINTS, C.NOISE_JOINT_TORQUE), np.full(3, C.NOISE_GYRO), np.full(3, C.NOISE_ACCELEROMETER)])

        # ---- published joint order
        order = np.arange(C.NUM_JOINTS)
        if joint_order == "reversed":
            order = order[::-1].copy()
        elif joint_order == "shuffled":
            order = self.rng.permutation(C.NUM_JOINTS)
        self._published_order = order
        self._published_names = [C.JOINT_NAMES[i] for i in order]

        # ---- counters and mode
        self.mode = "damping"
        self.counts = {"position_commands": 0, "joint_commands": 0, "rejected_commands": 0, "resets": 0,
                       "rejected_resets": 0, "published": 0, "lag_periods": 0, "resyncs": 0, "timeouts": 0}
        self.max_lag = 0.0
        self.last_rejection = ""
        self._last_command = -math.inf
        self._stop = False

        # ---- DDS
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        names = {"joint_states": C.TOPIC_JOINT_STATES, "imu": C.TOPIC_IMU, "truth": C.TOPIC_TRUTH,
                 "position_command": C.TOPIC_POSITION_COMMAND, "joint_command": C.TOPIC_JOINT_COMMAND,
                 "reset": C.TOPIC_RESET, "mode": C.TOPIC_MODE, "status": C.TOPIC_STATUS}
        unknown = set(topics or {}) - set(names)
        if unknown:
            raise ValueError(f"unknown topic key(s) {sorted(unknown)}; valid: {sorted(names)}")
        names.update(topics or {})
        dds = {key: ros_topic_name(name) for key, name in names.items()}
        self.participant = domain_participant(domain_id)
        p = self.participant
        types = {"joint_states": M.JointState, "imu": M.Imu, "truth": M.Odometry,
                 "position_command": M.Float64MultiArray, "joint_command": M.JointCommand, "reset": M.String,
                 "mode": M.String, "status": M.String}
        self._topics = {key: Topic(p, dds[key], types[key]) for key in names}
        sensor_qos, commands, latched = sensor_writer_qos(), command_qos(), latched_qos()
        self._writers = {key: DataWriter(p, self._topics[key], sensor_qos) for key in ("joint_states", "imu", "truth")}
        self._writers.update({key: DataWriter(p, self._topics[key], latched) for key in ("mode", "status")})
        self._readers = {key: DataReader(p, self._topics[key], commands)
                         for key in ("position_command", "joint_command", "reset")}

        self.reset(pose)

    # ------------------------------------------------------------------ model helpers
    def _sensor_slice(self, name: str) -> slice:
        sensor = self.model.sensor(name)
        return slice(int(sensor.adr[0]), int(sensor.adr[0] + sensor.dim[0]))

    def _set_drives(self, kp: np.ndarray | float, kd: np.ndarray | float, feed_forward: np.ndarray | float,
                    target: np.ndarray | None) -> None:
        """The drives' PD law as MuJoCo's affine actuator: force = kp ctrl + b0 - kp q - kd dq, b0 = kd dq* + effort."""
        m = self.model
        m.actuator_gainprm[:, 0] = kp
        m.actuator_biasprm[:, 0] = feed_forward
        m.actuator_biasprm[:, 1] = -np.asarray(kp)
        m.actuator_biasprm[:, 2] = -np.asarray(kd)
        if target is not None:
            self.data.ctrl[:] = target

    def _damp(self) -> None:
        self._set_drives(0.0, C.DAMPING_KD, 0.0, None)

    def _settled_crouch(self) -> tuple[np.ndarray, np.ndarray]:
        """The crouch's rest state: legs folded, the robot lowered to just above the floor, settled in damping."""
        m, d = self.model, self.data
        low, high = 0.0, 1.0
        for _ in range(30):  # the lowest trunk height at which nothing touches the floor yet
            mid = 0.5 * (low + high)
            mujoco.mj_resetData(m, d)
            d.qpos[2], d.qpos[7:] = mid, C.CROUCH_JOINT_POS
            mujoco.mj_forward(m, d)
            low, high = (mid, high) if d.ncon else (low, mid)
        mujoco.mj_resetData(m, d)
        d.qpos[2], d.qpos[7:] = high, C.CROUCH_JOINT_POS
        d.ctrl[:] = C.CROUCH_JOINT_POS
        self._damp()
        mujoco.mj_step(m, d, nstep=int(round(C.CROUCH_SETTLE_TIME * C.DRIVE_RATE)))
        qpos = d.qpos.copy()
        qpos[:2] = 0.0
        return qpos, np.zeros(m.nv)

    # ------------------------------------------------------------------ state changes
    def reset(self, pose: str) -> None:
        """Teleport to a pose, at rest, in damping until the next command.

        :param pose: ``"crouch"`` or ``"stand"``.
        """
        m, d = self.model, self.data
        if pose == "stand":
            mujoco.mj_resetDataKeyframe(m, d, self._home_key)
        else:
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = self._crouch_state
        d.ctrl[:] = d.qpos[7:]
        self._damp()
        mujoco.mj_forward(m, d)
        self._last_command = -math.inf
        self._set_mode("damping")

    def _set_mode(self, mode: str) -> None:
        changed = mode != self.mode
        self.mode = mode
        if changed and hasattr(self, "_writers"):
            self._writers["mode"].write(M.String(data=mode))

    def _reject(self, why: str) -> None:
        self.counts["rejected_commands"] += 1
        self.last_rejection = why

    def _on_position_command(self, msg: M.Float64MultiArray) -> bool:
        q = np.asarray(msg.data, dtype=float)
        if q.shape != (C.NUM_JOINTS,) or not np.isfinite(q).all():
            self._reject(f"position command of {q.size} values, finite: {bool(np.isfinite(q).all())}")
            return False
        self._set_drives(C.KP, C.KD, 0.0, q)
        self.counts["position_commands"] += 1
        self._set_mode("position")
        return True

    def _on_joint_command(self, msg: M.JointCommand) -> bool:
        try:
            order = canonical_order(msg.name)
        except ValueError as exc:
            self._reject(str(exc))
            return False
        fields = {}
        for name in ("position", "velocity", "effort", "kp", "kd"):
            values = np.asarray(getattr(msg, name), dtype=float)
            if values.shape != (len(msg.name),) or not np.isfinite(values).all():
                self._reject(f"joint command's {name}: {values.size} values for {len(msg.name)} names, or not finite")
                return False
            fields[name] = values[order]
        if (fields["kp"] < 0).any() or (fields["kd"] < 0).any():
            self._reject("joint command with a negative gain")
            return False
        self._set_drives(fields["kp"], fields["kd"], fields["kd"] * fields["velocity"] + fields["effort"],
                         fields["position"])
        self.counts["joint_commands"] += 1
        self._set_mode("joint_command")
        return True

    def poll(self, now: float) -> None:
        """Apply the newest command and any reset request; fall back to damping after COMMAND_TIMEOUT.

        :param now: ``time.monotonic()`` (s).
        """
        readers = self._readers
        for key, apply in (("position_command", self._on_position_command),
                           ("joint_command", self._on_joint_command)):
            for msg in readers[key].take(N=8):
                if msg.sample_info.valid_data and apply(msg):
                    self._last_command = now
        for msg in readers["reset"].take(N=8):
            if not msg.sample_info.valid_data:
                continue
            if msg.data in C.RESET_POSES:
                self.reset(msg.data)
                self.counts["resets"] += 1
            else:
                self.counts["rejected_resets"] += 1
        if self.mode != "damping" and now - self._last_command > C.COMMAND_TIMEOUT:
            self._damp()
            self.counts["timeouts"] += 1
            self._set_mode("damping")

    # ------------------------------------------------------------------ publishing
    def publish(self) -> None:
        """Publish one JointState, Imu and Odometry from the current state (brought up to date first).

        They are encoded by :class:`~honeybadger_gym.real.messages.CdrWriter` (the same bytes as the
        message types' ``serialize()``, about 8 times faster: the twin's largest cost otherwise).
        """
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)  # mj_step leaves the sensors one step behind qpos
        n = C.NUM_JOINTS
        q, dq, tau = d.qpos[7:], d.qvel[6:], d.actuator_force
        gyro, acc = d.sensordata[self._gyro], d.sensordata[self._acc]
        if self.noise == "robot":
            noise = self.rng.normal(0.0, self._noise_std)
            q, dq, tau = q + noise[:n], dq + noise[n:2 * n], tau + noise[2 * n:3 * n]
            gyro, acc = gyro + noise[3 * n:3 * n + 3], acc + noise[3 * n + 3:]
        order = self._published_order
        quat = d.qpos[3:7]
        orientation = quat[[1, 2, 3, 0]]  # ROS's (x, y, z, w)
        velocity = rotate_to_body(*quat.tolist(), *d.qvel[:3].tolist())
        stamp = M.time_now()
        writers = self._writers
        M.write_encoded(writers["joint_states"], M.encode_joint_state(
            stamp, self._published_names, q[order], dq[order], tau[order]))
        M.write_encoded(writers["imu"], M.encode_imu(stamp, C.IMU_SITE, orientation, gyro, acc))
        M.write_encoded(writers["truth"], M.encode_odometry(
            stamp, "world", C.TRUNK_BODY, d.qpos[:3], orientation, velocity, d.qvel[3:6]))
        self.counts["published"] += 1

    def status(self) -> dict:
        """:return: the mode and the counters (what the status topic carries)."""
        return {"mode": self.mode, **self.counts, "max_lag_ms": round(self.max_lag * 1e3, 3),
                "last_rejection": self.last_rejection, "sim_time": round(self.data.time, 3)}

    # ------------------------------------------------------------------ the loop
    def stop(self) -> None:
        """Ask :meth:`run` to return after the current period (safe from a signal handler)."""
        self._stop = True

    def run(self, duration: float | None = None, on_ready: object = None) -> dict:
        """Run in real time until :meth:`stop` (or ``duration`` seconds).

        :param duration: how long to run (s); None runs until stopped.
        :param on_ready: called with no argument once the first sensor messages are out.
        :return: :meth:`status` with the measured rates and CPU use.
        """
        m, d = self.model, self.data
        status_every = max(1, int(round(1.0 / (STATUS_RATE * self.period))))
        self._writers["mode"].write(M.String(data=self.mode))
        start_wall, start_cpu = time.monotonic(), time.process_time()
        anchor, k = start_wall, 0
        while not self._stop:
            now = time.monotonic()
            self.poll(now)
            mujoco.mj_step(m, d, nstep=self.steps_per_period)
            self.publish()
            k += 1
            if k == 1 and on_ready is not None:
                on_ready()
            if k % status_every == 0:
                self._writers["status"].write(M.String(data=json.dumps(self.status())))
            if duration is not None and k * self.period >= duration:
                break
            deadline = anchor + k * self.period
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
            elif now - deadline > MAX_CATCH_UP:  # a stall (suspended, swapped): start the clock again
                self.counts["resyncs"] += 1
                anchor = now - k * self.period
            elif now > deadline + 1e-4:  # behind: no sleep until caught up
                self.counts["lag_periods"] += 1
                self.max_lag = max(self.max_lag, now - deadline)
        wall = time.monotonic() - start_wall
        summary = self.status()
        summary.update(wall_time=round(wall, 3), periods=k, sensor_rate_hz=round(k / wall, 1) if wall > 0 else 0.0,
                       cpu_fraction=round((time.process_time() - start_cpu) / wall, 4) if wall > 0 else 0.0)
        return summary

    def close(self) -> None:
        """Leave the DDS domain (idempotent)."""
        if getattr(self, "participant", None) is None:
            return
        delete_entities(*self._readers.values(), *self._writers.values(), *self._topics.values(), self.participant)
        self.participant = None


# ---------------------------------------------------------------------- starting it from Python
def loopback_config_uri() -> str:
    """:return: ``file://`` URI of the package's loopback-only Cyclone DDS configuration.
    :raises FileNotFoundError: if the package's copy is missing (then set ``CYCLONEDDS_URI``).
    """
    if not LOOPBACK_CONFIG.is_file():
        raise FileNotFoundError(f"{LOOPBACK_CONFIG} is missing (a broken install?): set "
                                "CYCLONEDDS_URI to a Cyclone DDS configuration that stays on the loopback interface")
    return LOOPBACK_CONFIG.as_uri()


def twin_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment a twin subprocess gets: ``CYCLONEDDS_URI`` (kept if set, else the loopback
    configuration), one OpenMP thread, and this package first on ``PYTHONPATH`` so the child runs the
    same code as the caller.

    :param base: the environment to start from (default: ``os.environ``).
    :return: the new environment.
    """
    env = dict(os.environ if base is None else base)
    if not env.get("CYCLONEDDS_URI"):
        env["CYCLONEDDS_URI"] = loopback_config_uri()
    env.setdefault("OMP_NUM_THREADS", "1")
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([root, *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]])
    return env


def twin_stderr(process: subprocess.Popen) -> str:
    """:param process: a twin started by :func:`start_twin_process`.
    :return: what it wrote to stderr so far (its summary line once it has exited).
    """
    log = getattr(process, "twin_stderr", None)
    if log is None:
        return ""
    log.flush()
    log.seek(0)
    return log.read().decode(errors="replace")


def start_twin_process(
    domain_id: int,
    *,
    noise: str = "robot",
    pose: str = "stand",
    joint_order: str = "canonical",
    seed: int = 0,
    extra_args: Sequence[str] = (),
    timeout: float = 20.0,
) -> subprocess.Popen:
    """Start ``python -m honeybadger_gym.twin`` and wait until it publishes.

    The child's stderr goes to a temporary file (read it with :func:`twin_stderr`); its stdout is
    read only for the ready line. Stop it with :func:`stop_twin` (or use :func:`running_twin`).

    :param domain_id: the DDS domain.
    :param noise: ``"robot"`` or ``"none"``.
    :param pose: start pose, ``"crouch"`` or ``"stand"``.
    :param joint_order: ``"canonical"``, ``"reversed"`` or ``"shuffled"``.
    :param seed: the twin's seed.
    :param extra_args: more command-line arguments (``--sensor-rate``, topic overrides, ...).
    :param timeout: how long to wait for the ready line (s).
    :return: the running process.
    :raises RuntimeError: with the twin's stderr if it exits or is not ready in time (it is killed then).
    """
    command = [sys.executable, "-m", "honeybadger_gym.twin", "--domain-id", str(domain_id), "--noise", noise,
               "--pose", pose, "--joint-order", joint_order, "--seed", str(seed), *extra_args]
    log = tempfile.TemporaryFile()
    # The twin stops when its stdin closes: when this process ends, however it ends, no twin is orphaned.
    process = subprocess.Popen([*command, "--exit-on-stdin-eof"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=log, env=twin_environment(), bufsize=0)
    process.twin_stderr = log
    ready = READY_LINE.format(domain_id=domain_id).encode()
    received = b""
    deadline = time.monotonic() + timeout
    try:
        while ready not in received:
            left = deadline - time.monotonic()
            if left <= 0 or process.poll() is not None:
                why = f"exited with code {process.returncode}" if left > 0 else f"was not ready after {timeout:g} s"
                raise RuntimeError(f"the twin {why}")
            readable, _, _ = select.select([process.stdout], [], [], min(left, 0.1))
            if readable:
                chunk = os.read(process.stdout.fileno(), 4096)
                if not chunk:  # stdout closed: it is exiting
                    process.wait(timeout=max(0.1, deadline - time.monotonic()))
                received += chunk
    except BaseException as exc:  # never leave a twin behind, whatever interrupted the wait
        stop_twin(process, timeout=1.0)
        if isinstance(exc, RuntimeError):
            raise RuntimeError(f"{exc}; stderr:\n{twin_stderr(process)}") from None
        raise
    return process


def stop_twin(process: subprocess.Popen, timeout: float = 2.0) -> int | None:
    """SIGTERM a twin, wait for it, SIGKILL it if it does not exit in time.

    :param process: the twin.
    :param timeout: how long to wait after SIGTERM (s).
    :return: its exit code.
    """
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    for pipe in (process.stdin, process.stdout):
        if pipe is not None:
            pipe.close()
    return process.returncode


@contextlib.contextmanager
def running_twin(domain_id: int, **kwargs: object) -> Iterator[subprocess.Popen]:
    """A twin for the length of a ``with`` block, stopped after it (even when the block raises).

    :param domain_id: the DDS domain.
    :param kwargs: keywords of :func:`start_twin_process`.
    :return: the running process.
    """
    process = start_twin_process(domain_id, **kwargs)
    try:
        yield process
    finally:
        stop_twin(process)


# ---------------------------------------------------------------------- command line
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """:param argv: the arguments (default: ``sys.argv[1:]``).
    :return: the parsed command line.
    """
    parser = argparse.ArgumentParser(prog="python -m honeybadger_gym.twin", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--domain-id", type=int, default=None,
                        help="DDS domain (default: ROS_DOMAIN_ID, else 0, as every ROS 2 node)")
    parser.add_argument("--noise", choices=NOISE, default="robot", help="sensor noise")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise and the shuffled order")
    parser.add_argument("--sensor-rate", type=float, default=C.SENSOR_RATE, help="publishing rate (Hz)")
    parser.add_argument("--pose", choices=C.RESET_POSES, default="stand", help="start pose")
    parser.add_argument("--joint-order", choices=JOINT_ORDERS, default="canonical",
                        help="joint order of the published JointState")
    parser.add_argument("--duration", type=float, default=None, help="stop after this long (s)")
    parser.add_argument("--exit-on-stdin-eof", action="store_true",
                        help="stop when stdin closes (start_twin_process uses it: the twin ends with its parent)")
    defaults = {"joint_states": C.TOPIC_JOINT_STATES, "imu": C.TOPIC_IMU, "truth": C.TOPIC_TRUTH,
                "position_command": C.TOPIC_POSITION_COMMAND, "joint_command": C.TOPIC_JOINT_COMMAND,
                "reset": C.TOPIC_RESET, "mode": C.TOPIC_MODE, "status": C.TOPIC_STATUS}
    for key, default in defaults.items():
        parser.add_argument(f"--{key.replace('_', '-')}-topic", dest=f"topic_{key}", default=default,
                            help=f"the {key.replace('_', ' ')} topic")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the twin from the command line; prints the ready line on stdout and a JSON summary on stderr.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    :return: the exit code.
    """
    args = parse_args(argv)
    # A rehearsal tool: unless told otherwise, DDS stays on the loopback interface (never multicasts on
    # the network). Cyclone DDS reads the variable when the first participant is created, below.
    os.environ.setdefault("CYCLONEDDS_URI", loopback_config_uri())
    topics = {key[len("topic_"):]: value for key, value in vars(args).items() if key.startswith("topic_")}
    twin = Twin(args.domain_id, noise=args.noise, seed=args.seed, sensor_rate=args.sensor_rate, pose=args.pose,
                joint_order=args.joint_order, topics=topics)
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: twin.stop())
    if args.exit_on_stdin_eof:
        def watch_stdin() -> None:
            sys.stdin.buffer.read()  # returns at end of file: the parent closed the pipe or died
            twin.stop()

        threading.Thread(target=watch_stdin, name="twin-stdin-watch", daemon=True).start()

    def ready() -> None:
        print(READY_LINE.format(domain_id=twin.domain_id), flush=True)

    try:
        summary = twin.run(args.duration, on_ready=ready)
    finally:
        twin.close()
    print(json.dumps(summary), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    code = main()
    # Everything is closed and flushed: skip the interpreter's teardown of mujoco, gymnasium and
    # cyclonedds (about 0.3 s), so a SIGTERM ends the twin within the 0.2 s a runner waits.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
