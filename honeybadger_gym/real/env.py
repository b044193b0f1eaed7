"""The real HoneyBadger over ROS 2: the same task as in simulation, on the robot.

Only reading the state and sending the command differ from :class:`~honeybadger_gym.sim.HoneyBadgerSimEnv`:
the observation, reward, falls, filters, CPG, IK and the joint-limit safety are
:class:`~honeybadger_gym.locomotion.LocomotionCore`'s, and the trunk velocity comes from the same
:class:`~honeybadger_gym.estimation.VelocityEstimator` the sim envs offer with ``velocity_source="estimated"``.

One ``step()``: check the action (a NaN never leaves the env), send the joint targets, wait for the
next tick of the 40 Hz clock (:class:`~honeybadger_gym.real.clock.Ticker`), take the newest
readings, run the estimator over every IMU sample since the last tick, then observation, reward,
fall and safety. A fall or a safety trigger sends the motors to damping and ends the episode.
``reset()`` hands the robot to the operator (:mod:`honeybadger_gym.real.operator`), stands it up
by interpolating the joint targets to the nominal pose, and starts the clock.
"""

from __future__ import annotations

import inspect
import math
import threading
import time
import warnings
from collections.abc import Mapping, Sequence
from contextlib import contextmanager, suppress
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from honeybadger_gym import constants as C
from honeybadger_gym.estimation import VelocityEstimator
from honeybadger_gym.kinematics import HoneyBadgerKinematics
from honeybadger_gym.locomotion import CommandRelabeling, LocomotionCore, MirrorMaps, RobotState, make_controller
from honeybadger_gym.real import TRANSPORTS, make_transport  # noqa: F401  (one factory; both re-exported here)
from honeybadger_gym.real.clock import Ticker
from honeybadger_gym.real.operator import Operator, make_operator
from honeybadger_gym.real.readings import StreamRate, unit_quaternion
from honeybadger_gym.real.transport import ImuReading, JointReading, Transport
from honeybadger_gym.tasks import Task
from honeybadger_gym.validation import check_number

COMMAND_MODES = ("position", "pd")


class HoneyBadgerRealEnv(gym.Env):
    """The HoneyBadger 4.0 on the real robot (or its digital twin), over ROS 2.

    Registered as ``HoneyBadger-Real-{TrackX,MaxX,TrackXY}-{JTP,CPG}-v0`` (20 s episodes: 800 steps
    at 40 Hz). Observation and action spaces are the sim envs'.

    ``info`` carries what the sim envs' does (``reward_terms``, ``fell``, ``fall_cause``,
    ``safety_trigger``, ``command``, ``velocity`` (here the estimate), ``action_rate``), plus
    ``timing`` (``period``, ``busy``, ``late``, ``overrun``, ``overruns``, ``skipped``, ``ticks``, and
    ``env_time``: the time spent inside ``step()``), ``targets`` (the joint targets sent), ``sensor_rate``
    (readings per second of ``joint_states`` and ``imu`` over the last
    :data:`~honeybadger_gym.constants.SENSOR_RATE_WINDOW`; None until measured) and, when
    the twin publishes its truth, ``true_velocity``. The reset info has ``operator_intervention``.

    Safety (each ends the episode, sends the motors to damping and is named in
    ``info["safety_trigger"]``): ``"nan"`` (a non-finite reading), ``"joint_limit:<joint>"`` (within
    ``joint_limit_margin`` of a limit), ``"tilt"``, ``"angular_speed"``, ``"torque:<joint>"``,
    ``"stale_state:joint_states"`` / ``"stale_state:imu"`` (nothing new for ``stale_timeout``, and still nothing
    ``stale_grace`` later), ``"quaternion_norm"`` (an orientation whose norm is off 1 by more than
    :data:`~honeybadger_gym.constants.QUATERNION_NORM_TOLERANCE`; within it, it is renormalised),
    ``"sensor_rate:joint_states"`` / ``"sensor_rate:imu"`` (a stream slower than ``min_sensor_rate``). A step that
    ends on one of these without a valid reading (every one but the joint limit, tilt, speed and torque) returns a
    zero observation and reward with ``info["observation_valid"] = False``: learn nothing from it (an on-robot
    session does not store it). A transport error (a message that cannot be decoded: a joint missing or named twice,
    fields of the wrong length) damps the motors, then raises; the next :meth:`reset` works once the robot sends good
    messages again.

    Every gain, timeout and coefficient is checked at construction, before anything is sent: a value that is not a
    finite number in its documented range is a ValueError naming the keyword.

    :param task: ``"track_x"``, ``"max_x"`` or ``"track_xy"``.
    :param control: ``"jtp"`` or ``"cpg"``.
    :param transport: ``"dds"``, ``"ros2"`` or a :class:`~honeybadger_gym.real.transport.Transport`.
    :param transport_kwargs: the backend's keywords (``domain_id``, topics, QoS).
    :param command_mode: ``"position"`` (Float64MultiArray of targets: the drives use their own gains)
        or ``"pd"`` (JointCommand with ``kp`` and ``kd`` per joint).
    :param operator: ``"console"`` (a person presses Enter), ``"auto"`` (a reset request to the twin)
        or a callable ``operator(env, reason)``.
    :param target_velocity: v-bar (m/s).
    :param command_range: TrackXY's range of v_x and v_y (m/s).
    :param curriculum: TrackXY: the omnidirectional curriculum.
    :param curriculum_kwargs: keywords of :class:`~honeybadger_gym.tasks.OmniCurriculum`.
    :param control_frequency: the policy frequency (Hz).
    :param kp: stiffness sent in ``"pd"`` mode and used for the stand-up (N m / rad), above 0 and within
        :data:`~honeybadger_gym.constants.KP_RANGE`.
    :param kd: damping sent in ``"pd"`` mode (N m s / rad), in :data:`~honeybadger_gym.constants.KD_RANGE`.
    :param damping_kd: the damping mode's gain (N m s / rad), in :data:`~honeybadger_gym.constants.DAMPING_KD_RANGE`.
    :param action_filter: ``"one_euro"``, ``"low_pass"`` or ``"none"``.
    :param action_filter_kwargs: the filter's keywords, as the simulated env's (``start="zero"`` smooths the first
        actions of an episode from the standing pose).
    :param jtp_action_scale: JTP's phi per leg joint (rad).
    :param cpg_frequency: the trot's frequency (Hz; the paper's robot used 1.75).
    :param cpg_foot_height: the trot's maximum foot height h (m).
    :param cpg_offset_bound: the CPG action's offset box, (x, y, z) per foot (m), or (j0, j1, j2) per leg (rad)
        with ``cpg_offset_space="joint"``; None takes the task's, as in simulation.
    :param cpg_phase_observation: how the CPG's clock is observed (``"phase"`` or ``"sin_cos"``), as in simulation.
    :param cpg_offset_space: where the CPG's offsets act (``"cartesian"`` or ``"joint"``), as in simulation.
    :param estimator_kwargs: keywords of :class:`~honeybadger_gym.estimation.VelocityEstimator`.
    :param observation_scales: per-block observation scales.
    :param reward_scale: multiplies the reward before its max(., 0) clip.
    :param yaw_coefficient: c_yaw; None takes the task's figure.
    :param track_xy_reward: TrackXY's task term: ``"paper"`` (r_track-xy, the default) or ``"release"`` (the
        released experiments' 1 - ||v - command|| / 0.5, clipped to [0, 1]:
        :func:`~honeybadger_gym.rewards.track_xy_error`).
    :param yaw_rate_window: 0 (the paper's): r_yaw charges each step's ``|omega_z|``; above 0 (s, not the
        paper's): the ``|mean omega_z|`` of the episode's last ``yaw_rate_window`` seconds, as in the sim env.
    :param action_gain: the action is multiplied by this and clipped to [-1, 1] before the controller
        sees it (1, the default: the released experiments'; see
        :class:`~honeybadger_gym.locomotion.LocomotionCore`).
    :param upright_coefficient: c_up.
    :param energy_coefficient: c_e.
    :param fall_tilt: roll or pitch beyond this is a fall (rad).
    :param fall_angular_speed: trunk angular speed above this is a fall (rad/s).
    :param joint_limit_margin: the safety margin to the joint limits (rad).
    :param safety_tilt: roll or pitch beyond this is a safety trigger (rad).
    :param safety_angular_speed: angular speed beyond this is a safety trigger (rad/s).
    :param safety_torque: a measured torque beyond this is a safety trigger (N m).
    :param stale_timeout: a sensor stream silent for this long is a safety trigger (s), in
        :data:`~honeybadger_gym.constants.STALE_STATE_TIMEOUT_RANGE`.
    :param stale_grace: how much longer a stream found stale may take to deliver before it counts as stale (s, 0 to
        0.1): a process (or a machine) that wakes up late finds its newest reading old although the next is a few ms
        away.
    :param min_sensor_rate: a sensor stream slower than this over the last
        :data:`~honeybadger_gym.constants.SENSOR_RATE_WINDOW` is a safety trigger (Hz, 0 to
        :data:`~honeybadger_gym.constants.SENSOR_RATE`; 0 switches the check off): a slow stream makes the policy see
        the same reading over several ticks.
    :param state_timeout: how long ``reset()`` waits for the robot's first readings (s, above 0).
    :param stand_up_duration: the stand-up's interpolation time (s, 0 to 10).
    :param settle_duration: how long the nominal pose is held after standing up (s, 0 to 10).
    :param stand_up_attempts: stand-ups tried (each after the operator) before ``reset()`` gives up (at least 1).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: str = "track_x",
        control: str = "jtp",
        transport: str | Transport = "dds",
        transport_kwargs: dict[str, Any] | None = None,
        command_mode: str = "position",
        operator: str | Operator = "console",
        target_velocity: float = C.TARGET_VELOCITY,
        command_range: tuple[float, float] = C.OMNI_VELOCITY_RANGE,
        curriculum: bool = False,
        curriculum_kwargs: dict[str, Any] | None = None,
        control_frequency: float = C.CONTROL_FREQUENCY,
        kp: float = C.KP,
        kd: float = C.KD,
        damping_kd: float = C.DAMPING_KD,
        action_filter: str = "one_euro",
        action_filter_kwargs: dict[str, float | str] | None = None,
        jtp_action_scale: Sequence[float] = C.JTP_ACTION_SCALE,
        cpg_frequency: float = C.CPG_FREQUENCY_ROBOT,
        cpg_foot_height: float = C.CPG_FOOT_HEIGHT,
        cpg_offset_bound: Sequence[float] | None = None,
        cpg_phase_observation: str = "phase",
        cpg_offset_space: str = "cartesian",
        estimator_kwargs: dict[str, Any] | None = None,
        observation_scales: Mapping[str, float] | None = None,
        reward_scale: float = 1.0,
        yaw_coefficient: float | None = None,
        track_xy_reward: str = "paper",
        yaw_rate_window: float = 0.0,
        action_gain: float = 1.0,
        upright_coefficient: float = C.REWARD_UPRIGHT,
        energy_coefficient: float = C.REWARD_ENERGY,
        fall_tilt: float = C.FALL_TILT,
        fall_angular_speed: float = C.FALL_ANGULAR_SPEED,
        joint_limit_margin: float = C.JOINT_LIMIT_MARGIN,
        safety_tilt: float = C.SAFETY_TILT,
        safety_angular_speed: float = C.SAFETY_ANGULAR_SPEED,
        safety_torque: float = C.SAFETY_TORQUE,
        stale_timeout: float = C.STALE_STATE_TIMEOUT,
        stale_grace: float = C.STALE_STATE_GRACE,
        min_sensor_rate: float = C.MIN_SENSOR_RATE,
        state_timeout: float = 5.0,
        stand_up_duration: float = C.STAND_UP_DURATION,
        settle_duration: float = 0.25,
        stand_up_attempts: int = 3,
        **unknown: Any,
    ) -> None:
        if unknown:
            valid = [p for p in inspect.signature(type(self).__init__).parameters if p not in ("self", "unknown")]
            raise TypeError(f"{type(self).__name__} got unknown keyword(s) {sorted(unknown)}; valid keywords: "
                            f"{', '.join(valid)}")
        if command_mode not in COMMAND_MODES:
            raise ValueError(f"unknown command_mode {command_mode!r}; choose one of {list(COMMAND_MODES)}")
        # what reaches the drives and the safety checks: finite and in range, before anything is sent
        control_frequency = check_number("control_frequency", control_frequency, 0.0, C.SENSOR_RATE, low_open=True,
                                         unit="Hz")
        self.kp = check_number("kp", kp, *C.KP_RANGE, low_open=True, unit="N m/rad")
        self.kd = check_number("kd", kd, *C.KD_RANGE, unit="N m s/rad")
        self.damping_kd = check_number("damping_kd", damping_kd, *C.DAMPING_KD_RANGE, unit="N m s/rad")
        self.stale_timeout = check_number("stale_timeout", stale_timeout, *C.STALE_STATE_TIMEOUT_RANGE, unit="s")
        self.stale_grace = check_number("stale_grace", stale_grace, 0.0, 0.1, unit="s")
        self.min_sensor_rate = check_number("min_sensor_rate", min_sensor_rate, 0.0, C.SENSOR_RATE, unit="Hz")
        self.state_timeout = check_number("state_timeout", state_timeout, 0.0, low_open=True, unit="s")
        self.stand_up_duration = check_number("stand_up_duration", stand_up_duration, 0.0, 10.0, unit="s")
        self.settle_duration = check_number("settle_duration", settle_duration, 0.0, 10.0, unit="s")
        if isinstance(stand_up_attempts, bool) or not isinstance(stand_up_attempts, int) or stand_up_attempts < 1:
            raise ValueError(f"stand_up_attempts must be a whole number >= 1, got {stand_up_attempts!r}")
        self.stand_up_attempts = stand_up_attempts
        self.task_name, self.control, self.command_mode = task, control, command_mode
        self.control_dt = 1.0 / control_frequency
        self.operator = make_operator(operator)

        controller = make_controller(control, self.control_dt, action_filter, action_filter_kwargs,
                                     jtp_action_scale, cpg_frequency, cpg_foot_height, cpg_offset_bound, task,
                                     cpg_phase_observation, cpg_offset_space)
        self.core = LocomotionCore(
            Task(task, target_velocity, command_range, curriculum, curriculum_kwargs, yaw_coefficient,
                 track_xy_reward),
            controller, self.control_dt, observation_scales, reward_scale, upright_coefficient,
            energy_coefficient, fall_tilt, fall_angular_speed, terminate_on_trunk_contact=False,
            joint_limit_margin=joint_limit_margin, terminate_on_safety=True, safety_tilt=safety_tilt,
            safety_angular_speed=safety_angular_speed, safety_torque=safety_torque, yaw_rate_window=yaw_rate_window,
            action_gain=action_gain)
        kinematics = getattr(controller, "kinematics", None) or HoneyBadgerKinematics()
        self.estimator = VelocityEstimator(kinematics, **(estimator_kwargs or {}))
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.core.observation_size,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(C.NUM_JOINTS,), dtype=np.float32)

        self.ticker = Ticker(self.control_dt)
        self.transport = make_transport(transport, **(transport_kwargs or {}))
        if command_mode == "pd" and not self.transport.supports_joint_command:
            self.transport.close()
            raise ValueError("command_mode='pd' sends honeybadger_msgs/JointCommand, which this transport cannot (for "
                             "rclpy, build honeybadger_gym/real/msg into a ROS 2 package); use command_mode='position'")
        self._kp_vector = np.full(C.NUM_JOINTS, self.kp)
        self._kd_vector = np.full(C.NUM_JOINTS, self.kd)
        self._zeros = np.zeros(C.NUM_JOINTS)
        self._needs_reset = True
        self._end_reason = "start"
        self._last_imu_stamp: float | None = None
        self._last_joint: JointReading | None = None
        self._rates = {"joint_states": StreamRate(), "imu": StreamRate()}
        self._sensor_rates: dict[str, float | None] = dict.fromkeys(self._rates)
        self._rate_warned: set[str] = set()
        self.operator_interventions = 0
        self.damped = False
        self._closed = False

    @property
    def mirror_maps(self) -> MirrorMaps:
        """The observation's and the action's left-right mirror (what CrossQ's ``MirrorReplayBuffer`` reads)."""
        return self.core.mirror

    @property
    def command_relabeling(self) -> CommandRelabeling | None:
        """How a step reads under another command (``CommandRelabelingReplayBuffer`` reads it); None off TrackXY."""
        return self.core.relabeling

    # ------------------------------------------------------------------------------ commands
    def _send(self, targets: np.ndarray) -> None:
        """Send joint targets in the configured mode; a non-finite target is never sent."""
        if not np.isfinite(targets).all():
            raise ValueError(f"refusing to send non-finite joint targets {targets}")
        targets = np.minimum(np.maximum(targets, C.JOINT_LOWER), C.JOINT_UPPER)
        if self.command_mode == "position":
            self.transport.send_positions(targets)
        else:
            self.transport.send_joint_command(targets, self._zeros, self._zeros, self._kp_vector, self._kd_vector)
        self.damped = False

    def damp(self) -> None:
        """Send the motors to the safe damping mode now (kp = 0, kd = ``damping_kd``)."""
        self.transport.send_damping(self.damping_kd)
        self.damped = True

    def set_command(self, vx: float, vy: float = 0.0) -> np.ndarray:
        """Change the velocity command between two steps, as the sim env's
        :meth:`~honeybadger_gym.sim.HoneyBadgerSimEnv.set_command` (the same code): from the next step on.

        :param vx: forward velocity (m/s, body frame).
        :param vy: leftward velocity (m/s; TrackXY only).
        :return: the command as applied (clipped to the task's range).
        :raises ValueError: for MaxX (no command) or a non-finite value.
        """
        return self.core.set_command((vx, vy))

    def abort_episode(self, reason: str) -> None:
        """End the episode now, as a safety trigger does: the motors go to damping and the next :meth:`reset` hands
        the robot to the operator first. For a caller that refuses a step the env itself did not end on (an on-robot
        session that found a non-finite value in it).

        :param reason: why, for the operator (``"safety:<reason>"``).
        """
        self._needs_reset, self._end_reason = True, f"safety:{reason}"
        self.damp()

    @contextmanager
    def keep_damping(self, rate: float = 20.0) -> Any:
        """A context manager that keeps sending damping from a thread while the caller waits (for the operator
        during a reset, or for an on-robot session's learner to catch up between two episodes).

        :param rate: damping commands per second (the robot's command watchdog must not expire between two)
        :return: the context manager
        """
        stop = threading.Event()

        def run() -> None:
            while not stop.wait(1.0 / rate):
                try:
                    self.damp()
                except Exception:  # noqa: BLE001 - the transport may be closing; the main thread will know
                    return

        self.damp()
        thread = threading.Thread(target=run, name="honeybadger-damping", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()

    # ------------------------------------------------------------------------------ state
    def _check_transport(self) -> None:
        """Raise a transport error (a message the receive thread could not decode), after sending the motors to
        damping: the robot never keeps a position target the env no longer follows. The episode ends; the next
        :meth:`reset` hands the robot to the operator.
        """
        try:
            self.transport.check()
        except RuntimeError:
            self._needs_reset, self._end_reason = True, "safety:transport_error"
            with suppress(Exception):  # the link itself may be what failed: the error below matters more
                self.damp()
            raise

    def _drain(self) -> tuple[list[ImuReading], list[JointReading]]:
        """The readings since the last drain (oldest first), counted into the streams' rates."""
        imus: list[ImuReading] = self.transport.imu.drain()
        joints: list[JointReading] = self.transport.joints.drain()
        self._rates["imu"].add(r.received for r in imus)
        self._rates["joint_states"].add(r.received for r in joints)
        return imus, joints

    def sensor_rates(self) -> dict[str, float | None]:
        """Each sensor stream's readings per second.

        :return: the rates over the last :data:`~honeybadger_gym.constants.SENSOR_RATE_WINDOW`, by stream (None
            until it has been watched that long)
        """
        now = time.monotonic()
        return {name: rate.rate(now) for name, rate in self._rates.items()}

    def _slow_stream(self, rates: dict[str, float | None]) -> str | None:
        """:return: the first stream slower than ``min_sensor_rate`` (warned about once per stream), or None."""
        for name, rate in rates.items():
            if rate is not None and rate < self.min_sensor_rate:
                if name not in self._rate_warned:
                    self._rate_warned.add(name)
                    warnings.warn(f"/{name} arrives at {rate:.0f} Hz, below min_sensor_rate {self.min_sensor_rate:g} "
                                  f"Hz (the robot publishes at {C.SENSOR_RATE:g} Hz): the policy would see the same "
                                  "reading over several ticks, so the episode ends as a safety trigger. Check the "
                                  "robot's publishing rate and the network; lower min_sensor_rate only if the robot "
                                  "is meant to publish that slowly", RuntimeWarning, stacklevel=3)
                return name
        return None

    def _read(self) -> tuple[RobotState | None, str | None]:
        """The newest readings as a state, the estimator brought up to date; or None and the fault that made them
        unusable (``"stale_state:<stream>"``, ``"quaternion_norm"``, ``"sensor_rate:<stream>"``).

        :raises RuntimeError: for a transport error, after damping (:meth:`_check_transport`).
        """
        transport = self.transport
        self._check_transport()
        stale = self._stale_streams()
        if stale:  # silence must last: after a stall, the robot's next reading may be a few ms away
            deadline = time.monotonic() + self.stale_grace
            while stale and time.monotonic() < deadline:
                time.sleep(0.001)
                stale = self._stale_streams()
            if stale:
                return None, f"stale_state:{stale[0]}"
        imus, joints = self._drain()
        joint, imu = transport.joints.latest(), transport.imu.latest()
        quat = unit_quaternion(imu.orientation)
        if quat is None:
            return None, "quaternion_norm"
        self._sensor_rates = self.sensor_rates()
        slow = self._slow_stream(self._sensor_rates) if self.min_sensor_rate > 0 else None
        if slow is not None:
            return None, f"sensor_rate:{slow}"
        self._estimate(imus, joints)
        state = RobotState(joint_pos=joint.position, joint_vel=joint.velocity, joint_torque=joint.effort,
                           quat=quat, angular_velocity=imu.angular_velocity,
                           linear_acceleration=imu.linear_acceleration, linear_velocity=self.estimator.v.copy())
        return state, None

    def _stale_streams(self) -> list[str]:
        """:return: the sensor streams (``"joint_states"``, ``"imu"``) with no reading newer than ``stale_timeout``."""
        now = time.monotonic()
        return [name for name, queue in (("joint_states", self.transport.joints), ("imu", self.transport.imu))
                if (r := queue.latest()) is None or now - r.received > self.stale_timeout]

    def _estimate(self, imus: list[ImuReading], joints: list[JointReading]) -> None:
        """Run the estimator over each IMU sample, with the newest joint reading received before it. A sample that is
        not finite, or whose quaternion is refused, is skipped: a bad reading never poisons the estimate (and should
        the estimate itself become non-finite, it restarts from rest).
        """
        j = 0
        for imu in imus:
            while j < len(joints) and joints[j].received <= imu.received:
                self._last_joint = joints[j]
                j += 1
            joint = self._last_joint or (joints[0] if joints else None)
            dt = 1.0 / C.SENSOR_RATE
            if self._last_imu_stamp is not None and 0.0 < imu.stamp - self._last_imu_stamp < 0.1:
                dt = imu.stamp - self._last_imu_stamp
            self._last_imu_stamp = imu.stamp
            if joint is None:
                continue
            quat = unit_quaternion(imu.orientation)
            values = (imu.angular_velocity, imu.linear_acceleration, joint.position, joint.velocity)
            if quat is not None and all(np.isfinite(v).all() for v in values):
                effort = joint.effort if joint.has_effort and np.isfinite(joint.effort).all() else None
                self.estimator.update(quat, *values, dt, effort=effort)  # no effort: the feet's heights decide
        if j < len(joints):
            self._last_joint = joints[-1]
        if not np.isfinite(self.estimator.v).all():
            self.estimator.reset()

    def _newest_fault(self) -> str | None:
        """:return: what makes the newest readings unusable (``"nan"``, ``"quaternion_norm"``), or None."""
        joint, imu = self.transport.joints.latest(), self.transport.imu.latest()
        values = (joint.position, joint.velocity, joint.effort, imu.angular_velocity, imu.linear_acceleration)
        if not all(np.isfinite(v).all() for v in values):
            return "nan"
        return "quaternion_norm" if unit_quaternion(imu.orientation) is None else None

    def _wait_for_fresh_state(self) -> None:  # (no command is sent while it waits: the drives' time-out damps)
        """Wait up to ``state_timeout`` for both sensor streams to be fresh (newer than ``stale_timeout``) and their
        newest readings usable (finite, a unit quaternion): a robot whose readings were bad for a moment is stood up
        once they are good again, not given up on at once.
        """
        deadline = time.monotonic() + self.state_timeout
        while True:
            self._check_transport()
            stale = self._stale_streams()
            fault = None if stale else self._newest_fault()
            if not stale and fault is None:
                return
            if time.monotonic() > deadline:
                if fault is not None:
                    raise RuntimeError(f"the robot's readings stayed unusable ({fault}) for {self.state_timeout} s: "
                                       "check its encoders and its IMU")
                streams = " and ".join("/" + name for name in stale)
                try:
                    found = self.transport.diagnose(stale)
                except Exception as error:  # noqa: BLE001 - a diagnosis must not hide the error it explains
                    found = f"(the transport's diagnosis failed: {error})"
                raise RuntimeError(f"no fresh {streams} within {self.state_timeout} s: "
                                   + (found or "is the robot (or the twin) running on this ROS 2 domain, and "
                                      "CYCLONEDDS_URI set to its network?"))
            time.sleep(0.005)

    def _true_velocity(self) -> np.ndarray | None:
        truth = self.transport.truth.latest()
        if truth is None or time.monotonic() - truth.received > self.stale_timeout:
            return None
        return truth.linear_velocity

    # ------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Put the robot back (the operator, if the last episode fell or tripped a safety), stand it up, start.

        :param seed: seeds the env's generator (commands).
        :param options: ``{"command": (vx, vy)}`` sets TrackXY's command.
        :return: the first observation and an info dict (``command``, ``operator_intervention``,
            ``stand_up_attempts``).
        :raises RuntimeError: if the robot's readings do not come (``state_timeout``), go stale, a transport error
            is raised (the motors are damped first), or it fails to stand up ``stand_up_attempts`` times.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"command"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: ['command']")
        if self._closed:
            raise RuntimeError("the env is closed")
        self._needs_reset = True  # until an episode has started: a step now is refused
        self.estimator.reset()  # whatever the last episode left in it
        self._wait_for_fresh_state()
        intervention = False
        reason = self._end_reason
        attempts = 0
        state = None
        while attempts < self.stand_up_attempts:
            attempts += 1
            if reason != "timeout":
                with self.keep_damping():
                    self.operator(self, reason)
                intervention = True
                self.operator_interventions += 1
                self._wait_for_fresh_state()
            reason = self._stand_up()
            if reason is not None:
                continue
            # standing: the episode's clock and estimate start from here
            self.estimator.reset()
            self._drain()
            self._last_imu_stamp = None
            self.ticker.start()
            state, fault = self._read()
            if state is not None and state.is_finite():
                break
            fault = fault or "nan"
            state = None
            self.damp()
            if fault.startswith("stale_state"):
                raise RuntimeError(f"the robot's state went stale after standing up ({fault})")
            reason = f"safety:{fault}"
        if state is None:
            self.damp()
            raise RuntimeError(f"the robot did not stand up in {self.stand_up_attempts} attempts (last: {reason})")
        command = self.core.start_episode(self.np_random, options.get("command"))
        self._needs_reset = False
        self._end_reason = "timeout"  # until the episode ends otherwise, a reset comes from the time limit
        obs = self.core.observe(state)
        return obs, {"command": command.copy(), "operator_intervention": intervention, "stand_up_attempts": attempts}

    def _stand_up(self) -> str | None:
        """Interpolate the joint targets from the measured pose to the nominal one, then hold it.

        :return: None when standing, else why it failed (the motors are then in damping).
        """
        return self._move_to(C.NOMINAL_JOINT_POS, self.stand_up_duration, self.settle_duration)

    def sit_down(self) -> str | None:
        """Lower the robot onto its belly under position control (the stand-up in reverse: smoothstep from the
        measured pose to the folded crouch pose over ``stand_up_duration``), then send damping. For a pause
        between two episodes that ended standing (an on-robot session's learner catching up): the robot is not
        simply dropped, and the next :meth:`reset` stands it up from the crouch without the operator.

        :return: None when it sat down, else why it stopped early (the motors are in damping either way).
        :raises RuntimeError: if the robot's state is stale (link lost?).
        """
        reason = self._move_to(C.CROUCH_JOINT_POS, self.stand_up_duration, 0.0)
        self.damp()
        return reason

    def _move_to(self, pose: np.ndarray, move_duration: float, hold_duration: float) -> str | None:
        """Interpolate the joint targets from the measured pose to ``pose`` (smoothstep), then hold it.

        :return: None when there, else why it failed (the motors are then in damping).
        :raises RuntimeError: if the state goes stale (link lost?), or for a transport error (damped first).
        """
        ticker = Ticker(self.control_dt)
        state, fault = self._read()
        if state is None or not state.is_finite():
            return self._refuse_pose(fault or "nan", "before moving to a pose")
        start = np.minimum(np.maximum(state.joint_pos, C.JOINT_LOWER), C.JOINT_UPPER)
        n_move = max(1, int(math.ceil(move_duration / self.control_dt)))
        n_hold = int(math.ceil(hold_duration / self.control_dt))
        for k in range(1, n_move + n_hold + 1):
            s = min(k / n_move, 1.0)
            alpha = s * s * (3.0 - 2.0 * s)  # smoothstep: no jerk at either end
            self._send(start + alpha * (pose - start))
            ticker.wait()
            state, fault = self._read()
            if state is None:
                return self._refuse_pose(fault, "while moving to a pose")
            cause = self.core.safety_trigger(state)
            # the joint-limit margin does not apply while legs fold or unfold: only NaN, tilt, speed, torque
            if cause is not None and not cause.startswith("joint_limit"):
                self.damp()
                return f"safety:{cause}"
        return None

    def _refuse_pose(self, fault: str, when: str) -> str:
        """Damp a pose move that met a fault: a stale link raises, any other fault fails the move.

        :param fault: the fault (see :meth:`_read`).
        :param when: where the move was, for the message.
        :return: ``"safety:<fault>"``.
        :raises RuntimeError: for a stale state.
        """
        self.damp()
        if fault.startswith("stale_state"):
            raise RuntimeError(f"the robot's state is stale {when} ({fault}): link lost?")
        return f"safety:{fault}"

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Send one action, wait for the next tick, and read the robot.

        :param action: 12 values in [-1, 1] (clipped); NaN, infinite or wrongly shaped raises
            ValueError: nothing of it is sent, the motors go to damping and the episode ends.
        :return: observation, reward, terminated, truncated (always False: TimeLimit truncates), info.
        :raises RuntimeError: for a transport error (a message that cannot be decoded), after damping.
        """
        entered = time.monotonic()
        if self._needs_reset:
            raise RuntimeError("the episode has ended; call reset() before step()")
        try:
            a = self.core.validate_action(action)
        except ValueError:  # nothing of it is sent; the robot is not left holding the last target either
            self.abort_episode("invalid_action")
            raise
        targets = self.core.joint_targets(a)
        self._send(targets)
        self.core.advance()
        sent = time.monotonic()
        timing = self.ticker.wait()
        woke = time.monotonic()
        info: dict[str, Any] = {"command": self.core.command.copy(), "action_rate": self.core.action_rate(),
                                "targets": targets}
        state, fault = self._read()
        if state is not None:
            obs, reward, terminated, step_info = self.core.finish_step(state, state, state.linear_velocity)
            info.update(step_info)
            if step_info["safety_trigger"] == "nan":  # a non-finite reading: nothing of this step is usable
                fault = "nan"
        if fault is not None:  # no valid reading: a zero observation and reward, never a NaN leaving the env
            info.update(fell=False, fall_cause=None, safety_trigger=fault, reward_terms={},
                        velocity=self.estimator.v.copy(), observation_valid=False)
            obs, reward, terminated = np.zeros(self.observation_space.shape), 0.0, True
        if terminated:
            self.damp()
            self._needs_reset = True
            cause = info["safety_trigger"]
            self._end_reason = f"safety:{cause}" if cause is not None else f"fall:{info['fall_cause']}"
        info["sensor_rate"] = dict(self._sensor_rates)
        truth = self._true_velocity()
        if truth is not None:
            info["true_velocity"] = truth
        timing["env_time"] = (sent - entered) + (time.monotonic() - woke)
        info["timing"] = timing
        return obs, reward, terminated, False, info

    def close(self) -> None:
        """Send the motors to damping and leave the ROS 2 graph (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.damp()
        finally:
            self.transport.close()
