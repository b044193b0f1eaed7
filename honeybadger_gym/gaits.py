"""Open-loop trots in the action spaces of the HoneyBadger envs: periodic gaits with no policy behind them.

Two families, each a handful of parameters (actions in [-1, 1]; amplitudes above 1 clip, so square waves are
reachable):

- **JTP:** sines in the joints of each leg, the two diagonal pairs half a cycle apart and the left legs mirrored
  (the joints' sign conventions): j1 = b1 + a1 sin(theta), j2 = b2 + a2 sin(theta + phi), theta = 2 pi f t
  (+ pi for pair B), and the hip's abduction j0 = a0 sin(theta + p0), signed so that it moves every foot the
  same way sideways. Parameters (f, a1, a2, phi, b1, b2, a0, p0); family ``jtp_split`` adds k0, the rear hips'
  abduction as a multiple of the front hips'.
- **CPG:** foot offsets on the env's own trot clock, each axis a sine of the leg's phase,
  x = a_x sin(2 pi psi + p_x), and so for y and z. Parameters (a_x, p_x, a_y, p_y, a_z, p_z). With
  ``cpg_offset_space="joint"`` the same sines drive the joints that move the feet that way.

The velocity-estimation benchmark walks them across the speed range; ``studies/open_loop_gait.py`` searches them
for the fastest trot an env allows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym.control.cpg import OFFSET_SPACES
from honeybadger_gym.kinematics import HoneyBadgerKinematics

__all__ = ["FAMILIES", "cpg_action", "jtp_action"]

#: Each family's parameters, with the search's bounds and its starting mean and spread.
FAMILIES: dict[str, dict[str, Any]] = {
    "jtp": {
        "names": ("f", "a1", "a2", "phi", "b1", "b2", "a0", "p0"),
        "low": (1.0, 0.0, 0.0, -math.pi, -0.6, -0.6, 0.0, -math.pi),
        "high": (6.0, 2.5, 2.5, math.pi, 0.6, 0.6, 2.5, math.pi),
        "mean": (3.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0), "spread": (1.0, 0.6, 0.6, 1.5, 0.3, 0.3, 0.0, 1.5),
    },
    "jtp_split": {
        "names": ("f", "a1", "a2", "phi", "b1", "b2", "a0", "p0", "k0"),
        "low": (1.0, 0.0, 0.0, -math.pi, -0.6, -0.6, 0.0, -math.pi, -2.0),
        "high": (6.0, 2.5, 2.5, math.pi, 0.6, 0.6, 2.5, math.pi, 2.0),
        "mean": (3.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        "spread": (1.0, 0.6, 0.6, 1.5, 0.3, 0.3, 0.0, 1.5, 0.5),
    },
    "cpg": {
        "names": ("a_x", "p_x", "a_y", "p_y", "a_z", "p_z"),
        "low": (0.0, -math.pi, 0.0, -math.pi, 0.0, -math.pi), "high": (3.0, math.pi, 3.0, math.pi, 3.0, math.pi),
        "mean": (1.0, 0.0, 0.5, 0.0, 0.5, 0.0), "spread": (0.8, 1.5, 0.8, 1.5, 0.6, 1.5),
    },
}

#: +1 for the legs whose j1 and j2 keep MAB's right-leg signs, -1 for the mirrored ones.
JTP_SIDE = np.sign(C.NOMINAL_JOINT_POS[1::3])
#: The sign of each leg's j0 that moves its foot to +y (the trunk's left), from the kinematics at the nominal pose.
JTP_J0_LEFT = np.sign([HoneyBadgerKinematics().foot_jacobians(C.NOMINAL_JOINT_POS)[leg, 1, 3 * leg]
                       for leg in range(len(C.LEG_NAMES))])
#: True for the rear legs (their hips behind the trunk's centre).
JTP_REAR = np.array([C.HIP_PLACEMENT[leg][0][0] < 0 for leg in C.LEG_NAMES])
#: The trot's phase offset of each leg (rad): 0 for pair A, pi for pair B.
JTP_PAIR_PHASE = np.array([0.0 if leg in C.TROT_PAIRS[0] else math.pi for leg in range(len(C.LEG_NAMES))])


def jtp_action(params: Sequence[float], t: float) -> np.ndarray:
    """The JTP family's action at time ``t`` (s).

    :param params: (f, a1, a2, phi, b1, b2, a0, p0): frequency (Hz), amplitudes, the knee's phase lag (rad),
        biases, and the abduction's amplitude and phase (rad); a ninth value, k0, scales the rear hips'
        abduction against the front hips' (family ``jtp_split``; without it 1).
    :param t: time since the episode's start (s).
    :return: 12 values in [-1, 1].
    """
    f, a1, a2, phi, b1, b2, a0, p0 = params[:8]
    k0 = params[8] if len(params) > 8 else 1.0
    theta = 2.0 * math.pi * f * t + JTP_PAIR_PHASE
    action = np.zeros((len(C.LEG_NAMES), 3))
    action[:, 0] = JTP_J0_LEFT * np.where(JTP_REAR, k0, 1.0) * a0 * np.sin(theta + p0)
    action[:, 1] = JTP_SIDE * (b1 + a1 * np.sin(theta))
    action[:, 2] = JTP_SIDE * (b2 + a2 * np.sin(theta + phi))
    return np.clip(action.ravel(), -1.0, 1.0)


def cpg_action(params: Sequence[float], leg_phases: np.ndarray, offset_space: str = "cartesian") -> np.ndarray:
    """The CPG family's action for the trot clock's leg phases.

    :param params: (a_x, p_x, a_y, p_y, a_z, p_z): each axis's amplitude and phase (rad).
    :param leg_phases: each leg's normalised phase, canonical order.
    :param offset_space: the env's ``cpg_offset_space``: ``"cartesian"`` or ``"joint"`` (x, y and z then drive
        j1, j0 and j2, with the signs that move every leg's foot alike).
    :return: 12 values in [-1, 1], (x, y, z) or (j0, j1, j2) per leg.
    """
    theta = 2.0 * math.pi * np.asarray(leg_phases, dtype=float)[:, None]
    amplitude, phase = np.asarray(params[0::2], dtype=float), np.asarray(params[1::2], dtype=float)
    xyz = np.clip(amplitude * np.sin(theta + phase), -1.0, 1.0)
    if offset_space == "cartesian":
        return xyz.ravel()
    if offset_space not in OFFSET_SPACES:
        raise ValueError(f"unknown offset_space {offset_space!r}; choose one of {list(OFFSET_SPACES)}")
    return np.stack([JTP_J0_LEFT * xyz[:, 1], JTP_SIDE * xyz[:, 0], JTP_SIDE * xyz[:, 2]], axis=1).ravel()
