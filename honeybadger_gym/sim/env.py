"""The MuJoCo backend: the HoneyBadger simulated, as the real robot is driven.

Only this file knows MuJoCo: it reads a :class:`~honeybadger_gym.locomotion.RobotState` from mjData
and applies joint targets; observation, reward, falls, safety, filters, CPG and IK are
:class:`~honeybadger_gym.locomotion.LocomotionCore`'s, the same code the real robot runs.
"""

from __future__ import annotations

import inspect
import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from honeybadger_gym import constants as C
from honeybadger_gym.locomotion import (
    CONTROLS,
    CommandRelabeling,
    LocomotionCore,
    MirrorMaps,
    RobotState,
    make_controller,
    rotate_to_body,
)
from honeybadger_gym.sim.randomization import DomainRandomization
from honeybadger_gym.tasks import Task
from honeybadger_gym.validation import check_number, check_vector

OBSERVATION_NOISE = ("none", "robot")
VELOCITY_SOURCES = ("true", "estimated", "shadow")


def _sensor_block(addresses: dict[str, slice], names: list[str]) -> slice:
    """One slice over scalar sensors the MJCF declares one after the other (read with a single view)."""
    starts = [addresses[name].start for name in names]
    if starts != list(range(starts[0], starts[0] + len(names))):
        raise ValueError(f"the MJCF must declare the sensors {names} one after the other")
    return slice(starts[0], starts[0] + len(names))


def heading(w: float, x: float, y: float, z: float) -> float:
    """:return: the yaw (ZYX Euler) of the orientation (w, x, y, z), rad in (-pi, pi]: where the trunk points."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class HoneyBadgerSimEnv(gym.Env, EzPickle):
    """The HoneyBadger 4.0 in MuJoCo, in the setting of Gait in Eight (Bohlinger, Kinzel et al., 2025).

    Registered as ``HoneyBadger-{TrackX,MaxX,TrackXY}-{JTP,CPG}-v0`` (10 s episodes: 400 steps at
    40 Hz, timeouts are truncations). The policy acts at ``control_frequency``; each step runs
    ``1 / (control_frequency * physics_dt)`` physics substeps, and at every substep MuJoCo evaluates
    the drives' PD law tau = clip(kp (q* - q) - kd dq, +-torque_limit) (the MJCF's torque motors are
    turned into this affine actuator at load time, so the law runs inside ``mj_step``). A new target
    reaches the drives after a per-episode delay of a whole number of substeps.

    Observation: see :mod:`honeybadger_gym.locomotion` (53 values for JTP, 55 for CPG). Action: 12
    values in [-1, 1]; JTP: joint offsets phi * a around the nominal pose; CPG: Cartesian offsets
    (x, y, z) per foot, bound * a, added to the trot's foot targets.

    ``info`` carries ``reward_terms`` (each term of the reward), ``fell`` and ``fall_cause``,
    ``safety_trigger`` (None or the cause), ``physics_error`` (MuJoCo met a NaN, infinite or huge state: the episode
    ends with a zero observation, and ``observation_valid`` is False: learn nothing from that step), ``command``,
    ``velocity`` (true body-frame (vx, vy, vz)), ``action_rate`` (||a_t - a_{t-1}||^2), ``action_delay_substeps``,
    ``position`` (the trunk's world position, m) and ``heading`` (the trunk's yaw in the world, rad, in (-pi, pi];
    the heading change over an episode is its yaw drift).

    :param task: ``"track_x"`` (track a forward velocity), ``"max_x"`` (as fast as possible) or
        ``"track_xy"`` (omnidirectional).
    :param control: ``"jtp"`` (joint target prediction) or ``"cpg"`` (central pattern generator).
    :param target_velocity: v-bar (m/s): TrackX's target, MaxX's normaliser.
    :param command_range: TrackXY's range of v_x and v_y (m/s), drawn uniformly at reset.
    :param curriculum: TrackXY: draw commands from the paper's omnidirectional curriculum.
    :param curriculum_kwargs: keywords of :class:`~honeybadger_gym.tasks.OmniCurriculum`.
    :param control_frequency: policy frequency (Hz).
    :param physics_dt: MuJoCo timestep (s); ``1 / (control_frequency * physics_dt)`` must be whole.
    :param kp: PD stiffness (N m / rad), in :data:`~honeybadger_gym.constants.KP_RANGE`.
    :param kd: PD damping (N m s / rad), in :data:`~honeybadger_gym.constants.KD_RANGE`.
    :param torque_limit: motor torque limit (N m), above 0 and at most the motors' peak
        (:data:`~honeybadger_gym.constants.TORQUE_LIMIT_RANGE`).
    :param action_filter: ``"one_euro"`` (the paper's), ``"low_pass"`` or ``"none"``.
    :param action_filter_kwargs: the filter's keywords (One-Euro: ``mincutoff``, ``beta``, ``dcutoff``;
        low-pass: ``cutoff``; both: ``start``, ``"first"`` or ``"zero"``, where the filter starts each episode,
        :data:`~honeybadger_gym.control.filters.FILTER_STARTS`).
    :param jtp_action_scale: JTP's phi for (j0, j1, j2) (rad).
    :param cpg_frequency: the trot's frequency (Hz).
    :param cpg_foot_height: the trot's maximum foot height h (m).
    :param cpg_offset_bound: the box of the CPG action's foot offsets (x, y, z) (m); None takes
        :data:`~honeybadger_gym.constants.CPG_OFFSET_BOUND_OMNI` for TrackXY and
        :data:`~honeybadger_gym.constants.CPG_OFFSET_BOUND` for the forward tasks. With
        ``cpg_offset_space="joint"`` the box is (j0, j1, j2) per leg (rad), None taking
        :data:`~honeybadger_gym.constants.CPG_JOINT_OFFSET_BOUND`.
    :param cpg_offset_space: ``"cartesian"`` (the paper's: the offsets move the foot targets before the IK) or
        ``"joint"`` (the released experiments' variant: they are added to the IK's joint targets).
    :param cpg_phase_observation: how the CPG's clock is observed: ``"phase"`` (both pairs' normalised phases
        in [0, 1), each jumping from 1 to 0 once a cycle) or ``"sin_cos"`` (sin and cos of pair A's phase
        angle, smooth over the cycle; tried, not adopted).
    :param action_delay_range: (min, max) action delay (s); each episode draws a whole number of
        substeps uniformly in it.
    :param observation_noise: ``"none"`` or ``"robot"`` (Gaussian noise with the robot's sensor
        standard deviations on joint angles, joint velocities, gyro and accelerometer).
    :param velocity_source: ``"true"`` (the simulator's trunk velocity) or ``"estimated"`` (the robot's
        estimate: :class:`~honeybadger_gym.estimation.VelocityEstimator` fed the (noisy) IMU and joint
        readings, the drives' torques as the joint efforts, at every physics substep). It is the velocity of
        the observation and of the reward, as on the robot; ``info["velocity"]`` stays the true one and
        ``info["velocity_estimate"]`` has the estimate. ``"shadow"``: the observation and the reward read the true
        velocity, and the estimator runs beside them into ``info["velocity_estimate"]`` (how well the robot would
        estimate a policy's gait, without the estimate changing the gait).
    :param estimator_kwargs: keywords of :class:`~honeybadger_gym.estimation.VelocityEstimator`.
    :param observation_scales: per-block observation scales (see
        :data:`~honeybadger_gym.constants.OBSERVATION_SCALES`).
    :param reward_scale: multiplies the reward before the max(., 0) clip (the paper's release used 10).
    :param yaw_coefficient: c_yaw; None takes the task's figure.
    :param track_xy_reward: TrackXY's task term: ``"paper"`` (r_track-xy, the default) or ``"release"`` (the
        released experiments' 1 - ||v - command|| / 0.5, clipped to [0, 1]:
        :func:`~honeybadger_gym.rewards.track_xy_error`).
    :param yaw_rate_window: 0 (the paper's): r_yaw charges each step's ``|omega_z|``; above 0 (s, not the
        paper's): the ``|mean omega_z|`` of the episode's last ``yaw_rate_window`` seconds (see
        :class:`~honeybadger_gym.locomotion.LocomotionCore`).
    :param action_gain: the action is multiplied by this and clipped to [-1, 1] before the controller
        sees it (1, the default: the released experiments'; see
        :class:`~honeybadger_gym.locomotion.LocomotionCore`).
    :param upright_coefficient: c_up.
    :param energy_coefficient: c_e.
    :param fall_tilt: roll or pitch beyond this is a fall (rad).
    :param fall_angular_speed: trunk angular speed above this is a fall (rad/s).
    :param terminate_on_trunk_contact: whether the trunk touching the ground is a fall.
    :param terminate_on_safety: whether a safety trigger (a joint within ``joint_limit_margin`` of
        its limit) ends the episode.
    :param joint_limit_margin: the safety margin to the joint limits (rad).
    :param reset_noise_scale: uniform noise on the initial joint angles (rad).
    :param domain_randomization: None (the default: the nominal model, bit for bit), a preset (``"default"``,
        ``"hard"``: the released experiments') or a dict of ranges, keys as
        :data:`~honeybadger_gym.constants.DOMAIN_RANDOMIZATION` (those left out stay nominal). Each reset draws the
        episode's figures from the env's generator, shown in ``reset()``'s ``info["domain_randomization"]``; pushes
        during the episode are in the step's ``info["push"]`` (m/s, world frame; None without one). An unknown key or
        a range with min above max is a ``ValueError``.
    :param xml_file: the scene MJCF (default: the shipped ``scene.xml``).
    :param render_mode: None, ``"rgb_array"`` or ``"human"`` (needs a GL context; set ``MUJOCO_GL=egl``
        for offscreen rendering).
    :param width: render width (px).
    :param height: render height (px).
    :param camera_name: the camera to render from.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": int(C.CONTROL_FREQUENCY)}

    def __init__(
        self,
        task: str = "track_x",
        control: str = "jtp",
        target_velocity: float = C.TARGET_VELOCITY,
        command_range: tuple[float, float] = C.OMNI_VELOCITY_RANGE,
        curriculum: bool = False,
        curriculum_kwargs: dict[str, Any] | None = None,
        control_frequency: float = C.CONTROL_FREQUENCY,
        physics_dt: float = C.PHYSICS_DT,
        kp: float = C.KP,
        kd: float = C.KD,
        torque_limit: float = C.TORQUE_LIMIT,
        action_filter: str = "one_euro",
        action_filter_kwargs: dict[str, float | str] | None = None,
        jtp_action_scale: Sequence[float] = C.JTP_ACTION_SCALE,
        cpg_frequency: float = C.CPG_FREQUENCY,
        cpg_foot_height: float = C.CPG_FOOT_HEIGHT,
        cpg_offset_bound: Sequence[float] | None = None,
        cpg_phase_observation: str = "phase",
        cpg_offset_space: str = "cartesian",
        action_delay_range: tuple[float, float] = C.ACTION_DELAY_RANGE,
        observation_noise: str = "none",
        velocity_source: str = "true",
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
        terminate_on_trunk_contact: bool = True,
        terminate_on_safety: bool = True,
        joint_limit_margin: float = C.JOINT_LIMIT_MARGIN,
        reset_noise_scale: float = 0.01,
        domain_randomization: str | Mapping[str, Any] | None = None,
        xml_file: str | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera_name: str = "track",
        **unknown: Any,
    ) -> None:
        if unknown:
            valid = [p for p in inspect.signature(type(self).__init__).parameters if p not in ("self", "unknown")]
            raise TypeError(f"{type(self).__name__} got unknown keyword(s) {sorted(unknown)}; valid keywords: "
                            f"{', '.join(valid)}")
        kwargs = {k: v for k, v in locals().items() if k not in ("self", "unknown", "__class__")}
        EzPickle.__init__(self, **kwargs)
        if control not in CONTROLS:
            raise ValueError(f"unknown control {control!r}; choose one of {list(CONTROLS)}")
        if observation_noise not in OBSERVATION_NOISE:
            raise ValueError(f"unknown observation_noise {observation_noise!r}; "
                             f"choose one of {list(OBSERVATION_NOISE)}")
        if velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"unknown velocity_source {velocity_source!r}; choose one of {list(VELOCITY_SOURCES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}")
        control_frequency = check_number("control_frequency", control_frequency, 0.0, low_open=True, unit="Hz")
        physics_dt = check_number("physics_dt", physics_dt, 0.0, 0.1, low_open=True, unit="s")
        substeps = 1.0 / (control_frequency * physics_dt)
        if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(f"1 / (control_frequency * physics_dt) must be a whole number of substeps, got "
                             f"{substeps:.4f} for {control_frequency} Hz and {physics_dt} s")
        kp = check_number("kp", kp, *C.KP_RANGE, unit="N m/rad")
        kd = check_number("kd", kd, *C.KD_RANGE, unit="N m s/rad")
        torque_limit = check_number("torque_limit", torque_limit, *C.TORQUE_LIMIT_RANGE, low_open=True, unit="N m")
        reset_noise_scale = check_number("reset_noise_scale", reset_noise_scale, 0.0, 0.5, unit="rad")
        low_delay, high_delay = check_vector("action_delay_range", action_delay_range, 2, 0.0, 0.1, unit="s")
        if not low_delay <= high_delay:
            raise ValueError(f"action_delay_range must be (min, max) with 0 <= min <= max, got {action_delay_range}")

        self.task_name, self.control = task, control
        self.control_dt = 1.0 / control_frequency
        self.n_substeps = int(round(substeps))
        self.kp, self.kd, self.torque_limit = float(kp), float(kd), float(torque_limit)
        self.delay_range_substeps = (int(math.ceil(low_delay / physics_dt - 1e-9)),
                                     int(math.floor(high_delay / physics_dt + 1e-9)))
        if self.delay_range_substeps[0] > self.delay_range_substeps[1]:
            raise ValueError(f"action_delay_range {action_delay_range} holds no whole substep of {physics_dt} s")
        self.observation_noise = observation_noise
        self.reset_noise_scale = float(reset_noise_scale)
        self.render_mode = render_mode

        # ---- MuJoCo model, with the motors turned into the drives' PD law
        self.model = mujoco.MjModel.from_xml_path(str(xml_file or C.SCENE_XML))
        self.model.opt.timestep = physics_dt
        self._check_model()
        m = self.model
        m.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
        m.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_AFFINE
        m.actuator_gainprm[:, 0] = self.kp
        m.actuator_biasprm[:, :3] = (0.0, -self.kp, -self.kd)
        m.actuator_ctrlrange[:] = np.stack([C.JOINT_LOWER, C.JOINT_UPPER], axis=1)
        m.actuator_forcelimited[:] = 1
        m.actuator_forcerange[:] = (-self.torque_limit, self.torque_limit)
        self.data = mujoco.MjData(m)
        self.randomization = None if domain_randomization is None else DomainRandomization(
            m, domain_randomization, self.kp, self.kd, self.torque_limit)
        self._joint_offset: np.ndarray | None = None
        # MuJoCo checks qpos, qvel and qacc for NaN, inf and huge values at every step and resets the
        # data when it meets one, counting a warning: these counters are the physics-error signal.
        self._instability = [self.data.warning[w] for w in (
            mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)]
        self._home = self.data.qpos.copy()
        self._home[:7] = (0.0, 0.0, C.SPAWN_TRUNK_HEIGHT, 1.0, 0.0, 0.0, 0.0)
        self._home[7:] = C.NOMINAL_JOINT_POS
        adr = {m.sensor(i).name: slice(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i]) for i in range(m.nsensor)}
        # where each reading lies in the gathered (qpos, qvel, actuator_force, sensordata) vector
        base = m.nq + m.nv + m.nu
        contacts = _sensor_block(adr, [f"{foot}_contact" for foot in C.FOOT_NAMES] + ["trunk_contact"] + [
            f"{leg}_thigh_motor_contact" for leg in C.LEG_NAMES])
        self._raw_slices = {
            "velocity": slice(m.nq, m.nq + 3), "joint_vel": slice(m.nq + 6, m.nq + m.nv),
            "torque": slice(m.nq + m.nv, base),
            "gyro": slice(base + adr["imu_gyro"].start, base + adr["imu_gyro"].stop),
            "acc": slice(base + adr["imu_acc"].start, base + adr["imu_acc"].stop),
            "contacts": slice(base + contacts.start, base + contacts.stop),
        }

        # ---- shared locomotion code
        controller = make_controller(control, self.control_dt, action_filter, action_filter_kwargs,
                                     jtp_action_scale, cpg_frequency, cpg_foot_height, cpg_offset_bound, task,
                                     cpg_phase_observation, cpg_offset_space)
        self.core = LocomotionCore(
            Task(task, target_velocity, command_range, curriculum, curriculum_kwargs, yaw_coefficient,
                 track_xy_reward),
            controller, self.control_dt, observation_scales, reward_scale, upright_coefficient,
            energy_coefficient, fall_tilt, fall_angular_speed, terminate_on_trunk_contact, joint_limit_margin,
            terminate_on_safety, yaw_rate_window=yaw_rate_window, action_gain=action_gain)
        self.velocity_source = velocity_source
        self.estimator = None
        if velocity_source != "true":
            from honeybadger_gym.estimation import VelocityEstimator
            from honeybadger_gym.kinematics import HoneyBadgerKinematics

            kinematics = controller.kinematics if control == "cpg" else HoneyBadgerKinematics()
            self.estimator = VelocityEstimator(kinematics, **(estimator_kwargs or {}))
        elif estimator_kwargs:
            raise ValueError("estimator_kwargs needs velocity_source='estimated' or 'shadow'")
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.core.observation_size,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(C.NUM_JOINTS,), dtype=np.float32)

        self._noise_std = np.concatenate([
            np.full(C.NUM_JOINTS, C.NOISE_JOINT_POS), np.full(C.NUM_JOINTS, C.NOISE_JOINT_VEL),
            np.full(3, C.NOISE_GYRO), np.full(3, C.NOISE_ACCELEROMETER)])
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self._substep = 0
        self.action_delay_substeps = 0
        self._needs_reset = True
        self._renderer: Any = None

    @property
    def mirror_maps(self) -> MirrorMaps:
        """The observation's and the action's left-right mirror (what CrossQ's ``MirrorReplayBuffer`` reads)."""
        return self.core.mirror

    @property
    def command_relabeling(self) -> CommandRelabeling | None:
        """How a step reads under another command (``CommandRelabelingReplayBuffer`` reads it); None off TrackXY."""
        return self.core.relabeling

    def set_command(self, vx: float, vy: float = 0.0) -> np.ndarray:
        """Change the velocity command between two steps (live commands: a keyboard, ``/cmd_vel``, a file): the
        observation's command block and the reward use it from the next step on, until the next reset draws TrackXY's
        command anew (TrackX: ``vx`` is v-bar, its target, kept across resets). Clipped to the task's range with a
        warning the first time (:meth:`~honeybadger_gym.locomotion.LocomotionCore.set_command`).

        :param vx: forward velocity (m/s, body frame).
        :param vy: leftward velocity (m/s; TrackXY only).
        :return: the command as applied.
        :raises ValueError: for MaxX (no command) or a non-finite value.
        """
        return self.core.set_command((vx, vy))

    def _check_model(self) -> None:
        m = self.model
        joints = tuple(m.joint(i).name for i in range(1, m.njnt))
        if joints != C.JOINT_NAMES or m.nu != C.NUM_JOINTS:
            raise ValueError(f"the MJCF's joints {joints} are not the canonical {C.JOINT_NAMES}")
        actuated = tuple(m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu))
        if actuated != C.JOINT_NAMES:
            raise ValueError(f"the MJCF's motors drive {actuated}, not the canonical order {C.JOINT_NAMES}")

    # ------------------------------------------------------------------------------------ state
    def _read_state(self) -> RobotState:
        d = self.data
        # One copy of everything, then views into it: cheaper than a copy per field.
        raw = np.concatenate((d.qpos, d.qvel, d.actuator_force, d.sensordata))
        at = self._raw_slices
        w, x, y, z = raw[3:7].tolist()
        vx, vy, vz = raw[at["velocity"]].tolist()  # the trunk's world-frame velocity
        contacts = raw[at["contacts"]] > 0.0
        joint_pos = raw[7:19] if self._joint_offset is None else raw[7:19] + self._joint_offset  # the encoders'
        return RobotState(
            joint_pos=joint_pos,
            joint_vel=raw[at["joint_vel"]],
            joint_torque=raw[at["torque"]],
            quat=raw[3:7],
            angular_velocity=raw[at["gyro"]],
            linear_acceleration=raw[at["acc"]],
            linear_velocity=rotate_to_body(w, x, y, z, vx, vy, vz),
            trunk_contact=bool(contacts[4:].any()),
            foot_contact=contacts[:4],
            known_finite=True,  # read after MuJoCo's own NaN / inf checks passed (see _simulate)
        )

    def _noisy(self, state: RobotState) -> RobotState:
        """The reading the policy sees: the true state plus the robot's sensor noise, if asked for."""
        if self.observation_noise == "none":
            return state
        noise = self.np_random.normal(0.0, self._noise_std)
        n = C.NUM_JOINTS
        return RobotState(
            joint_pos=state.joint_pos + noise[:n], joint_vel=state.joint_vel + noise[n:2 * n],
            joint_torque=state.joint_torque, quat=state.quat,
            angular_velocity=state.angular_velocity + noise[2 * n:2 * n + 3],
            linear_acceleration=state.linear_acceleration + noise[2 * n + 3:],
            linear_velocity=state.linear_velocity, trunk_contact=state.trunk_contact,
            foot_contact=state.foot_contact)

    # ------------------------------------------------------------------------------------ physics
    def _simulate(self, targets: np.ndarray) -> bool:
        """Run one policy period; the new targets reach the drives after the episode's delay.

        :return: whether the physics stayed sound (MuJoCo met no NaN, infinite or huge state).
        """
        m, d = self.model, self.data
        instability = self._instability
        warnings_before = instability[0].number + instability[1].number + instability[2].number
        self._pending.append((self._substep + self.action_delay_substeps, targets))
        end = self._substep + self.n_substeps
        while self._substep < end:
            pending = self._pending
            while pending and pending[0][0] <= self._substep:
                d.ctrl[:] = pending.popleft()[1]
            next_change = pending[0][0] if pending and pending[0][0] < end else end
            if self.estimator is None:
                mujoco.mj_step(m, d, nstep=next_change - self._substep)
                self._substep = next_change
            else:  # the estimator reads the sensors at every substep, as the robot's at its IMU rate
                mujoco.mj_step(m, d)
                self._substep += 1
                self._estimate()
        return instability[0].number + instability[1].number + instability[2].number == warnings_before

    def _estimate(self) -> None:
        """One estimator update from the current (noisy) readings; mj_step's sensors lag one substep,
        so the forward pass is brought up to date first.
        """
        mujoco.mj_forward(self.model, self.data)
        reading = self._noisy(self._read_state())
        self.estimator.update(reading.quat, reading.angular_velocity, reading.linear_acceleration,
                              reading.joint_pos, reading.joint_vel, self.model.opt.timestep,
                              effort=reading.joint_torque)

    # ------------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode standing in the nominal pose.

        :param seed: seeds the env's generator (delays, commands, noise, initial pose).
        :param options: ``{"command": (vx, vy)}`` sets TrackXY's command (evaluation);
            ``{"action_delay_substeps": k}`` fixes the episode's delay.
        :return: the first observation and an info dict.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"command", "action_delay_substeps"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: ['action_delay_substeps', 'command']")
        self.core.start_episode(self.np_random, options.get("command"))
        delay = options.get("action_delay_substeps")
        if delay is None:
            low, high = self.delay_range_substeps
            delay = int(self.np_random.integers(low, high + 1))
        elif int(delay) != delay or delay < 0:
            raise ValueError(f"action_delay_substeps must be a whole number >= 0, got {delay!r}")
        self.action_delay_substeps = int(delay)

        m, d = self.model, self.data
        randomized = None
        if self.randomization is not None:
            randomized = self.randomization.draw(self.np_random)
            self.randomization.apply(m, randomized, self.control_dt, d)
            offset = randomized.get("joint_offset")
            self._joint_offset = None if offset is None else np.asarray(offset)
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self._home
        d.qpos[7:] += self.np_random.uniform(-self.reset_noise_scale, self.reset_noise_scale, C.NUM_JOINTS)
        d.ctrl[:] = d.qpos[7:]
        mujoco.mj_forward(m, d)
        self._pending.clear()
        self._substep = 0
        self._needs_reset = False
        if self.estimator is not None:
            self.estimator.reset()
        state = self._read_state()
        obs = self.core.observe(self._noisy(state))
        info = {"command": self.core.command.copy(), "action_delay_substeps": self.action_delay_substeps,
                "position": d.qpos[:3].copy(), "heading": heading(*state.quat.tolist())}
        if randomized is not None:
            info["domain_randomization"] = randomized
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply an action for one policy period.

        :param action: 12 values in [-1, 1] (clipped); NaN, infinite or wrongly shaped raises ValueError
            and changes nothing.
        :return: observation, reward, terminated, truncated (always False: the TimeLimit wrapper
            truncates), info.
        """
        a = self.core.validate_action(action)
        if self._needs_reset:
            raise RuntimeError("the episode has ended; call reset() before step()")
        targets = self.core.joint_targets(a)
        pushed = {} if self.randomization is None else {"push": self.randomization.push(self.np_random, self.data)}
        sound = self._simulate(targets)
        self.core.advance()
        info: dict[str, Any] = {"command": self.core.command.copy(),
                                "action_delay_substeps": self.action_delay_substeps,
                                "action_rate": self.core.action_rate(), **pushed}
        if not sound:
            self._needs_reset = True
            info.update(physics_error=True, observation_valid=False, fell=False, fall_cause=None,
                        safety_trigger=None, reward_terms={}, velocity=np.zeros(3), position=self.data.qpos[:3].copy(),
                        heading=0.0)
            return np.zeros(self.observation_space.shape), 0.0, True, False, info
        state = self._read_state()
        true_velocity = state.linear_velocity
        if self.estimator is not None:
            info["velocity_estimate"] = self.estimator.v
            if self.velocity_source == "estimated":
                state.linear_velocity = info["velocity_estimate"].copy()
        obs, reward, terminated, step_info = self.core.finish_step(state, self._noisy(state), true_velocity)
        self._needs_reset = terminated
        info.update(step_info, physics_error=False, foot_contact=state.foot_contact,
                    position=self.data.qpos[:3].copy(), heading=heading(*state.quat.tolist()))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        """Render the scene from ``camera_name``.

        :return: for ``rgb_array`` an image of shape (height, width, 3), uint8; for ``human`` None (the
            frame goes to MuJoCo's viewer window). Needs a GL context: set ``MUJOCO_GL=egl`` (or
            ``osmesa``) for offscreen rendering on a machine without a display.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        kw = self._ezpickle_kwargs
        if self.render_mode == "human":
            if self._renderer is None:
                from mujoco import viewer

                self._renderer = viewer.launch_passive(self.model, self.data)
            self._renderer.sync()
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=int(kw["height"]), width=int(kw["width"]))
        self._renderer.update_scene(self.data, camera=kw["camera_name"])
        return self._renderer.render()

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
