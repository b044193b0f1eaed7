"""Central pattern generator (CPG): a trot whose foot targets the policy shifts in Cartesian space.

The CPG keeps one phase psi in [0, 1) for the diagonal pair A (FR + RL); pair B (FL + RR) runs half
a cycle behind. A foot swings during the first half of its cycle and stands during the second; its
height follows the paper's cubic spline with maximum height h,

    t = 4 psi          h (-2 t^3 + 3 t^2)       rising,  psi in [0, 1/4]
    t = 4 psi - 1      h ( 2 t^3 - 3 t^2 + 1)   falling, psi in [1/4, 1/2]
                       0                        stance,  psi in [1/2, 1)

The policy's action adds a bounded offset (x, y, z) to each foot's target, which the analytic IK
turns into joint targets for the PD (the paper's). With ``offset_space="joint"`` (the released experiments'
variant) the IK solves the bare trot and the action adds a bounded (j0, j1, j2) offset to each leg's joint
targets instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.control.filters import LowPassFilter, NoFilter, OneEuroFilter
from honeybadger_gym.kinematics import HoneyBadgerKinematics

#: How the trot's clock enters the observation: ``"phase"`` (the two pairs' normalised phases psi_A, psi_B in
#: [0, 1), each jumping from 1 to 0 once a cycle; the default) or ``"sin_cos"`` (sin and cos of 2 pi psi_A,
#: smooth over the cycle's wrap). The paper does not say which; over 10 TrackX-CPG seeds the smooth clock walked
#: no straighter or faster beyond the seeds' spread (results/notebook.md).
PHASE_OBSERVATIONS: tuple[str, ...] = ("phase", "sin_cos")

#: Where the policy's offsets act: ``"cartesian"`` (the paper's: an (x, y, z) offset per foot target, m, before
#: the IK; the default) or ``"joint"`` (the released experiments' variant: a (j0, j1, j2) offset per leg, rad,
#: added to the IK's joint targets, as JTP adds its action to the nominal pose).
OFFSET_SPACES: tuple[str, ...] = ("cartesian", "joint")


def _swing_height(psi: float, height: float) -> float:
    psi %= 1.0
    if psi <= 0.25:
        t = 4.0 * psi
        return height * (-2.0 * t**3 + 3.0 * t**2)
    if psi <= 0.5:
        t = 4.0 * psi - 1.0
        return height * (2.0 * t**3 - 3.0 * t**2 + 1.0)
    return 0.0


def foot_height(phase: np.ndarray | float, height: float = C.CPG_FOOT_HEIGHT) -> np.ndarray | float:
    """The paper's swing spline: the foot's height above its stance target at normalised phase.

    :param phase: the foot's phase psi (a number or an array; taken modulo 1).
    :param height: the maximum foot height h (m).
    :return: the height (m): a float for a number, else an array of the phase's shape.
    """
    if np.ndim(phase) == 0:
        return _swing_height(float(phase), height)
    values = np.asarray(phase, dtype=float)
    return np.array([_swing_height(p, height) for p in values.ravel().tolist()]).reshape(values.shape)


class TrotCPG:
    """The trot's clock: one phase per diagonal pair, half a cycle apart.

    :param frequency: gait frequency (Hz); the paper: 2.0 in simulation, 1.75 on the robot.
    :param dt: the policy period (s): the phase advances by ``frequency * dt`` per step.
    :param height: the maximum foot height h (m).
    """

    def __init__(self, frequency: float = C.CPG_FREQUENCY, dt: float = 1.0 / C.CONTROL_FREQUENCY,
                 height: float = C.CPG_FOOT_HEIGHT) -> None:
        if frequency <= 0 or dt <= 0 or height < 0:
            raise ValueError(f"CPG needs frequency > 0, dt > 0 and height >= 0, got {frequency}, {dt}, {height}")
        self.frequency, self.dt, self.height = frequency, dt, height
        self._leg_offset = np.zeros(len(C.LEG_NAMES))
        for pair, offset in zip(C.TROT_PAIRS, (0.0, 0.5)):
            self._leg_offset[list(pair)] = offset
        self._offsets = self._leg_offset.tolist()
        self.phase = 0.0

    def reset(self, phase: float = 0.0) -> None:
        """:param phase: the phase of pair A to start from."""
        self.phase = float(phase) % 1.0

    def advance(self) -> None:
        """Move the clock on by one policy period."""
        self.phase = (self.phase + self.frequency * self.dt) % 1.0

    @property
    def pair_phases(self) -> np.ndarray:
        """Normalised phases (pair A, pair B), each in [0, 1)."""
        return np.array([self.phase, (self.phase + 0.5) % 1.0])

    @property
    def leg_phases(self) -> np.ndarray:
        """Normalised phase of each leg, in canonical leg order."""
        return np.mod(self.phase + self._leg_offset, 1.0)

    def foot_heights(self) -> list[float]:
        """:return: each foot's swing height now (m), in canonical leg order."""
        return foot_height(self.leg_phases, self.height)


class CPGController:
    """Joint targets from the trot through the analytic IK, plus the policy's offsets (foot or joint).

    :param action_filter: the filter applied to the action before it is scaled.
    :param cpg: the trot clock.
    :param kinematics: the IK (and the nominal foot positions it starts from).
    :param offset_bound: the offset box per leg: the action's -1..1 maps onto +-bound. With
        ``offset_space="cartesian"`` it is (x, y, z) per foot (m), with ``"joint"`` (j0, j1, j2) per leg (rad).
    :param phase_observation: how the clock is observed, one of :data:`PHASE_OBSERVATIONS`: ``"phase"``
        (psi_A and psi_B) or ``"sin_cos"`` (sin and cos of 2 pi psi_A; pair B's are their negatives).
    :param offset_space: one of :data:`OFFSET_SPACES`: ``"cartesian"`` (the paper's: the offsets move the foot
        targets before the IK) or ``"joint"`` (the released experiments': the IK solves the bare trot and the
        offsets are added to its joint targets).
    """

    #: The CPG adds two numbers for the trot's clock to the observation.
    extra_observation_size = 2

    def __init__(self, action_filter: OneEuroFilter | LowPassFilter | NoFilter, cpg: TrotCPG,
                 kinematics: HoneyBadgerKinematics, offset_bound: Sequence[float] = C.CPG_OFFSET_BOUND,
                 phase_observation: str = "phase", offset_space: str = "cartesian") -> None:
        if offset_space not in OFFSET_SPACES:
            raise ValueError(f"unknown offset_space {offset_space!r}; choose one of {list(OFFSET_SPACES)}")
        if len(offset_bound) != 3 or min(offset_bound) < 0:
            unit = "lengths (x, y, z)" if offset_space == "cartesian" else "angles (j0, j1, j2)"
            raise ValueError(f"offset_bound must be 3 non-negative {unit}, got {offset_bound}")
        self.offset_space = offset_space
        if phase_observation not in PHASE_OBSERVATIONS:
            raise ValueError(f"unknown phase_observation {phase_observation!r}; "
                             f"choose one of {list(PHASE_OBSERVATIONS)}")
        self.phase_observation = phase_observation
        self.filter, self.cpg, self.kinematics = action_filter, cpg, kinematics
        self.bound = np.asarray(offset_bound, dtype=float)
        self.nominal_feet = kinematics.nominal_foot_positions
        self._nominal12 = self.nominal_feet.ravel().tolist()
        self._bound12 = np.tile(self.bound, 4)

    def reset(self) -> None:
        """Start a new episode: the clock restarts at phase 0 and the filter forgets."""
        self.filter.reset()
        self.cpg.reset()

    def _trot(self, offset: list[float] | None) -> list[float]:
        """Foot targets as a flat list (x, y, z per leg): nominal (+ offset) + (0, 0, h(psi))."""
        heights = self.cpg.foot_heights()
        targets = list(self._nominal12) if offset is None else [n + o for n, o in zip(self._nominal12, offset)]
        for leg in range(4):
            targets[3 * leg + 2] += heights[leg]
        return targets

    def _joint_targets(self, action: np.ndarray) -> np.ndarray:
        offset = self.filter(action) * self._bound12
        if self.offset_space == "cartesian":
            return self.kinematics.solve(self._trot(offset.tolist()), clip=True)
        return self.kinematics.solve(self._trot(None), clip=True) + offset

    def foot_targets(self, action: np.ndarray) -> np.ndarray:
        """:param action: 12 values in [-1, 1], three per leg. :return: foot targets (4, 3), trunk frame: where the
        joint targets put the feet (with ``offset_space="cartesian"``, the trot's targets plus the offsets where
        the IK reaches them).

        The filter advances, as in :meth:`joint_targets`: call one of the two once per step.
        """
        return self.kinematics.foot_positions(self._joint_targets(action))

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """:param action: 12 values in [-1, 1]. :return: joint targets (rad) for the current phase."""
        return self._joint_targets(action)

    def advance(self) -> None:
        """Move the trot on by one policy period."""
        self.cpg.advance()

    def observation(self) -> np.ndarray:
        """:return: the normalised phases (psi_A, psi_B), or with ``phase_observation="sin_cos"`` (sin, cos)
        of pair A's phase angle 2 pi psi_A.
        """
        if self.phase_observation == "phase":
            return self.cpg.pair_phases
        angle = 2.0 * math.pi * self.cpg.phase
        return np.array([math.sin(angle), math.cos(angle)])
