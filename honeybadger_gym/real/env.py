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
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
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
from honeybadger_gym.real.transport import ImuReading, JointReading, Transport
from honeybadger_gym.tasks import Task

COMMAND_MODES = ("position", "pd")


class HoneyBadgerRealEnv(gym.Env):
    """The HoneyBadger 4.0 on the real robot (or its digital twin), over ROS 2.

    Registered as ``HoneyBadger-Real-{TrackX,MaxX,TrackXY}-{JTP,CPG}-v0`` (20 s episodes: 800 steps
    at 40 Hz). Observation and action spaces are the sim envs'.

    ``info`` carries what the sim envs' does (``reward_terms``, ``fell``, ``fall_cause``,
    ``safety_trigger``, ``command``, ``velocity`` (here the estimate), ``action_rate``), plus
    ``timing`` (``period``, ``busy``, ``late``, ``overrun``, ``overruns``, ``skipped``, ``ticks``, and
    ``env_time``: the time spent inside ``step()``), ``targets`` (the joint targets sent) and, when
    the twin publishes its truth, ``true_velocity``. The reset info has ``operator_intervention``.

    Safety (each ends the episode, sends the motors to damping and is named in
    ``info["safety_trigger"]``): ``"nan"`` (a non-finite reading), ``"joint_limit:<joint>"`` (within
    ``joint_limit_margin`` of a limit), ``"tilt"``, ``"angular_speed"``, ``"torque:<joint>"``,
    ``"stale_state:joint_states"`` / ``"stale_state:imu"`` (nothing new for ``stale_timeout``, and still nothing
    ``stale_grace`` later).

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
    :param kp: stiffness sent in ``"pd"`` mode and used for the stand-up (N m / rad).
    :param kd: damping sent in ``"pd"`` mode (N m s / rad).
    :param damping_kd: the damping mode's gain (N m s / rad).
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
    :param yaw_rate_window: 0 (the paper's): r_yaw charges each step's |omega_z|; above 0 (s, not the
        paper's): the |mean omega_z| of the episode's last ``yaw_rate_window`` seconds, as in the sim env.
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
    :param stale_timeout: a sensor stream silent for this long is a safety trigger (s).
    :param stale_grace: how much longer a stream found stale may take to deliver before it counts as stale (s): a
        process (or a machine) that wakes up late finds its newest reading old although the next is a few ms away.
    :param state_timeout: how long ``reset()`` waits for the robot's first readings (s).
    :param stand_up_duration: the stand-up's interpolation time (s).
    :param settle_duration: how long the nominal pose is held after standing up (s).
    :param stand_up_attempts: stand-ups tried (each after the operator) before ``reset()`` gives up.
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
        if control_frequency <= 0 or stale_timeout <= 0 or stand_up_duration < 0 or stale_grace < 0:
            raise ValueError(f"control_frequency ({control_frequency}) and stale_timeout ({stale_timeout}) must be "
                             f"positive, stand_up_duration ({stand_up_duration}) and stale_grace ({stale_grace}) "
                             ">= 0")
        self.task_name, self.control, self.command_mode = task, control, command_mode
        self.control_dt = 1.0 / control_frequency
        self.kp, self.kd, self.damping_kd = float(kp), float(kd), float(damping_kd)
        self.stale_timeout, self.state_timeout = float(stale_timeout), float(state_timeout)
        self.stale_grace = float(stale_grace)
        self.stand_up_duration, self.settle_duration = float(stand_up_duration), float(settle_duration)
        self.stand_up_attempts = int(stand_up_attempts)
        self.operator = make_operator(operator)

        controller = make_controller(control, self.control_dt, action_filter, action_filter_kwargs,
                                     tuple(jtp_action_scale), cpg_frequency, cpg_foot_height,
                                     None if cpg_offset_bound is None else tuple(cpg_offset_bound), task,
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
        self._kp_vector = np.full(C.NUM_JOINTS, self.kp)
        self._kd_vector = np.full(C.NUM_JOINTS, self.kd)
        self._zeros = np.zeros(C.NUM_JOINTS)
        self._needs_reset = True
        self._end_reason = "start"
        self._last_imu_stamp: float | None = None
        self._last_joint: JointReading | None = None
        self.operator_interventions = 0
        self.damped = False
        self._closed = False

    @property
    def mirror_maps(self) -> MirrorMaps:
        """The observation's and the action's left-right mirror (what ``CrossQ(mirror_augmentation=True)`` reads)."""
        return self.core.mirror

    @property
    def command_relabeling(self) -> CommandRelabeling | None:
        """How a step reads under another command (what ``CrossQ(command_relabeling=p)`` reads); None off TrackXY."""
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
    def _read(self) -> tuple[RobotState | None, str | None]:
        """The newest readings as a state, the estimator brought up to date; or the stale stream."""
        transport = self.transport
        transport.check()
        stale = self._stale_streams()
        if stale:  # silence must last: after a stall, the robot's next reading may be a few ms away
            deadline = time.monotonic() + self.stale_grace
            while stale and time.monotonic() < deadline:
                time.sleep(0.001)
                stale = self._stale_streams()
            if stale:
                return None, f"stale_state:{stale[0]}"
        imus: list[ImuReading] = transport.imu.drain()
        joints: list[JointReading] = transport.joints.drain()
        joint, imu = transport.joints.latest(), transport.imu.latest()
        self._estimate(imus, joints)
        state = RobotState(joint_pos=joint.position, joint_vel=joint.velocity, joint_torque=joint.effort,
                           quat=imu.orientation, angular_velocity=imu.angular_velocity,
                           linear_acceleration=imu.linear_acceleration, linear_velocity=self.estimator.v.copy())
        return state, None

    def _stale_streams(self) -> list[str]:
        """:return: the sensor streams (``"joint_states"``, ``"imu"``) with no reading newer than ``stale_timeout``."""
        now = time.monotonic()
        return [name for name, queue in (("joint_states", self.transport.joints), ("imu", self.transport.imu))
                if (r := queue.latest()) is None or now - r.received > self.stale_timeout]

    def _estimate(self, imus: list[ImuReading], joints: list[JointReading]) -> None:
        """Run the estimator over each IMU sample, with the newest joint reading received before it."""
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
            values = (imu.orientation, imu.angular_velocity, imu.linear_acceleration, joint.position, joint.velocity)
            if all(np.isfinite(v).all() for v in values):  # a NaN reading must not poison the estimate
                self.estimator.update(*values, dt)
        if j < len(joints):
            self._last_joint = joints[-1]

    def _wait_for_fresh_state(self) -> None:
        """Wait up to ``state_timeout`` for both sensor streams to be fresh (newer than ``stale_timeout``)."""
        deadline = time.monotonic() + self.state_timeout
        while True:
            self.transport.check()
            stale = self._stale_streams()
            if not stale:
                return
            if time.monotonic() > deadline:
                streams = " and ".join("/" + name for name in stale)
                raise RuntimeError(f"no fresh {streams} within {self.state_timeout} s: is the robot (or "
                                   "the twin) running on this ROS 2 domain, and CYCLONEDDS_URI set to its network?")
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
        :raises RuntimeError: if the robot's readings do not come (``state_timeout``), go stale, or
            it fails to stand up ``stand_up_attempts`` times.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"command"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: ['command']")
        if self._closed:
            raise RuntimeError("the env is closed")
        self._wait_for_fresh_state()
        intervention = False
        reason = self._end_reason
        attempts = 0
        while attempts < self.stand_up_attempts:
            attempts += 1
            if reason != "timeout":
                with self.keep_damping():
                    self.operator(self, reason)
                intervention = True
                self.operator_interventions += 1
            reason = self._stand_up()
            if reason is None:
                break
        if reason is not None:
            self.damp()
            raise RuntimeError(f"the robot did not stand up in {self.stand_up_attempts} attempts (last: {reason})")
        command = self.core.start_episode(self.np_random, options.get("command"))
        self.estimator.reset()
        self.transport.imu.drain()
        self.transport.joints.drain()
        self._last_imu_stamp = None
        self.ticker.start()
        state, stale = self._read()
        if state is None:
            self.damp()
            raise RuntimeError(f"the robot's state went stale after standing up ({stale})")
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
        """
        ticker = Ticker(self.control_dt)
        state, stale = self._read()
        if state is None:
            self.damp()
            raise RuntimeError(f"the robot's state is stale before moving to a pose ({stale}): link lost?")
        if not state.is_finite():
            self.damp()
            return "safety:nan"
        start = np.minimum(np.maximum(state.joint_pos, C.JOINT_LOWER), C.JOINT_UPPER)
        n_move = max(1, int(math.ceil(move_duration / self.control_dt)))
        n_hold = int(math.ceil(hold_duration / self.control_dt))
        for k in range(1, n_move + n_hold + 1):
            s = min(k / n_move, 1.0)
            alpha = s * s * (3.0 - 2.0 * s)  # smoothstep: no jerk at either end
            self._send(start + alpha * (pose - start))
            ticker.wait()
            state, stale = self._read()
            if state is None:
                self.damp()
                raise RuntimeError(f"the robot's state went stale while moving to a pose ({stale}): link lost?")
            cause = self.core.safety_trigger(state)
            # the joint-limit margin does not apply while legs fold or unfold: only NaN, tilt, speed, torque
            if cause is not None and not cause.startswith("joint_limit"):
                self.damp()
                return f"safety:{cause}"
        return None

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Send one action, wait for the next tick, and read the robot.

        :param action: 12 values in [-1, 1] (clipped); NaN, infinite or wrongly shaped raises
            ValueError and nothing is sent.
        :return: observation, reward, terminated, truncated (always False: TimeLimit truncates), info.
        """
        entered = time.monotonic()
        a = self.core.validate_action(action)
        if self._needs_reset:
            raise RuntimeError("the episode has ended; call reset() before step()")
        targets = self.core.joint_targets(a)
        self._send(targets)
        self.core.advance()
        sent = time.monotonic()
        timing = self.ticker.wait()
        woke = time.monotonic()
        info: dict[str, Any] = {"command": self.core.command.copy(), "action_rate": self.core.action_rate(),
                                "targets": targets}
        state, stale = self._read()
        if state is None:
            self.damp()
            self._needs_reset, self._end_reason = True, f"safety:{stale}"
            info.update(fell=False, fall_cause=None, safety_trigger=stale, reward_terms={},
                        velocity=self.estimator.v.copy())
            obs, reward, terminated = np.zeros(self.observation_space.shape), 0.0, True
        else:
            obs, reward, terminated, step_info = self.core.finish_step(state, state, state.linear_velocity)
            info.update(step_info)
            if terminated:
                self.damp()
                self._needs_reset = True
                cause = info["safety_trigger"]
                self._end_reason = f"safety:{cause}" if cause is not None else f"fall:{info['fall_cause']}"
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
