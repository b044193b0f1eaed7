"""Leg kinematics of the HoneyBadger: Pinocchio forward kinematics and Jacobians, analytic IK.

Forward kinematics and Jacobians come from Pinocchio, built from the very MJCF the simulator runs
(``pinocchio.buildModelFromMJCF``), so they cannot drift from the model. The inverse kinematics
is closed-form and uses the same placements from :mod:`honeybadger_gym.constants`:

Each leg is a chain trunk -> l0 (j0 about x) -> l1 (j1 about x) -> l2 (j2 about x) -> foot. The
thigh placement turns l1 by +-90 deg about z, so the hip-pitch axis lies along the trunk's y axis,
and the calf placement is a rotation about x, so j1 and j2 share one axis: seen from l0, the foot
keeps a constant lateral offset ``d`` and moves in a plane. The IK solves j0 from that offset
(foot below the hip), then j2 from the planar distance (law of cosines, on the knee branch of the
nominal pose), then j1 from the planar angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from honeybadger_gym import constants as C


def rotation_matrix(quat: np.ndarray | tuple[float, float, float, float]) -> np.ndarray:
    """:param quat: a (w, x, y, z) quaternion (normalised first, as MuJoCo does). :return: the rotation matrix."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class _LegGeometry:
    """The figures of one leg the closed-form IK needs, derived from the placements."""

    hip_pos: np.ndarray  # p0, l0 in trunk
    hip_rot: np.ndarray  # R0
    thigh_pos: np.ndarray  # p1, l1 in l0
    plane: np.ndarray  # 2x2: l1 (y, z) -> l0 (x, z)
    lateral: float  # d: the foot's constant y in l0 before j0 turns
    calf_yz: np.ndarray  # p2 (y, z), knee in l1
    foot_yz: np.ndarray  # pf (y, z), foot in l2
    calf_angle: float  # alpha, the calf placement's rotation about x
    knee_sign: float  # which of the two knee solutions the nominal pose uses

    @classmethod
    def of(cls, leg: str) -> _LegGeometry:
        p0, q0 = C.HIP_PLACEMENT[leg]
        p1, q1 = C.THIGH_PLACEMENT[leg]
        p2, q2 = C.CALF_PLACEMENT[leg]
        pf = np.asarray(C.FOOT_POSITION[leg])
        r1 = rotation_matrix(q1)
        r2 = rotation_matrix(q2)
        if not (np.allclose(r1[[0, 2], 0], 0.0, atol=1e-9) and np.allclose(r2[0], [1, 0, 0], atol=1e-9)):
            raise ValueError(f"leg {leg}: the closed-form IK needs the hip-pitch axis along y and a calf "
                             "placement turning about x")
        p1 = np.asarray(p1, dtype=float)
        p2 = np.asarray(p2, dtype=float)
        alpha = float(np.arctan2(r2[2, 1], r2[1, 1]))
        geometry = cls(
            hip_pos=np.asarray(p0, dtype=float), hip_rot=rotation_matrix(q0), thigh_pos=p1,
            plane=r1[np.ix_([0, 2], [1, 2])], lateral=float(p1[1] + r1[1, 0] * (p2[0] + pf[0])),
            calf_yz=p2[1:], foot_yz=pf[1:], calf_angle=alpha, knee_sign=1.0,
        )
        nominal_knee = C.NOMINAL_LEG_POSE[leg][2]
        sign = np.sign(np.sin(alpha + nominal_knee + geometry._gamma))
        return cls(**{**geometry.__dict__, "knee_sign": float(sign)})

    @property
    def _gamma(self) -> float:
        return float(np.arctan2(self.foot_yz[1], self.foot_yz[0]) - np.arctan2(self.calf_yz[1], self.calf_yz[0]))


class HoneyBadgerKinematics:
    """Forward kinematics, foot Jacobians (Pinocchio) and closed-form inverse kinematics of the legs.

    All positions are foot-sphere centres in the trunk body frame (x forward, y left, z up), for the
    four legs in the order of :data:`~honeybadger_gym.constants.LEG_NAMES`.

    :param xml_file: the robot MJCF to build the Pinocchio model from (default: the shipped hb40.xml).
    """

    def __init__(self, xml_file: str | None = None) -> None:
        import pinocchio as pin  # imported here so that the env does not pay for it unless asked

        self._pin = pin
        self.model = pin.buildModelFromMJCF(str(xml_file or C.ROBOT_XML))
        self.data = self.model.createData()
        names = [self.model.names[i] for i in range(2, self.model.njoints)]
        if tuple(names) != C.JOINT_NAMES:
            raise ValueError(f"the model's joints {names} are not in the canonical order {C.JOINT_NAMES}")
        self._foot_frames = [self.model.getFrameId(name) for name in C.FOOT_NAMES]
        self._q = pin.neutral(self.model)  # trunk at the origin, level: world frame = trunk frame
        legs = [_LegGeometry.of(leg) for leg in C.LEG_NAMES]
        # Per leg, as plain floats for the IK's inner loop.
        self._legs = [(
            tuple(g.hip_pos.tolist()), tuple(map(tuple, g.hip_rot.tolist())), tuple(g.thigh_pos[[0, 2]].tolist()),
            g.lateral, tuple(map(tuple, g.plane.tolist())), tuple(g.calf_yz.tolist()), tuple(g.foot_yz.tolist()),
            float(np.linalg.norm(g.calf_yz)), float(np.linalg.norm(g.foot_yz)), g._gamma, g.calf_angle, g.knee_sign,
        ) for g in legs]

    def _set(self, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (C.NUM_JOINTS,):
            raise ValueError(f"joint angles must have shape ({C.NUM_JOINTS},), got {q.shape}")
        self._q[7:] = q

    def foot_positions(self, q: np.ndarray) -> np.ndarray:
        """Foot-sphere centres in the trunk frame.

        :param q: the 12 joint angles in canonical order (rad).
        :return: array of shape (4, 3), m.
        """
        self._set(q)
        self._pin.framesForwardKinematics(self.model, self.data, self._q)
        return np.stack([self.data.oMf[f].translation.copy() for f in self._foot_frames])

    def foot_jacobians(self, q: np.ndarray) -> np.ndarray:
        """Jacobians of the foot-centre positions (trunk frame) with respect to the 12 joint angles.

        :param q: the 12 joint angles in canonical order (rad).
        :return: array of shape (4, 3, 12): ``J[i] @ dq`` is foot i's velocity relative to the trunk.
        """
        self._set(q)
        pin = self._pin
        pin.computeJointJacobians(self.model, self.data, self._q)
        pin.updateFramePlacements(self.model, self.data)
        out = np.empty((4, 3, C.NUM_JOINTS))
        for i, frame in enumerate(self._foot_frames):
            jac = pin.getFrameJacobian(self.model, self.data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            out[i] = jac[:3, 6:]
        return out

    def leg_kinematics(self, q: np.ndarray) -> tuple[list[list[float]], list[list[list[float]]],
                                                       list[list[list[float]]]]:
        """Each foot's centre and its leg's translational and rotational Jacobian blocks, as plain floats (what the
        velocity estimator's 200 Hz update reads: one Pinocchio pass, no 4 x 3 x 12 arrays).

        :param q: the 12 joint angles in canonical order (rad).
        :return: ``(p, jv, jw)``: per foot, its centre in the trunk frame (m); the 3 x 3 block of its leg's three
            joints in the Jacobian of that centre (``jv[i] @ dq_leg`` is its velocity relative to the trunk); the
            3 x 3 block of the calf's angular velocity (``jw[i] @ dq_leg``), both in the trunk frame.
        """
        self._set(q)
        pin = self._pin
        pin.computeJointJacobians(self.model, self.data, self._q)
        pin.updateFramePlacements(self.model, self.data)
        p, jv, jw = [], [], []
        for i, frame in enumerate(self._foot_frames):
            jac = pin.getFrameJacobian(self.model, self.data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            cols = slice(6 + 3 * i, 9 + 3 * i)
            p.append(self.data.oMf[frame].translation.tolist())
            jv.append(jac[:3, cols].tolist())
            jw.append(jac[3:, cols].tolist())
        return p, jv, jw

    def inverse_kinematics(self, p: np.ndarray, clip: bool = False) -> np.ndarray:
        """Closed-form IK: joint angles that put the four feet at ``p``, on the nominal knee branch.

        :param p: foot-centre targets in the trunk frame, shape (4, 3), m.
        :param clip: if False (default) an unreachable target raises ValueError; if True it is
            moved onto the edge of the leg's workspace instead (for controllers that must not stop).
        :return: the 12 joint angles in canonical order (rad), j0 and j1 wrapped to (-pi, pi].
        """
        p = np.asarray(p, dtype=float)
        if p.shape != (4, 3):
            raise ValueError(f"foot targets must have shape (4, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("foot targets must be finite")
        return self.solve(p.ravel().tolist(), clip)

    def solve(self, targets: list[float], clip: bool = False) -> np.ndarray:
        """:meth:`inverse_kinematics` on a flat list of 12 floats (x, y, z per leg): the controllers' fast path.

        :param targets: foot targets, trunk frame, (x, y, z) for each leg in canonical order (m).
        :param clip: move unreachable targets onto the workspace's edge instead of raising.
        :return: the 12 joint angles (rad).
        """
        # Plain floats per leg: for arrays of four, Python's math is several times faster than numpy.
        q = [0.0] * C.NUM_JOINTS
        for i, (leg, g) in enumerate(zip(C.LEG_NAMES, self._legs)):
            (p0x, p0y, p0z), r0 = g[0], g[1]
            dx, dy, dz = targets[3 * i] - p0x, targets[3 * i + 1] - p0y, targets[3 * i + 2] - p0z
            tx = r0[0][0] * dx + r0[1][0] * dy + r0[2][0] * dz  # R0^T (p - p0)
            ty = r0[0][1] * dx + r0[1][1] * dy + r0[2][1] * dz
            tz = r0[0][2] * dx + r0[1][2] * dy + r0[2][2] * dz
            lateral, rho2 = g[3], ty * ty + tz * tz
            if rho2 < lateral * lateral:
                if not clip:
                    raise ValueError(f"foot target of leg {leg} is unreachable: {math.sqrt(rho2):.4f} m from the "
                                     f"abduction axis, less than the leg's lateral offset {abs(lateral):.4f} m")
                rho2 = lateral * lateral
            f0z = -math.sqrt(rho2 - lateral * lateral)  # the foot hangs below the hip
            q0 = math.atan2(tz, ty) - math.atan2(f0z, lateral)
            plane, (px, pz) = g[4], g[2]
            ux = plane[0][0] * (tx - px) + plane[1][0] * (f0z - pz)
            uz = plane[0][1] * (tx - px) + plane[1][1] * (f0z - pz)
            a, b = g[7], g[8]
            cos_knee = (ux * ux + uz * uz - a * a - b * b) / (2 * a * b)
            if abs(cos_knee) > 1.0:
                if not clip:
                    reach = "far" if cos_knee > 1 else "near"
                    raise ValueError(f"foot target of leg {leg} is unreachable: {math.hypot(ux, uz):.4f} m from the "
                                     f"hip-pitch axis is too {reach} (reach {abs(a - b):.4f} .. {a + b:.4f} m)")
                cos_knee = min(1.0, max(-1.0, cos_knee))
            beta = g[11] * math.acos(cos_knee) - g[9]
            cb, sb = math.cos(beta), math.sin(beta)
            (cy, cz), (fy, fz) = g[5], g[6]
            q1 = math.atan2(uz, ux) - math.atan2(cz + sb * fy + cb * fz, cy + cb * fy - sb * fz)
            q2 = beta - g[10]
            q[3 * i] = (q0 + math.pi) % _TWO_PI - math.pi
            q[3 * i + 1] = (q1 + math.pi) % _TWO_PI - math.pi
            q[3 * i + 2] = (q2 + math.pi) % _TWO_PI - math.pi
        return np.array(q)

    @property
    def nominal_foot_positions(self) -> np.ndarray:
        """Foot-centre positions of the nominal (home) pose in the trunk frame, shape (4, 3)."""
        return self.foot_positions(C.NOMINAL_JOINT_POS)
