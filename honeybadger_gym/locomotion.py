"""What the simulated and the real robot share: actions to joint targets, observation, reward, falls, safety.

:class:`LocomotionCore` knows nothing of MuJoCo or ROS 2. A backend reads a :class:`RobotState`
(from mjData in simulation, from ``/joint_states`` and ``/imu`` on the robot), sends the joint
targets it is given, and lets the core do everything else, so what learns in simulation learns on
the robot.

Observation (in this order; each block multiplied by its scale in
:data:`~honeybadger_gym.constants.OBSERVATION_SCALES`, nothing clipped):

=====  ==========================  ====  ==============================================
index  block                       size  meaning
=====  ==========================  ====  ==============================================
0      ``joint_pos``               12    q - q_nominal (rad), canonical joint order
12     ``joint_vel``               12    dq (rad/s)
24     ``prev_action``             12    the previous action, in [-1, 1]
36     ``linear_acceleration``     3     the IMU's specific force, body frame (m/s^2; 9.81 up at rest)
39     ``angular_acceleration``    3     d omega / dt over the last policy period (rad/s^2)
42     ``linear_velocity``         3     trunk velocity, body frame (m/s)
45     ``angular_velocity``        3     the gyro, body frame (rad/s)
48     ``command``                 2     desired (v_x, v_y), body frame (m/s)
50     ``gravity``                 3     the unit gravity vector, body frame
53     ``cpg_phase`` (CPG only)    2     normalised phases of pair A (FR+RL) and pair B (FL+RR)
=====  ==========================  ====  ==============================================
"""

from __future__ import annotations

import math
import threading
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym import rewards
from honeybadger_gym.control.cpg import OFFSET_SPACES, PHASE_OBSERVATIONS, CPGController, TrotCPG
from honeybadger_gym.control.filters import make_filter
from honeybadger_gym.control.jtp import JTPController
from honeybadger_gym.tasks import Task
from honeybadger_gym.validation import check_number, check_vector

#: The control architectures.
CONTROLS: tuple[str, ...] = ("jtp", "cpg")

#: The observation's blocks, in order, with their sizes (the CPG's phases are appended last).
OBSERVATION_BLOCKS: tuple[tuple[str, int], ...] = (
    ("joint_pos", C.NUM_JOINTS),
    ("joint_vel", C.NUM_JOINTS),
    ("prev_action", C.NUM_JOINTS),
    ("linear_acceleration", 3),
    ("angular_acceleration", 3),
    ("linear_velocity", 3),
    ("angular_velocity", 3),
    ("command", 2),
    ("gravity", 3),
)


def observation_slices(control: str) -> dict[str, slice]:
    """Where each block of the observation lies.

    :param control: ``"jtp"`` or ``"cpg"``.
    :return: block name -> slice into the observation vector.
    """
    blocks = list(OBSERVATION_BLOCKS) + ([("cpg_phase", 2)] if control == "cpg" else [])
    out, start = {}, 0
    for name, size in blocks:
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass
class RobotState:
    """One reading of the robot, as both backends provide it.

    :param joint_pos: joint angles (rad), canonical order.
    :param joint_vel: joint velocities (rad/s).
    :param joint_torque: joint torques (N m).
    :param quat: trunk orientation in the world, (w, x, y, z) (the AHRS on the robot).
    :param angular_velocity: the gyro, body frame (rad/s).
    :param linear_acceleration: the accelerometer's specific force, body frame (m/s^2).
    :param linear_velocity: trunk velocity, body frame (m/s): true in simulation, estimated on the robot.
    :param trunk_contact: whether the trunk (or a hip motor beside it) touches the ground.
    :param foot_contact: whether each foot touches the ground, canonical leg order.
    """

    joint_pos: np.ndarray
    joint_vel: np.ndarray
    joint_torque: np.ndarray
    quat: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    linear_velocity: np.ndarray
    trunk_contact: bool = False
    foot_contact: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))
    #: True when the backend already knows every number is finite (MuJoCo checks its state at every
    #: step); None makes :meth:`is_finite` look.
    known_finite: bool | None = None
    _orientation: tuple[float, float, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def orientation(self) -> tuple[float, float, np.ndarray]:
        """Roll, pitch (rad) and the unit gravity vector in the body frame, computed once per reading."""
        if self._orientation is None:
            self._orientation = orientation(self.quat)
        return self._orientation

    def is_finite(self) -> bool:
        """:return: whether every number of the reading is finite."""
        if self.known_finite is not None:
            return self.known_finite
        # A sum is finite only if every term is: one reduction per array instead of a scan each.
        values = np.concatenate((self.joint_pos, self.joint_vel, self.joint_torque, self.quat,
                                 self.angular_velocity, self.linear_acceleration, self.linear_velocity))
        return math.isfinite(float(np.add.reduce(values))) or bool(np.isfinite(values).all())


def world_to_body(quat: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """:param quat: trunk orientation (w, x, y, z). :param vector: a world-frame vector. :return: R^T vector."""
    return rotate_to_body(*quat.tolist(), *vector.tolist())


def rotate_to_body(w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float) -> np.ndarray:
    """:meth:`world_to_body` on plain floats (the backends' hot path): R(w, x, y, z)^T (vx, vy, vz)."""
    return np.array([
        (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
        2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
        2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
    ])


def orientation(quat: np.ndarray) -> tuple[float, float, np.ndarray]:
    """:param quat: trunk orientation (w, x, y, z). :return: roll, pitch (rad, ZYX Euler) and the unit
    gravity vector in the body frame.
    """
    w, x, y, z = quat.tolist()
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    # R^T (0, 0, -1): the third row of the rotation matrix, negated.
    gravity = np.array([2 * (w * y - x * z), -2 * (y * z + w * x), 2 * (x * x + y * y) - 1])
    return roll, pitch, gravity


def make_controller(control: str, control_dt: float, action_filter: str = "one_euro",
                    action_filter_kwargs: Mapping[str, float | str] | None = None,
                    jtp_action_scale: tuple[float, ...] = C.JTP_ACTION_SCALE,
                    cpg_frequency: float = C.CPG_FREQUENCY, cpg_foot_height: float = C.CPG_FOOT_HEIGHT,
                    cpg_offset_bound: tuple[float, ...] | None = None, task: str = "track_x",
                    cpg_phase_observation: str = "phase",
                    cpg_offset_space: str = "cartesian") -> JTPController | CPGController:
    """The control architecture both backends use, with its action filter.

    :param control: ``"jtp"`` (joint target prediction) or ``"cpg"`` (central pattern generator).
    :param control_dt: the policy period (s).
    :param action_filter: ``"one_euro"``, ``"low_pass"`` or ``"none"``.
    :param action_filter_kwargs: the filter's keywords (``start``: where it starts each episode,
        :data:`~honeybadger_gym.control.filters.FILTER_STARTS`).
    :param jtp_action_scale: JTP's phi for (j0, j1, j2) (rad).
    :param cpg_frequency: the trot's frequency (Hz).
    :param cpg_foot_height: the trot's maximum foot height h (m).
    :param cpg_offset_bound: the box of the CPG action's offsets: (x, y, z) per foot (m), or with
        ``cpg_offset_space="joint"`` (j0, j1, j2) per leg (rad). None takes the task's:
        :data:`~honeybadger_gym.constants.CPG_OFFSET_BOUND_OMNI` for TrackXY,
        :data:`~honeybadger_gym.constants.CPG_OFFSET_BOUND` for the forward tasks, and
        :data:`~honeybadger_gym.constants.CPG_JOINT_OFFSET_BOUND` for any task in joint space.
    :param task: the task, for the default offset box.
    :param cpg_phase_observation: how the CPG's clock is observed (``"phase"`` or ``"sin_cos"``; see
        :data:`~honeybadger_gym.control.cpg.PHASE_OBSERVATIONS`).
    :param cpg_offset_space: where the CPG's offsets act, one of :data:`~honeybadger_gym.control.cpg.OFFSET_SPACES`:
        ``"cartesian"`` (the paper's foot offsets, the default) or ``"joint"`` (the released experiments' joint
        offsets after the IK).
    :return: the controller.
    """
    if control not in CONTROLS:
        raise ValueError(f"unknown control {control!r}; choose one of {list(CONTROLS)}")
    # Every keyword is checked whatever the control, so that a wrong one is never silently carried (a bad CPG
    # figure in a JTP env's config would break the day the config is used for the CPG).
    jtp_action_scale = check_vector("jtp_action_scale", jtp_action_scale, 3, 0.0, math.pi, low_open=True, unit="rad")
    cpg_frequency = check_number("cpg_frequency", cpg_frequency, 0.0, 0.5 / control_dt, low_open=True, unit="Hz")
    cpg_foot_height = check_number("cpg_foot_height", cpg_foot_height, 0.0, 0.3, unit="m")
    if cpg_offset_bound is not None:
        unit = "rad" if cpg_offset_space == "joint" else "m"
        cpg_offset_bound = check_vector("cpg_offset_bound", cpg_offset_bound, 3, 0.0, 1.0, unit=unit)
    if not isinstance(action_filter_kwargs, (Mapping, type(None))):
        raise ValueError(f"action_filter_kwargs must be a dict of the filter's keywords, got {action_filter_kwargs!r}")
    filter_kwargs = {key: value if key == "start" else check_number(f"action_filter_kwargs[{key!r}]", value, 0.0)
                     for key, value in (action_filter_kwargs or {}).items()}
    filt = make_filter(action_filter, control_dt, **filter_kwargs)
    if control == "jtp":
        return JTPController(filt, jtp_action_scale)
    from honeybadger_gym.kinematics import HoneyBadgerKinematics

    if cpg_offset_bound is None and cpg_offset_space == "joint":
        cpg_offset_bound = C.CPG_JOINT_OFFSET_BOUND
    elif cpg_offset_bound is None:
        cpg_offset_bound = C.CPG_OFFSET_BOUND_OMNI if task == "track_xy" else C.CPG_OFFSET_BOUND
    return CPGController(filt, TrotCPG(cpg_frequency, control_dt, cpg_foot_height), HoneyBadgerKinematics(),
                         cpg_offset_bound, cpg_phase_observation, cpg_offset_space)


def mirror_joint_permutation() -> np.ndarray:
    """The left <-> right swap of the canonical joint order: each leg's joints go to the leg on the other side
    (``fr`` <-> ``fl``, ``rl`` <-> ``rr``), joint for joint.

    :return: ``perm`` with ``mirrored[i] = x[perm[i]]``, 12 indices.
    """
    other = {"l": "r", "r": "l"}
    legs = [C.LEG_NAMES.index(leg[:-1] + other[leg[-1]]) for leg in C.LEG_NAMES]
    return np.array([C.JOINTS_PER_LEG * legs[leg] + j for leg in range(len(legs)) for j in range(C.JOINTS_PER_LEG)])


@dataclass(frozen=True)
class MirrorMaps:
    """The robot's left-right mirror symmetry (the trunk's x-z plane), as signed permutations of the observation
    and of the action: ``mirrored[..., i] = sign[i] * x[..., perm[i]]``.

    The sim is exactly mirror-symmetric (``tests/test_env.py``): the mirrored actions from the mirrored state give
    the mirrored observations and the same reward, so a transition ``(o, a, r, o')`` of the env implies the
    transition ``(M o, M a, r, M o')``. :class:`sb3_crossq_loco.CrossQ` uses that with
    ``MirrorReplayBuffer`` and its symmetric actor (they read these maps from the env's ``mirror_maps`` attribute).

    :param observation_perm: the observation's permutation.
    :param observation_sign: the observation's signs (+-1).
    :param action_perm: the action's permutation.
    :param action_sign: the action's signs (+-1).
    """

    observation_perm: np.ndarray
    observation_sign: np.ndarray
    action_perm: np.ndarray
    action_sign: np.ndarray

    def observation(self, obs: np.ndarray) -> np.ndarray:
        """:param obs: observations, the last axis the observation vector. :return: their mirror images."""
        return np.asarray(obs)[..., self.observation_perm] * self.observation_sign

    def action(self, action: np.ndarray) -> np.ndarray:
        """:param action: actions, the last axis the action vector. :return: their mirror images."""
        return np.asarray(action)[..., self.action_perm] * self.action_sign


def mirror_maps(control: str, cpg_offset_space: str = "cartesian", cpg_phase_observation: str = "phase") -> MirrorMaps:
    """The left-right mirror of the observation (module docstring's layout) and of the action.

    Joint angles, velocities and JTP's actions mirror with the legs swapped and the sign flipped (the MAB joint
    convention: a left joint turns the other way from the right one, the nominal pose (0.05, 0.7, -1.4) against
    (-0.05, -0.7, 1.4)); so do the CPG's joint offsets (``cpg_offset_space="joint"``). The CPG's Cartesian offsets
    swap feet and flip y. Body-frame vectors flip y (accelerometer, velocity, command, gravity); the angular ones
    flip x and z (gyro, its derivative). The mirror of the CPG's pair A (FR + RL) is pair B (FL + RR), half a cycle
    on: the observed phases swap, or (``"sin_cos"``, pair A's angle) both change sign.

    :param control: ``"jtp"`` or ``"cpg"``.
    :param cpg_offset_space: the CPG's offset space (``"cartesian"`` or ``"joint"``).
    :param cpg_phase_observation: how the CPG's clock is observed (``"phase"`` or ``"sin_cos"``).
    :return: the maps.
    """
    if control not in CONTROLS:
        raise ValueError(f"unknown control {control!r}; choose one of {list(CONTROLS)}")
    if cpg_offset_space not in OFFSET_SPACES:
        raise ValueError(f"unknown cpg_offset_space {cpg_offset_space!r}; choose one of {list(OFFSET_SPACES)}")
    if cpg_phase_observation not in PHASE_OBSERVATIONS:
        raise ValueError(f"unknown cpg_phase_observation {cpg_phase_observation!r}; "
                         f"choose one of {list(PHASE_OBSERVATIONS)}")
    joints = mirror_joint_permutation()
    polar, axial = np.array([1.0, -1.0, 1.0]), np.array([-1.0, 1.0, -1.0])
    if control == "cpg" and cpg_offset_space == "cartesian":
        action_sign = np.tile(polar, len(C.LEG_NAMES))
    else:  # JTP's joints, or the CPG's joint offsets: the MAB convention
        action_sign = -np.ones(C.NUM_JOINTS)
    vector_signs = {"linear_acceleration": polar, "angular_acceleration": axial, "linear_velocity": polar,
                    "angular_velocity": axial, "command": polar[:2], "gravity": polar}
    slices = observation_slices(control)
    size = max(s.stop for s in slices.values())
    perm, sign = np.arange(size), np.ones(size)
    for name, where in slices.items():
        if name in ("joint_pos", "joint_vel", "prev_action"):
            perm[where] = where.start + joints
            sign[where] = action_sign if name == "prev_action" else -1.0
        elif name in vector_signs:
            sign[where] = vector_signs[name]
        elif cpg_phase_observation == "phase":  # cpg_phase: (psi_A, psi_B) -> (psi_B, psi_A)
            perm[where] = where.start + np.array([1, 0])
        else:  # "sin_cos": pair A's angle + pi
            sign[where] = -1.0
    return MirrorMaps(perm, sign, joints.copy(), action_sign)


@dataclass(frozen=True)
class CommandRelabeling:
    """How a TrackXY transition reads under another command: hindsight relabelling of the velocity command.

    The command is part of the observation and of the reward only: the robot's motion does not depend on it (the
    physics, the falls and the episode's end are the same under any command). So a transition ``(o, a, r, o')``
    recorded under command ``c`` is also a transition under any other command ``c'``: ``o`` and ``o'`` with ``c'``
    written into their command block, and the reward recomputed for ``c'`` from what the step stored in its info
    (:data:`INFO_KEY`: the body-frame ``(v_x, v_y)`` the task term was computed on, and the sum of the other
    terms, which do not depend on the command). :class:`sb3_crossq_loco.CrossQ` uses that with
    ``CommandRelabelingReplayBuffer`` (it reads this from the env's ``command_relabeling`` attribute): not the paper's
    CrossQ, an option of ours.

    :param command_index: the observation indices of the command's (v_x, v_y).
    :param command_obs_scale: the observation's scale of those two entries.
    :param command_low: the lower end of the commands drawn for relabelling, for v_x and v_y alike (m/s).
    :param command_high: their upper end (m/s): the task's own U(low, high)^2.
    :param reward_scale: the env's factor before the max(., 0) clip.
    :param task_reward: TrackXY's task term, ``"paper"`` (r_track-xy) or ``"release"``.
    :param v_norm: the task term's normaliser (m/s).
    """

    #: The step info's key of the stored ``(v_x, v_y, other terms)``.
    INFO_KEY = "command_relabel"
    #: How many figures each step stores under :data:`INFO_KEY`.
    STORED_SIZE = 3

    command_index: np.ndarray
    command_obs_scale: np.ndarray
    command_low: float
    command_high: float
    reward_scale: float
    task_reward: str = "paper"
    v_norm: float = C.TARGET_VELOCITY

    def commands(self, uniform: np.ndarray) -> np.ndarray:
        """:param uniform: U(0, 1) draws, shape ``(n, 2)``. :return: commands from the task's square, ``(n, 2)``."""
        return self.command_low + (self.command_high - self.command_low) * np.asarray(uniform, dtype=float)

    def rewards(self, stored: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """The env's reward of stored steps under other commands.

        :param stored: the steps' :data:`INFO_KEY` values, shape ``(n, 3)``: v_x, v_y, the sum of the non-task terms.
        :param commands: the commands, shape ``(n, 2)`` (m/s).
        :return: max(reward_scale * (r_task(v, command) + others), 0), shape ``(n,)``: the env's reward exactly.
        """
        stored = np.asarray(stored, dtype=float)
        task_term = rewards.track_xy_error_array if self.task_reward == "release" else rewards.track_xy_velocity_array
        task = task_term(stored[:, 0], stored[:, 1], commands, self.v_norm)
        return np.maximum(self.reward_scale * (task + stored[:, 2]), 0.0)


class SlidingMean:
    """The mean of the last ``size`` samples pushed (of all pushed so far while fewer have come).

    :param size: the window's length in samples (at least 1).
    """

    def __init__(self, size: int) -> None:
        self._values = np.zeros(max(1, int(size)))
        self._sum = 0.0
        self.count = 0

    @property
    def size(self) -> int:
        """The window's length in samples."""
        return len(self._values)

    @property
    def full(self) -> bool:
        """Whether ``size`` samples have come since the last :meth:`reset`."""
        return self.count >= len(self._values)

    def reset(self) -> None:
        """Forget every sample."""
        self._values[:] = 0.0
        self._sum = 0.0
        self.count = 0

    def push(self, value: float) -> float:
        """:param value: the new sample. :return: the mean of the window after it."""
        values = self._values
        k = self.count % len(values)
        self._sum += value - values[k]
        values[k] = value
        self.count += 1
        return self._sum / min(self.count, len(values))


class LocomotionCore:
    """Turns actions into joint targets and robot states into observations, rewards and episode ends.

    :param task: the task (command and task reward).
    :param controller: the control architecture (:class:`JTPController` or :class:`CPGController`).
    :param control_dt: the policy period (s).
    :param observation_scales: per-block scales, overriding
        :data:`~honeybadger_gym.constants.OBSERVATION_SCALES` where given.
    :param reward_scale: multiplies the reward's sum before the max(., 0) clip.
    :param upright_coefficient: c_up of r_upright.
    :param energy_coefficient: c_e of r_energy.
    :param fall_tilt: roll or pitch beyond this ends the episode as a fall (rad).
    :param fall_angular_speed: a trunk angular speed above this ends the episode as a fall (rad/s).
    :param terminate_on_trunk_contact: whether the trunk touching the ground is a fall.
    :param joint_limit_margin: a joint within this of its limit is a safety trigger (rad).
    :param terminate_on_safety: whether a safety trigger ends the episode.
    :param safety_tilt: roll or pitch beyond this is a safety trigger (rad); None: not checked (the
        simulation counts it as a fall only; the robot also stops its motors).
    :param safety_angular_speed: a trunk angular speed beyond this is a safety trigger (rad/s); None: not checked.
    :param safety_torque: a measured joint torque beyond this is a safety trigger (N m); None: not checked.
    :param yaw_rate_window: 0 (the paper's r_yaw): r_yaw charges each step's |omega_z|. Above 0 (s, not
        the paper's): r_yaw charges |mean omega_z| over the last ``yaw_rate_window`` seconds of the
        episode (fewer at its start), so a steady turn costs in proportion to its rate while the
        gait's own yaw rocking, which averages out over a gait cycle, costs nothing.
    :param action_gain: the policy's action is multiplied by this and clipped to [-1, 1] before anything else sees
        it (the controller, the previous action of the observation, the action rate). 1 (the default, the released
        experiments'): the controller's box (JTP's +-phi) is reached at |a| = 1. Above 1 (ours; "offsets ...
        clipped to a maximum deviation phi" in the paper's words): it is reached at |a| = 1 / gain, where a
        tanh-squashed policy's mean can get to (the docs' research log, MaxX-JTP).

    The attribute ``mirror`` holds the observation's and the action's left-right mirror (:class:`MirrorMaps`);
    ``relabeling`` how a TrackXY step reads under another command (:class:`CommandRelabeling`; None for the
    forward tasks), whose stored figures each TrackXY step's info carries under ``CommandRelabeling.INFO_KEY``.
    """

    def __init__(self, task: Task, controller: JTPController | CPGController, control_dt: float,
                 observation_scales: Mapping[str, float] | None = None, reward_scale: float = 1.0,
                 upright_coefficient: float = C.REWARD_UPRIGHT, energy_coefficient: float = C.REWARD_ENERGY,
                 fall_tilt: float = C.FALL_TILT, fall_angular_speed: float = C.FALL_ANGULAR_SPEED,
                 terminate_on_trunk_contact: bool = True, joint_limit_margin: float = C.JOINT_LIMIT_MARGIN,
                 terminate_on_safety: bool = True, safety_tilt: float | None = None,
                 safety_angular_speed: float | None = None, safety_torque: float | None = None,
                 yaw_rate_window: float = 0.0, action_gain: float = 1.0) -> None:
        self.task, self.controller, self.control_dt = task, controller, control_dt
        # What the reward, the falls and the safety read: finite numbers in range, checked before any step.
        self.action_gain = check_number("action_gain", action_gain, 0.0, low_open=True)
        self.yaw_rate_window = check_number("yaw_rate_window", yaw_rate_window, 0.0, unit="s")
        reward_scale = check_number("reward_scale", reward_scale, 0.0, low_open=True)
        upright_coefficient = check_number("upright_coefficient", upright_coefficient, 0.0)
        energy_coefficient = check_number("energy_coefficient", energy_coefficient, 0.0)
        fall_tilt = check_number("fall_tilt", fall_tilt, 0.0, math.pi, low_open=True, unit="rad")
        fall_angular_speed = check_number("fall_angular_speed", fall_angular_speed, 0.0, low_open=True, unit="rad/s")
        joint_limit_margin = check_number("joint_limit_margin", joint_limit_margin, 0.0, 0.5, unit="rad")
        if safety_tilt is not None:
            safety_tilt = check_number("safety_tilt", safety_tilt, 0.0, math.pi, low_open=True, unit="rad")
        if safety_angular_speed is not None:
            safety_angular_speed = check_number("safety_angular_speed", safety_angular_speed, 0.0, low_open=True,
                                                unit="rad/s")
        if safety_torque is not None:
            safety_torque = check_number("safety_torque", safety_torque, 0.0, low_open=True, unit="N m")
        self._yaw_rate = SlidingMean(int(round(self.yaw_rate_window / control_dt)))
        self.safety_tilt, self.safety_angular_speed = safety_tilt, safety_angular_speed
        self.safety_torque = safety_torque
        control = "cpg" if isinstance(controller, CPGController) else "jtp"
        self.slices = observation_slices(control)
        self.observation_size = max(s.stop for s in self.slices.values())
        scales = dict(C.OBSERVATION_SCALES)
        unknown = set(observation_scales or {}) - set(scales)
        if unknown:
            raise ValueError(f"unknown observation_scales keys {sorted(unknown)}; valid: {sorted(scales)}")
        scales.update({name: check_number(f"observation_scales[{name!r}]", value)
                       for name, value in (observation_scales or {}).items()})
        self.scale_vector = np.empty(self.observation_size)
        for name, where in self.slices.items():
            self.scale_vector[where] = scales[name]
        self.reward_scale, self.upright_coefficient = reward_scale, upright_coefficient
        self.energy_coefficient = energy_coefficient
        self.fall_tilt, self.fall_angular_speed = fall_tilt, fall_angular_speed
        self.terminate_on_trunk_contact = terminate_on_trunk_contact
        self.terminate_on_safety = terminate_on_safety
        self.safe_lower = C.JOINT_LOWER + joint_limit_margin
        self.safe_upper = C.JOINT_UPPER - joint_limit_margin
        self.command = np.zeros(2)
        self._command_clip_warned = False
        self._command_lock = threading.Lock()
        self.prev_action = np.zeros(C.NUM_JOINTS)
        self.action = np.zeros(C.NUM_JOINTS)
        self._prev_gyro: np.ndarray | None = None
        self._has_phase = "cpg_phase" in self.slices
        if isinstance(controller, CPGController):
            self.mirror = mirror_maps(control, controller.offset_space, controller.phase_observation)
        else:
            self.mirror = mirror_maps(control)
        self.relabeling: CommandRelabeling | None = None
        if task.name == "track_xy":
            where = self.slices["command"]
            self.relabeling = CommandRelabeling(
                command_index=np.arange(where.start, where.stop), command_obs_scale=self.scale_vector[where].copy(),
                command_low=float(task.command_range[0]), command_high=float(task.command_range[1]),
                reward_scale=float(reward_scale), task_reward=task.track_xy_reward, v_norm=task.target_velocity)
        # JTP's targets stay in nominal +- phi (the filters average actions in [-1, 1]): when that box
        # lies inside the joint ranges, clipping the targets again would change nothing.
        self._clip_targets = not (isinstance(controller, JTPController) and bool(
            np.all(C.NOMINAL_JOINT_POS - controller.scale >= C.JOINT_LOWER)
            and np.all(C.NOMINAL_JOINT_POS + controller.scale <= C.JOINT_UPPER)))
        self._zero3 = np.zeros(3)
        self._inv_dt = 1.0 / control_dt
        # the curriculum's bookkeeping: the best sliding-window mean of the velocity along the command
        self._track_velocity = task.curriculum is not None
        self._speed_along = SlidingMean(int(round(C.CURRICULUM_WINDOW_S / control_dt)))
        self.peak_speed_along = -math.inf
        self.episode_steps = 0

    # ---------------------------------------------------------------------------------- episode
    def reset(self, command: np.ndarray) -> None:
        """Start an episode under ``command``: the previous action is zero, filters and clocks restart."""
        self.command = np.asarray(command, dtype=float).copy()
        self.prev_action = np.zeros(C.NUM_JOINTS)
        self.action = np.zeros(C.NUM_JOINTS)
        self._prev_gyro = None
        self._yaw_rate.reset()
        self.controller.reset()

    def set_command(self, command: object) -> np.ndarray:
        """Change the velocity command while an episode runs: the observation's command block and the reward use it
        from the next step on (thread-safe: a step's observation and reward read one command). TrackXY: (v_x, v_y);
        TrackX: v-bar, the target (its v_y is clipped to 0). A command outside the task's range
        (:meth:`~honeybadger_gym.tasks.Task.command_bounds`) is clipped to it, with a warning the first time.

        :param command: (v_x, v_y), m/s.
        :return: the command as applied (clipped).
        :raises ValueError: for MaxX (no command), or anything but two finite numbers.
        """
        (x_low, x_high), (y_low, y_high) = self.task.command_bounds()
        value = np.asarray(command, dtype=float).reshape(-1)
        if value.shape != (2,) or not np.isfinite(value).all():
            raise ValueError(f"a command must be two finite numbers (v_x, v_y), got {command!r}")
        clipped = np.array([min(max(value[0], x_low), x_high), min(max(value[1], y_low), y_high)])
        if not np.array_equal(clipped, value) and not self._command_clip_warned:
            self._command_clip_warned = True
            warnings.warn(f"command ({value[0]:g}, {value[1]:g}) m/s is outside the {self.task.name} task's range "
                          f"(v_x in [{x_low:g}, {x_high:g}], v_y in [{y_low:g}, {y_high:g}]): clipped to "
                          f"({clipped[0]:g}, {clipped[1]:g})", RuntimeWarning, stacklevel=3)
        with self._command_lock:
            if self.task.name == "track_x":
                self.task.target_velocity = float(clipped[0])
            self.command = clipped
        return clipped.copy()

    def start_episode(self, rng: np.random.Generator, command: object = None) -> np.ndarray:
        """End the previous episode (the curriculum learns from it), draw a command and :meth:`reset`.

        :param rng: the env's generator.
        :param command: a fixed command (``reset(options={"command": ...})``), or None to draw one.
        :return: the episode's command.
        """
        if self.episode_steps:
            self.task.end_episode(self.peak_speed_along, self.episode_steps)
        command = self.task.sample_command(rng, command)
        self.reset(command)
        self._speed_along.reset()
        self.peak_speed_along = -math.inf
        self.episode_steps = 0
        return command

    def _track_speed_along(self, velocity: np.ndarray) -> None:
        """Update the episode's best ``CURRICULUM_WINDOW_S`` mean of the velocity along the command."""
        speed = math.hypot(self.command[0], self.command[1])
        along = (velocity[0] * self.command[0] + velocity[1] * self.command[1]) / speed if speed > 0 else 0.0
        mean = self._speed_along.push(along)
        if self._speed_along.full:
            self.peak_speed_along = max(self.peak_speed_along, mean)

    def finish_step(self, state: RobotState, observed: RobotState,
                    true_velocity: np.ndarray) -> tuple[np.ndarray, float, bool, dict]:
        """Everything after a policy period, for both backends: observation, reward, episode end.

        :param state: the reading the reward and the episode end are computed on.
        :param observed: the reading the policy sees (``state`` with sensor noise, or ``state`` itself).
        :param true_velocity: the best known body-frame velocity (true in simulation), for the
            curriculum and ``info["velocity"]``.
        :return: observation, reward, terminated, and the info keys ``fell``, ``fall_cause``,
            ``safety_trigger``, ``reward_terms``, ``velocity``, ``command`` (the one this step's observation and reward
            read); for TrackXY also ``command_relabel``
            (:class:`CommandRelabeling`'s v_x, v_y and other terms); with the omnidirectional curriculum also
            ``curriculum_open_bins``, the number of open bins of the (left, right) half circles.
        """
        with self._command_lock:  # a command set from another thread (live commands) applies to a whole step
            command = self.command.copy()
            obs = self.observe(observed)
            yaw_rate = self._yaw_rate.push(float(state.angular_velocity[2])) if self.yaw_rate_window > 0 else None
            reward, terms, fall, safety = self.evaluate(state, yaw_rate)
        terminated = fall is not None or (safety is not None and self.terminate_on_safety)
        if self._track_velocity:
            self._track_speed_along(true_velocity)
        self.episode_steps += 1
        info = {"fell": fall is not None, "fall_cause": fall, "safety_trigger": safety, "reward_terms": terms,
                "velocity": true_velocity, "command": command}
        if self.relabeling is not None:
            velocity = state.linear_velocity
            others = sum(value for name, value in terms.items() if name != "task")  # none of them reads the command
            info[CommandRelabeling.INFO_KEY] = np.array([velocity[0], velocity[1], others])
        if self._track_velocity:
            bins = self.task.curriculum.open_bins  # type: ignore[union-attr]
            info["curriculum_open_bins"] = (bins["left"], bins["right"])
        return obs, reward, terminated, info

    # ---------------------------------------------------------------------------------- action
    @staticmethod
    def validate_action(action: np.ndarray) -> np.ndarray:
        """Check an action before anything moves.

        :param action: the policy's action.
        :return: the action as a float array, clipped to [-1, 1].
        :raises ValueError: for a wrong shape or a NaN or infinite value; nothing is changed then.
        """
        a = np.asarray(action, dtype=float)
        if a.shape != (C.NUM_JOINTS,):
            raise ValueError(f"action must have shape ({C.NUM_JOINTS},), got {a.shape}")
        if not math.isfinite(float(np.add.reduce(a))):  # one reduction; a sum is finite if every term is
            bad = [C.JOINT_NAMES[i] for i in np.flatnonzero(~np.isfinite(a))]
            if bad:
                raise ValueError(f"action has NaN or infinite values at {bad}")
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """The joint targets for a validated action, clipped to the joint ranges.

        :param action: the action, from :meth:`validate_action`.
        :return: joint position targets (rad).
        """
        if self.action_gain != 1.0:
            action = np.minimum(np.maximum(self.action_gain * action, -1.0), 1.0)
        self.prev_action = self.action
        self.action = action
        targets = self.controller.joint_targets(action)
        if self._clip_targets:
            targets = np.minimum(np.maximum(targets, C.JOINT_LOWER), C.JOINT_UPPER)
        return targets

    def advance(self) -> None:
        """One policy period has passed (the CPG's clock moves on)."""
        self.controller.advance()

    # ---------------------------------------------------------------------------------- reading
    def observe(self, state: RobotState) -> np.ndarray:
        """The observation for a (possibly noisy) state reading; see the module docstring for the layout.

        :param state: the reading.
        :return: the observation vector (a new array).
        """
        gyro = state.angular_velocity
        angular_acc = self._zero3 if self._prev_gyro is None else (gyro - self._prev_gyro) * self._inv_dt
        self._prev_gyro = np.array(gyro, dtype=float)
        parts = [state.joint_pos - C.NOMINAL_JOINT_POS, state.joint_vel,
                 self.action,  # the action that led to this state: the next step's previous action
                 state.linear_acceleration, angular_acc, state.linear_velocity, gyro, self.command,
                 state.orientation()[2]]
        if self._has_phase:
            parts.append(self.controller.observation())
        return np.concatenate(parts) * self.scale_vector

    def reward(self, state: RobotState) -> tuple[float, dict[str, float]]:
        """The paper's reward for a state.

        :param state: the reading the reward is computed on (the true state in simulation).
        :return: the clipped reward and its terms.
        """
        reward, terms, _, _ = self.evaluate(state)
        return reward, terms

    def evaluate(self, state: RobotState,
                 yaw_rate: float | None = None) -> tuple[float, dict[str, float], str | None, str | None]:
        """Reward, fall and safety of a state in one pass (the orientation is decomposed once).

        :param state: the reading (the true state in simulation).
        :param yaw_rate: the omega_z that r_yaw charges (rad/s); None: the state's own.
        :return: the clipped reward, its terms, the fall cause (``"tilt"``, ``"angular_speed"``,
            ``"trunk_contact"`` or None) and the safety trigger (``"nan"``, ``"joint_limit:<joint>"`` or None).
        """
        roll, pitch, _ = state.orientation()
        vel, gyro = state.linear_velocity, state.angular_velocity
        vx, vy = float(vel[0]), float(vel[1])
        terms = {
            "task": self.task.task_reward(vx, vy, self.command),
            "yaw": rewards.yaw_penalty(float(gyro[2]) if yaw_rate is None else yaw_rate, self.task.yaw_coefficient),
            "upright": rewards.upright_penalty(roll, pitch, self.upright_coefficient),
            "energy": rewards.energy_penalty(state.joint_torque, self.energy_coefficient),
        }
        fall = None
        if abs(roll) > self.fall_tilt or abs(pitch) > self.fall_tilt:
            fall = "tilt"
        elif math.sqrt(float(gyro @ gyro)) > self.fall_angular_speed:
            fall = "angular_speed"
        elif self.terminate_on_trunk_contact and state.trunk_contact:
            fall = "trunk_contact"
        return rewards.total_reward(terms, self.reward_scale), terms, fall, self.safety_trigger(state)

    def fall_cause(self, state: RobotState) -> str | None:
        """:return: why the robot counts as fallen (``"tilt"``, ``"angular_speed"``, ``"trunk_contact"``), or None."""
        return self.evaluate(state)[2]

    def safety_trigger(self, state: RobotState) -> str | None:
        """The first safety cause of a reading, or None.

        :param state: the reading.
        :return: ``"nan"``, ``"joint_limit:<joint>"``, and where their limits are set ``"tilt"``,
            ``"angular_speed"`` or ``"torque:<joint>"``.
        """
        if not state.is_finite():
            return "nan"
        excess = np.maximum(self.safe_lower - state.joint_pos, state.joint_pos - self.safe_upper)
        if excess.max() > 0.0:
            return f"joint_limit:{C.JOINT_NAMES[int(excess.argmax())]}"
        if self.safety_tilt is not None:
            roll, pitch, _ = state.orientation()
            if abs(roll) > self.safety_tilt or abs(pitch) > self.safety_tilt:
                return "tilt"
        if self.safety_angular_speed is not None:
            gyro = state.angular_velocity
            if math.sqrt(float(gyro @ gyro)) > self.safety_angular_speed:
                return "angular_speed"
        if self.safety_torque is not None:
            torque = np.abs(state.joint_torque)
            if torque.max() > self.safety_torque:
                return f"torque:{C.JOINT_NAMES[int(torque.argmax())]}"
        return None

    def action_rate(self) -> float:
        """:return: the squared action-rate norm ||a_t - a_{t-1}||^2 of the last step."""
        diff = self.action - self.prev_action
        return float(diff @ diff)
