"""Trunk velocity estimation: a Kalman filter fusing the IMU with leg odometry, as on the robot.

The robot has no sensor for its trunk velocity. :class:`VelocityEstimator` estimates it, with the same code in the
simulated envs (``velocity_source="estimated"``, at every 5 ms physics substep) and on the robot (at its IMU's
200 Hz), from what the robot has: the AHRS quaternion, the gyro, the accelerometer, and the joints' angles,
velocities and efforts (``sensor_msgs/JointState``).

- **Prediction:** the IMU's acceleration, dv/dt = f + R^T g - omega x v (f the accelerometer's specific force),
  integrated over time (it drifts on its own).
- **Leg odometry:** a standing foot does not move, so the trunk moves opposite to it. The foot is a sphere of radius
  r that rolls: its *contact point* is still, not its centre, which moves at omega_calf x (r up) (omega_calf = the
  gyro plus the leg's joint rates through the calf's rotational Jacobian). So foot i measures
  v_i = -(omega x p_i + J_i dq_i) + omega_calf x (r up) (Pinocchio's foot kinematics; the last term is the rolling
  correction, ``rolling=False`` leaves it out).
- **Which feet stand:** the robot has no foot contact sensors. ``contact="effort"`` (the default) reads each leg's
  ground force from its joint efforts, F_i = -(J_i^T)^-1 tau_i (static: the leg's own weight and inertia neglected),
  and trusts a foot by a sigmoid of its vertical part (``force_threshold``, ``force_width``); ``contact="height"``
  trusts the feet lowest along gravity (:func:`stance_weights`), which needs no effort but also trusts a moving foot
  while the trot is airborne.
- **Rejecting slipping and swinging feet:** a foot whose odometry disagrees with the prediction by more than
  ``gate`` standard deviations (the filter's covariance plus ``gate_noise``) is left out of the update: a foot just
  touching down or lifting off still slides at 0.2 to 1.2 m/s. Should the gate refuse more contact than it keeps for
  ``lock_time`` (a wrong prediction: a restart while walking), the covariance is widened and every foot is kept once.
- **Correction:** one Kalman update with the weighted mean of the kept feet, its noise ``odometry_noise^2 / W`` for
  a total contact weight W (the same as one update per foot).

Measured in simulation (``benchmarks/velocity_estimation.py``, the robot's sensor noise, open-loop gaits from
standing to 1.5 m/s of both controls, sideways and diagonal): bias and RMS of v_x and v_y. The model behind the
previous default (the lowest feet, no rolling correction, no gate) read a 1.0 m/s JTP trot about 0.6 m/s low.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.kinematics import HoneyBadgerKinematics, rotation_matrix


def stance_weights(feet: np.ndarray, quat: np.ndarray, height_scale: float = 0.01) -> np.ndarray:
    """How likely each foot stands on the ground, from how low it is along gravity.

    :param feet: foot positions in the body frame, shape (4, 3) (m).
    :param quat: trunk orientation (w, x, y, z).
    :param height_scale: the weight falls by e for every this much a foot is above the lowest (m).
    :return: weights in (0, 1], 1 for the lowest foot.
    """
    height = feet @ rotation_matrix(np.asarray(quat, dtype=float))[2]  # world z of each foot, up to an offset
    return np.exp(-(height - height.min()) / height_scale)


def leg_odometry(kinematics: HoneyBadgerKinematics, joint_pos: np.ndarray, joint_vel: np.ndarray,
                 angular_velocity: np.ndarray, contact: Sequence[float] | None = None,
                 quat: np.ndarray | None = None, height_scale: float = 0.01) -> np.ndarray:
    """The trunk velocity (body frame) implied by still feet.

    :param kinematics: the legs' kinematics.
    :param joint_pos: joint angles (rad).
    :param joint_vel: joint velocities (rad/s).
    :param angular_velocity: the gyro, body frame (rad/s).
    :param contact: weight of each foot (1 in contact, 0 in the air); None: :func:`stance_weights` if
        ``quat`` is given, else all four feet alike.
    :param quat: trunk orientation (w, x, y, z), for :func:`stance_weights`.
    :param height_scale: see :func:`stance_weights`.
    :return: the body-frame velocity (m/s), the weighted mean over the feet of -(omega x p_i + J_i dq).
    """
    feet = kinematics.foot_positions(joint_pos)
    jac = kinematics.foot_jacobians(joint_pos)
    per_foot = -(np.cross(angular_velocity, feet) + jac @ joint_vel)
    if contact is not None:
        weights = np.asarray(contact, dtype=float)
    elif quat is not None:
        weights = stance_weights(feet, quat, height_scale)
    else:
        weights = np.ones(4)
    if weights.sum() <= 0:
        return per_foot.mean(axis=0)
    return (weights[:, None] * per_foot).sum(axis=0) / weights.sum()


#: The foot sphere's radius, the rolling correction's r (m): the model's own, one source of truth.
FOOT_RADIUS = C.FOOT_RADIUS
#: The ways :class:`VelocityEstimator` tells the standing feet.
CONTACT_MODES = ("effort", "height")
_G = 9.81


def _inverse3(a: list[list[float]]) -> list[list[float]]:
    """The inverse of a 3 x 3 matrix of plain floats (adjugate over determinant)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c00, c01, c02 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    d = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    return [[c00 * d, (a02 * a21 - a01 * a22) * d, (a01 * a12 - a02 * a11) * d],
            [c01 * d, (a00 * a22 - a02 * a20) * d, (a02 * a10 - a00 * a12) * d],
            [c02 * d, (a01 * a20 - a00 * a21) * d, (a00 * a11 - a01 * a10) * d]]


class VelocityEstimator:
    """Kalman filter of the trunk's body-frame velocity from the IMU and leg odometry (see the module docstring).

    The 3 x 3 algebra runs on plain Python floats: an update costs about 70 us, a fifth of it Pinocchio's.

    :param kinematics: the legs' kinematics (Pinocchio), built once and shared.
    :param acceleration_noise: process noise: the standard deviation of the acceleration the prediction integrates,
        model error included (m/s^2).
    :param odometry_noise: measurement noise of one fully trusted foot's odometry (m/s).
    :param use_odometry: False integrates the IMU alone (the paper's comparison: it drifts).
    :param contact: how the standing feet are told, one of :data:`CONTACT_MODES`: ``"effort"`` (ground force from
        the joint efforts; an update without efforts falls back to ``"height"``) or ``"height"``.
    :param rolling: correct the odometry for the foot sphere's rolling (the contact point is still, not the centre).
    :param gate: leave out a foot whose odometry lies more than this many standard deviations from the prediction;
        None keeps every foot.
    :param gate_noise: added to the prediction's standard deviation for the gate (m/s).
    :param force_threshold: the vertical ground force at which a foot counts half as standing (N).
    :param force_width: how sharply the trust rises around ``force_threshold`` (N).
    :param lock_time: how long the gate may refuse more contact than it keeps before every foot is kept once (s).
    :param lock_noise: the standard deviation added to the covariance then (m/s).
    :param height_scale: of :func:`stance_weights` (``contact="height"``): the trust falls by e per this much a foot
        is above the lowest (m).
    """

    def __init__(self, kinematics: HoneyBadgerKinematics | None = None, acceleration_noise: float = 4.0,
                 odometry_noise: float = 0.25, use_odometry: bool = True, contact: str = "effort",
                 rolling: bool = True, gate: float | None = 3.0, gate_noise: float = 0.12,
                 force_threshold: float = 20.0, force_width: float = 5.0, lock_time: float = 0.05,
                 lock_noise: float = 0.25, height_scale: float = 0.01) -> None:
        from honeybadger_gym.validation import check_number

        if contact not in CONTACT_MODES:
            raise ValueError(f"unknown contact {contact!r}; choose one of {list(CONTACT_MODES)}")
        self.acceleration_noise = check_number("acceleration_noise", acceleration_noise, 0.0, low_open=True)
        self.odometry_noise = check_number("odometry_noise", odometry_noise, 0.0, low_open=True)
        self.gate = None if gate is None else check_number("gate", gate, 0.0, low_open=True)
        self.gate_noise = check_number("gate_noise", gate_noise, 0.0)
        self.force_threshold = check_number("force_threshold", force_threshold)
        self.force_width = check_number("force_width", force_width, 0.0, low_open=True)
        self.lock_time = check_number("lock_time", lock_time, 0.0)
        self.lock_noise = check_number("lock_noise", lock_noise, 0.0)
        self.height_scale = check_number("height_scale", height_scale, 0.0, low_open=True)
        self.kinematics = kinematics or HoneyBadgerKinematics()
        self.use_odometry, self.contact, self.rolling = bool(use_odometry), contact, bool(rolling)
        #: each foot's trust in the last update (0: left out), canonical leg order
        self.weights = [0.0] * 4
        self.reset()

    def reset(self, velocity: np.ndarray | None = None) -> None:
        """:param velocity: the initial body-frame velocity (default: at rest)."""
        self._v = [0.0, 0.0, 0.0] if velocity is None else [float(x) for x in velocity]
        self._P = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]]
        self._locked = 0.0
        self._up = (0.0, 0.0, 1.0)

    @property
    def v(self) -> np.ndarray:
        """The body-frame velocity estimate (m/s), a new array."""
        return np.array(self._v)

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the Kalman filter's name for it
        """The estimate's covariance ((m/s)^2), a new array."""
        return np.array(self._P)

    def predict(self, quat: np.ndarray, angular_velocity: np.ndarray, specific_force: np.ndarray,
                dt: float) -> None:
        """Integrate the IMU over ``dt``.

        :param quat: trunk orientation (w, x, y, z), the AHRS (normalised here).
        :param angular_velocity: the gyro, body frame (rad/s).
        :param specific_force: the accelerometer, body frame (m/s^2; +9.81 up at rest).
        :param dt: the time since the last prediction (s).
        """
        w, x, y, z = (float(c) for c in quat)
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * n, x * n, y * n, z * n
        ux, uy, uz = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)  # R^T e_z: up
        self._up = (ux, uy, uz)
        gx, gy, gz = (float(c) for c in angular_velocity)
        ax, ay, az = (float(c) for c in specific_force)
        vx, vy, vz = self._v
        self._v = [vx + dt * (ax - _G * ux - (gy * vz - gz * vy)),
                   vy + dt * (ay - _G * uy - (gz * vx - gx * vz)),
                   vz + dt * (az - _G * uz - (gx * vy - gy * vx))]
        F = ((1.0, dt * gz, -dt * gy), (-dt * gz, 1.0, dt * gx), (dt * gy, -dt * gx, 1.0))  # I - dt [omega]x
        P = self._P
        FP = [[F[i][0] * P[0][j] + F[i][1] * P[1][j] + F[i][2] * P[2][j] for j in range(3)] for i in range(3)]
        q = (self.acceleration_noise * dt) ** 2
        self._P = [[FP[i][0] * F[j][0] + FP[i][1] * F[j][1] + FP[i][2] * F[j][2] + (q if i == j else 0.0)
                    for j in range(3)] for i in range(3)]

    def correct(self, joint_pos: np.ndarray, joint_vel: np.ndarray, angular_velocity: np.ndarray,
                quat: np.ndarray | None = None, contact: Sequence[float] | None = None,
                effort: np.ndarray | None = None, dt: float = 1.0 / C.SENSOR_RATE) -> None:
        """Fuse the legs' odometry (a no-op with ``use_odometry=False``), after :meth:`predict`.

        :param joint_pos: joint angles (rad).
        :param joint_vel: joint velocities (rad/s).
        :param angular_velocity: the gyro, body frame (rad/s).
        :param quat: trunk orientation (w, x, y, z); None: the one of the last :meth:`predict`.
        :param contact: each foot's trust, to use instead of telling it (e.g. the simulator's true contacts).
        :param effort: the joint efforts (N m), for ``contact="effort"``.
        :param dt: the time since the last correction (s), for the gate's lock-out timer.
        """
        if not self.use_odometry:
            return
        odometry, trust = self._foot_readings(joint_pos, joint_vel, angular_velocity, quat,
                                              None if contact is not None else effort)
        self._fuse(odometry, trust if contact is None else [float(c) for c in contact], dt)

    def foot_readings(self, joint_pos: np.ndarray, joint_vel: np.ndarray, angular_velocity: np.ndarray,
                      quat: np.ndarray | None = None, effort: np.ndarray | None = None,
                      ) -> tuple[np.ndarray, np.ndarray]:
        """What each foot tells the filter: the trunk velocity it implies if it stands, and how far it is trusted
        to stand (what :meth:`correct` gates and fuses).

        :param joint_pos: joint angles (rad).
        :param joint_vel: joint velocities (rad/s).
        :param angular_velocity: the gyro, body frame (rad/s).
        :param quat: trunk orientation (w, x, y, z); None: the one of the last :meth:`predict`.
        :param effort: the joint efforts (N m), for ``contact="effort"`` (None: the feet's heights).
        :return: the odometry, shape (4, 3) (m/s, body frame), and the trust, shape (4,), in [0, 1].
        """
        odometry, trust = self._foot_readings(joint_pos, joint_vel, angular_velocity, quat, effort)
        return np.array(odometry), np.array(trust)

    def _foot_readings(self, joint_pos: np.ndarray, joint_vel: np.ndarray, angular_velocity: np.ndarray,
                       quat: np.ndarray | None, effort: np.ndarray | None,
                       ) -> tuple[list[tuple[float, float, float]], list[float]]:
        """:meth:`foot_readings` as plain floats."""
        if quat is not None:
            w, x, y, z = (float(c) for c in quat)
            n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w * n, x * n, y * n, z * n
            self._up = (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))
        ux, uy, uz = self._up
        gx, gy, gz = (float(c) for c in angular_velocity)
        p, jv, jw = self.kinematics.leg_kinematics(joint_pos)
        dq = [float(c) for c in joint_vel]
        tau = [float(c) for c in effort] if self.contact == "effort" and effort is not None else None
        r = FOOT_RADIUS if self.rolling else 0.0
        rux, ruy, ruz = r * ux, r * uy, r * uz
        odometry, trust = [], []
        for i in range(4):
            d0, d1, d2 = dq[3 * i], dq[3 * i + 1], dq[3 * i + 2]
            A, B, (px, py, pz) = jv[i], jw[i], p[i]
            relx = A[0][0] * d0 + A[0][1] * d1 + A[0][2] * d2
            rely = A[1][0] * d0 + A[1][1] * d1 + A[1][2] * d2
            relz = A[2][0] * d0 + A[2][1] * d1 + A[2][2] * d2
            wx = gx + B[0][0] * d0 + B[0][1] * d1 + B[0][2] * d2  # the calf's angular velocity
            wy = gy + B[1][0] * d0 + B[1][1] * d1 + B[1][2] * d2
            wz = gz + B[2][0] * d0 + B[2][1] * d1 + B[2][2] * d2
            odometry.append(((wy * ruz - wz * ruy) - (gy * pz - gz * py) - relx,
                             (wz * rux - wx * ruz) - (gz * px - gx * pz) - rely,
                             (wx * ruy - wy * rux) - (gx * py - gy * px) - relz))
            if tau is not None:  # the vertical ground force: up . F = -(A^-1 up) . tau
                Ai = _inverse3(A)
                s = [Ai[k][0] * ux + Ai[k][1] * uy + Ai[k][2] * uz for k in range(3)]
                force = -(s[0] * tau[3 * i] + s[1] * tau[3 * i + 1] + s[2] * tau[3 * i + 2])
                arg = (force - self.force_threshold) / self.force_width
                trust.append(1.0 / (1.0 + math.exp(-arg)) if arg > -50.0 else 0.0)
            else:
                trust.append(px * ux + py * uy + pz * uz)  # the foot's height, turned into trust below
        if tau is None:
            lowest = min(trust)
            trust = [math.exp(-(h - lowest) / self.height_scale) for h in trust]
        return odometry, trust

    def _fuse(self, odometry: list[tuple[float, float, float]], trust: list[float], dt: float) -> None:
        """The gate and the Kalman update with the kept feet (see the module docstring)."""
        vx, vy, vz = self._v
        P = self._P
        keep = [True] * 4
        if self.gate is not None:
            g = self.gate_noise ** 2
            Si = _inverse3([[P[0][0] + g, P[0][1], P[0][2]], [P[1][0], P[1][1] + g, P[1][2]],
                            [P[2][0], P[2][1], P[2][2] + g]])
            limit = self.gate ** 2
            kept = refused = 0.0
            for i, (zx, zy, zz) in enumerate(odometry):
                ex, ey, ez = zx - vx, zy - vy, zz - vz
                distance = (ex * (Si[0][0] * ex + Si[0][1] * ey + Si[0][2] * ez)
                            + ey * (Si[1][0] * ex + Si[1][1] * ey + Si[1][2] * ez)
                            + ez * (Si[2][0] * ex + Si[2][1] * ey + Si[2][2] * ez))
                keep[i] = distance < limit
                if keep[i]:
                    kept += trust[i]
                else:
                    refused += trust[i]
            if refused > max(kept, 0.5):  # the gate throws away more contact than it keeps
                self._locked += dt
                if self._locked > self.lock_time:  # for long: the prediction is wrong; re-converge on the legs
                    lv = self.lock_noise ** 2
                    P = [[P[i][j] + (lv if i == j else 0.0) for j in range(3)] for i in range(3)]
                    keep = [True] * 4
                    self._locked = 0.0
            elif kept >= refused and kept > 0.5:  # (flight, nothing either way, holds the timer)
                self._locked = 0.0
        total = mx = my = mz = 0.0
        weights = [0.0] * 4
        for i, (zx, zy, zz) in enumerate(odometry):
            if keep[i] and trust[i] > 1e-3:
                weights[i] = trust[i]
                total += trust[i]
                mx, my, mz = mx + trust[i] * zx, my + trust[i] * zy, mz + trust[i] * zz
        self.weights = weights
        if total <= 0.0:  # no foot stands (a flight phase): the IMU alone
            self._P = P
            return
        mx, my, mz = mx / total, my / total, mz / total
        rn = self.odometry_noise ** 2 / total
        Ti = _inverse3([[P[0][0] + rn, P[0][1], P[0][2]], [P[1][0], P[1][1] + rn, P[1][2]],
                        [P[2][0], P[2][1], P[2][2] + rn]])
        K = [[P[i][0] * Ti[0][j] + P[i][1] * Ti[1][j] + P[i][2] * Ti[2][j] for j in range(3)] for i in range(3)]
        ex, ey, ez = mx - vx, my - vy, mz - vz
        self._v = [vx + K[0][0] * ex + K[0][1] * ey + K[0][2] * ez,
                   vy + K[1][0] * ex + K[1][1] * ey + K[1][2] * ez,
                   vz + K[2][0] * ex + K[2][1] * ey + K[2][2] * ez]
        self._P = [[P[i][j] - (K[i][0] * P[0][j] + K[i][1] * P[1][j] + K[i][2] * P[2][j]) for j in range(3)]
                   for i in range(3)]

    def update(self, quat: np.ndarray, angular_velocity: np.ndarray, specific_force: np.ndarray,
               joint_pos: np.ndarray, joint_vel: np.ndarray, dt: float, effort: np.ndarray | None = None,
               contact: Sequence[float] | None = None) -> np.ndarray:
        """Predict over ``dt`` and correct with the legs: one reading of the robot.

        :param quat: trunk orientation (w, x, y, z), the AHRS.
        :param angular_velocity: the gyro, body frame (rad/s).
        :param specific_force: the accelerometer, body frame (m/s^2).
        :param joint_pos: joint angles (rad).
        :param joint_vel: joint velocities (rad/s).
        :param dt: the time since the last reading (s).
        :param effort: the joint efforts (N m), for ``contact="effort"`` (None: the feet's heights decide).
        :param contact: each foot's trust, to use instead of telling it.
        :return: the body-frame velocity estimate (m/s), a new array.
        """
        self.predict(quat, angular_velocity, specific_force, dt)
        self.correct(joint_pos, joint_vel, angular_velocity, None, contact, effort, dt)
        return np.array(self._v)


def scripted_trot_action(phases: np.ndarray, stride: float = 1.0) -> np.ndarray:
    """An open-loop walking action for the CPG envs: each foot sweeps back in stance, forward in swing.

    It makes the bare trot walk forward (about 0.3 m/s at the defaults), which is what the
    estimator's benchmark and tests need; it is no policy.

    :param phases: each leg's CPG phase in [0, 1) (``TrotCPG.leg_phases``).
    :param stride: scale of the x offset, 0 to 1 (of the CPG's offset bound).
    :return: the 12-dimensional action.
    """
    psi = np.asarray(phases)
    # swing (psi < 0.5): from back (-1) to front (+1); stance: from front back to back
    x = np.where(psi < 0.5, -1.0 + 4.0 * psi, 1.0 - 4.0 * (psi - 0.5))
    action = np.zeros(C.NUM_JOINTS)
    action[0::3] = stride * x
    return action
