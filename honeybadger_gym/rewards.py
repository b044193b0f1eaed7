"""The paper's reward table, as small named functions (each logged under ``info["reward_terms"]``).

r = max(r_task + r_yaw + r_upright + r_energy, 0), with r_task one of:

- r_track-x, :func:`track_velocity`: full reward in the band v-bar .. 2 v-bar, falling linearly
  (1 - |v - v-bar| / (2 v-bar)) outside it, and 0 at or below -v-bar and at or above 4 v-bar. It pays
  0.5 for standing still.
- r_max-x, :func:`max_velocity`: (v_x - |v_y|) / v-bar.
- r_track-xy, :func:`track_xy_velocity`: r_track along the commanded direction, minus the speed
  across it (normalised by v-bar), so walking crabwise or drifting is penalised. The released experiments
  used another term instead, :func:`track_xy_error` (``track_xy_reward="release"`` in the envs).

and r_yaw = -c_yaw |omega_z|, r_upright = -c_up (roll^2 + pitch^2), r_energy = -c_e sum(tau^2)
(:func:`yaw_penalty`, :func:`upright_penalty`, :func:`energy_penalty`).
"""

from __future__ import annotations

import math

import numpy as np

from honeybadger_gym import constants as C


def track_velocity(v: float, v_bar: float) -> float:
    """The paper's piecewise tracking term r_track for a velocity ``v`` and a target ``v_bar > 0``.

    :param v: the velocity along the target direction (m/s).
    :param v_bar: the target speed (m/s), positive.
    :return: 1 for v in [v_bar, 2 v_bar]; 0 for v <= -v_bar or v >= 4 v_bar; else 1 - |v - v_bar| / (2 v_bar).
    """
    if not v_bar > 0:
        raise ValueError(f"track_velocity needs a positive target speed, got {v_bar}")
    if v_bar <= v <= 2.0 * v_bar:
        return 1.0
    if v <= -v_bar or v >= 4.0 * v_bar:
        return 0.0
    return 1.0 - abs(v - v_bar) / (2.0 * v_bar)


def max_velocity(vx: float, vy: float, v_bar: float = C.TARGET_VELOCITY) -> float:
    """r_max-x: forward speed minus sideways speed, in units of v-bar.

    :param vx: forward velocity, body frame (m/s).
    :param vy: lateral velocity, body frame (m/s).
    :param v_bar: the normalising speed (m/s).
    :return: (vx - |vy|) / v_bar.
    """
    return (vx - abs(vy)) / v_bar


def track_xy_velocity(vx: float, vy: float, command: np.ndarray, v_norm: float = C.TARGET_VELOCITY) -> float:
    """r_track-xy: r_track of the velocity along the commanded direction, minus the speed across it.

    :param vx: forward velocity, body frame (m/s).
    :param vy: lateral velocity, body frame (m/s).
    :param command: the commanded (v_x, v_y) (m/s).
    :param v_norm: normaliser of the cross-track penalty (m/s).
    :return: r_track(v_parallel, |command|) - |v_perpendicular| / v_norm. For a zero command (standing
        still is the task) it is 1 - |v| / v_norm.
    """
    cx, cy = float(command[0]), float(command[1])
    speed = math.hypot(cx, cy)
    if speed < 1e-6:
        return 1.0 - math.hypot(vx, vy) / v_norm
    ux, uy = cx / speed, cy / speed
    along = vx * ux + vy * uy
    across = -vx * uy + vy * ux
    return track_velocity(along, speed) - abs(across) / v_norm


def track_xy_error(vx: float, vy: float, command: np.ndarray, v_norm: float = C.TARGET_VELOCITY) -> float:
    """The released experiments' TrackXY task term: 1 minus the velocity error's norm in units of ``v_norm``, in [0, 1].

    Not the paper's r_track-xy (:func:`track_xy_velocity`): standing still under a 0.5 m/s command pays 0 here and
    0.5 there, and any step towards the command pays.

    :param vx: forward velocity, body frame (m/s).
    :param vy: lateral velocity, body frame (m/s).
    :param command: the commanded (v_x, v_y) (m/s).
    :param v_norm: the error at which the term reaches 0 (m/s; the release: 0.5).
    :return: clip(1 - ||(vx, vy) - command|| / v_norm, 0, 1).
    """
    error = math.hypot(vx - float(command[0]), vy - float(command[1]))
    return min(max(1.0 - error / v_norm, 0.0), 1.0)


def yaw_penalty(yaw_rate: float, coefficient: float) -> float:
    """:param yaw_rate: omega_z, body frame (rad/s). :param coefficient: c_yaw. :return: -c_yaw |omega_z|."""
    return -coefficient * abs(yaw_rate)


def upright_penalty(roll: float, pitch: float, coefficient: float = C.REWARD_UPRIGHT) -> float:
    """:param roll: rad. :param pitch: rad. :param coefficient: c_up. :return: -c_up (roll^2 + pitch^2)."""
    return -coefficient * (roll * roll + pitch * pitch)


def energy_penalty(torque: np.ndarray, coefficient: float = C.REWARD_ENERGY) -> float:
    """:param torque: joint torques (N m). :param coefficient: c_e. :return: -c_e sum(tau^2)."""
    torque = np.asarray(torque)
    return -coefficient * float(torque @ torque)


def total_reward(terms: dict[str, float], scale: float = 1.0) -> float:
    """The paper's clipped sum.

    :param terms: the reward terms (``task``, ``yaw``, ``upright``, ``energy``).
    :param scale: multiplies the sum before the clip (the paper's release used 10; the paper 1).
    :return: max(scale * sum(terms), 0).
    """
    return max(scale * sum(terms.values()), 0.0)


def track_velocity_array(v: np.ndarray, v_bar: np.ndarray) -> np.ndarray:
    """:func:`track_velocity` element-wise, for arrays of velocities and (positive) target speeds.

    :param v: velocities along the target directions (m/s).
    :param v_bar: the target speeds (m/s), positive, broadcast against ``v``.
    :return: r_track of each pair.
    """
    v, v_bar = np.asarray(v, dtype=float), np.asarray(v_bar, dtype=float)
    ramp = 1.0 - np.abs(v - v_bar) / (2.0 * v_bar)
    inside = (v >= v_bar) & (v <= 2.0 * v_bar)
    outside = (v <= -v_bar) | (v >= 4.0 * v_bar)
    return np.where(inside, 1.0, np.where(outside, 0.0, ramp))


def track_xy_velocity_array(vx: np.ndarray, vy: np.ndarray, command: np.ndarray,
                            v_norm: float = C.TARGET_VELOCITY) -> np.ndarray:
    """:func:`track_xy_velocity` for a batch: ``command`` of shape ``(n, 2)``, ``vx`` and ``vy`` of shape ``(n,)``.

    :param vx: forward velocities, body frame (m/s).
    :param vy: lateral velocities, body frame (m/s).
    :param command: the commanded (v_x, v_y) of each row (m/s).
    :param v_norm: normaliser of the cross-track penalty (m/s).
    :return: r_track-xy of each row (a zero command: 1 - |v| / v_norm).
    """
    vx, vy, command = np.asarray(vx, dtype=float), np.asarray(vy, dtype=float), np.asarray(command, dtype=float)
    cx, cy = command[:, 0], command[:, 1]
    speed = np.hypot(cx, cy)
    moving = speed >= 1e-6
    safe = np.where(moving, speed, 1.0)
    ux, uy = cx / safe, cy / safe
    along, across = vx * ux + vy * uy, -vx * uy + vy * ux
    walking = track_velocity_array(along, safe) - np.abs(across) / v_norm
    return np.where(moving, walking, 1.0 - np.hypot(vx, vy) / v_norm)


def track_xy_error_array(vx: np.ndarray, vy: np.ndarray, command: np.ndarray,
                         v_norm: float = C.TARGET_VELOCITY) -> np.ndarray:
    """:func:`track_xy_error` for a batch (shapes as :func:`track_xy_velocity_array`).

    :param vx: forward velocities, body frame (m/s).
    :param vy: lateral velocities, body frame (m/s).
    :param command: the commanded (v_x, v_y) of each row (m/s).
    :param v_norm: the error at which the term reaches 0 (m/s).
    :return: clip(1 - ||(vx, vy) - command|| / v_norm, 0, 1) of each row.
    """
    command = np.asarray(command, dtype=float)
    error = np.hypot(np.asarray(vx, dtype=float) - command[:, 0], np.asarray(vy, dtype=float) - command[:, 1])
    return np.clip(1.0 - error / v_norm, 0.0, 1.0)
