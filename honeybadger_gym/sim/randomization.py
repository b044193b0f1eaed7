"""Domain randomisation of the simulated HoneyBadger: the released experiments' ranges, drawn at each reset.

:class:`DomainRandomization` keeps the model's nominal figures, draws a set of values from the env's seeded
generator (:meth:`~DomainRandomization.draw`), writes them into the ``MjModel`` from the nominal figures each time
(:meth:`~DomainRandomization.apply`: nothing accumulates over episodes), and pushes the trunk during an episode
(:meth:`~DomainRandomization.push`). The ranges and their meaning are
:data:`honeybadger_gym.constants.DOMAIN_RANDOMIZATION`; an env without randomisation never builds one, so its model
is the nominal one, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from honeybadger_gym import constants as C

__all__ = ["DomainRandomization", "randomization_ranges"]

#: Every key a randomisation may hold.
KEYS: tuple[str, ...] = tuple(C.DOMAIN_RANDOMIZATION["default"])
#: The model fields a randomisation writes, restored from their nominal copies before each draw is applied.
_FIELDS = ("geom_friction", "geom_solref", "geom_size", "geom_rbound", "body_mass", "body_inertia", "body_ipos",
           "dof_damping", "dof_armature", "dof_frictionloss", "jnt_stiffness", "actuator_gainprm", "actuator_biasprm",
           "actuator_forcerange")
#: Keys whose draw has one value per motor (12) or per axis (3); the others draw one number.
_PER_MOTOR = ("joint_offset",)
_PER_AXIS = ("com_shift",)
#: Keys that must come together (MuJoCo's direct solref needs both).
_PAIRS = (("contact_stiffness", "contact_damping"),)


def randomization_ranges(spec: str | Mapping[str, Any]) -> dict[str, Any]:
    """Check a ``domain_randomization=`` value and return its ranges.

    :param spec: a preset name (``"default"``, ``"hard"``) or a dict of ranges ``{key: (min, max)}`` (and the
        numbers ``push_factor``, ``push_interval``); keys left out are not randomised.
    :return: the ranges, each a ``(min, max)`` tuple of floats (the scalars as floats).
    :raises ValueError: an unknown preset or key, a range that is not two finite numbers with min <= max, a
        scalar that is not a positive number, or half of a pair.
    """
    if isinstance(spec, str):
        if spec not in C.DOMAIN_RANDOMIZATION:
            raise ValueError(f"unknown domain_randomization preset {spec!r}; choose one of "
                             f"{sorted(C.DOMAIN_RANDOMIZATION)} or give a dict of ranges")
        spec = C.DOMAIN_RANDOMIZATION[spec]
    if not isinstance(spec, Mapping):
        raise ValueError(f"domain_randomization must be a preset name or a dict of ranges, got {spec!r}")
    unknown = sorted(set(spec) - set(KEYS))
    if unknown:
        raise ValueError(f"unknown domain_randomization key(s) {unknown}; valid keys: {', '.join(KEYS)}")
    ranges: dict[str, Any] = {}
    for key, value in spec.items():
        if key in C.DOMAIN_RANDOMIZATION_SCALARS:
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"domain_randomization[{key!r}] must be a positive number, got {value!r}")
            ranges[key] = float(value)
            continue
        try:
            low, high = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"domain_randomization[{key!r}] must be a range (min, max), got {value!r}") from None
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"domain_randomization[{key!r}] must be finite, got {value!r}")
        if low > high:
            raise ValueError(f"domain_randomization[{key!r}]: min {low} is above max {high}")
        ranges[key] = (low, high)
    for pair in _PAIRS:
        given = [key for key in pair if key in ranges]
        if len(given) == 1:
            raise ValueError(f"domain_randomization: {pair[0]!r} and {pair[1]!r} come together (MuJoCo's direct "
                             f"solref needs both); got only {given[0]!r}")
    positive = ("friction", "contact_stiffness", "contact_damping", "gravity", "foot_radius", "motor_strength",
                "kp_factor", "kd_factor", "motor_asymmetry")
    nonnegative = ("torsional_friction_ground", "torsional_friction_feet", "rolling_friction", "joint_damping",
                   "joint_armature", "joint_stiffness", "joint_frictionloss")
    for key in positive:
        if key in ranges and ranges[key][0] <= 0:
            raise ValueError(f"domain_randomization[{key!r}] must be above 0, got {ranges[key]}")
    for key in nonnegative:
        if key in ranges and ranges[key][0] < 0:
            raise ValueError(f"domain_randomization[{key!r}] must be at least 0, got {ranges[key]}")
    if "added_mass" in ranges and ranges["added_mass"][0] <= -C.TRUNK_MASS:
        raise ValueError(f"domain_randomization['added_mass'] must leave the trunk a mass above 0 "
                         f"({C.TRUNK_MASS} kg), got {ranges['added_mass']}")
    if ("push_factor" in ranges or "push_interval" in ranges) and "push_velocity" not in ranges:
        raise ValueError("domain_randomization: push_factor and push_interval need push_velocity")
    return ranges


class DomainRandomization:
    """Draws the randomised figures of one episode and writes them into the model.

    :param model: the env's model, with the drives' PD law already set (its nominal figures are copied here).
    :param spec: a preset name or a dict of ranges (:func:`randomization_ranges`).
    :param kp: the drives' nominal stiffness (N m / rad).
    :param kd: the drives' nominal damping (N m s / rad).
    :param torque_limit: the drives' nominal torque limit (N m).
    """

    def __init__(self, model: mujoco.MjModel, spec: str | Mapping[str, Any], kp: float, kd: float,
                 torque_limit: float) -> None:
        self.ranges = randomization_ranges(spec)
        self.kp, self.kd, self.torque_limit = float(kp), float(kd), float(torque_limit)
        self._nominal = {field: getattr(model, field).copy() for field in _FIELDS}
        self._nominal_gravity = model.opt.gravity.copy()
        self._floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self._feet = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in C.FOOT_NAMES])
        if self._floor < 0 or (self._feet < 0).any():
            raise ValueError("domain randomisation needs the scene's 'floor' geom and the foot geoms "
                             f"{C.FOOT_NAMES}")
        self._contact = np.concatenate(([self._floor], self._feet))
        self._trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, C.TRUNK_BODY)
        self.push_probability = 0.0

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """The figures of one episode.

        :param rng: the env's generator.
        :return: each randomised key's draw (a float, or a list per axis or per motor; ``motor_asymmetry`` a list
            of three per-motor lists, for strength, kp and kd), in the order of
            :data:`~honeybadger_gym.constants.DOMAIN_RANDOMIZATION`.
        """
        draws: dict[str, Any] = {}
        for key in KEYS:
            if key not in self.ranges or key in C.DOMAIN_RANDOMIZATION_SCALARS or key == "push_velocity":
                continue
            low, high = self.ranges[key]
            if key in _PER_MOTOR:
                draws[key] = rng.uniform(low, high, C.NUM_JOINTS).tolist()
            elif key in _PER_AXIS:
                draws[key] = rng.uniform(low, high, 3).tolist()
            elif key == "motor_asymmetry":
                draws[key] = rng.uniform(low, high, (3, C.NUM_JOINTS)).tolist()
            else:
                draws[key] = float(rng.uniform(low, high))
        return draws

    def apply(self, model: mujoco.MjModel, draws: Mapping[str, Any], control_dt: float,
              data: mujoco.MjData | None = None) -> None:
        """Write one episode's figures into ``model``, starting from the nominal ones.

        :param model: the env's model.
        :param draws: :meth:`draw`'s result.
        :param control_dt: the policy period (s), for the push rate.
        :param data: the env's data: with it, MuJoCo's derived constants (the bodies' and joints' inverse weights,
            which scale the contact solver) are recomputed for the new masses (``mj_setConst``, about 25 us).
        """
        for field, nominal in self._nominal.items():
            getattr(model, field)[:] = nominal
        model.opt.gravity[:] = self._nominal_gravity
        contact, feet, floor, trunk = self._contact, self._feet, self._floor, self._trunk
        if "friction" in draws:
            model.geom_friction[contact, 0] = draws["friction"]
        if "torsional_friction_ground" in draws:
            model.geom_friction[floor, 1] = draws["torsional_friction_ground"]
        if "torsional_friction_feet" in draws:
            model.geom_friction[feet, 1] = draws["torsional_friction_feet"]
        if "rolling_friction" in draws:
            model.geom_friction[contact, 2] = draws["rolling_friction"]
        if "contact_stiffness" in draws:
            model.geom_solref[contact] = (-draws["contact_stiffness"], -draws["contact_damping"])
        if "gravity" in draws:
            model.opt.gravity[:] = (0.0, 0.0, -draws["gravity"])
        if "added_mass" in draws:
            mass = self._nominal["body_mass"][trunk]
            model.body_mass[trunk] = mass + draws["added_mass"]
            model.body_inertia[trunk] = self._nominal["body_inertia"][trunk] * (mass + draws["added_mass"]) / mass
        if "com_shift" in draws:
            model.body_ipos[trunk] = self._nominal["body_ipos"][trunk] + np.asarray(draws["com_shift"])
        if "foot_radius" in draws:
            model.geom_size[feet, 0] = draws["foot_radius"]
            model.geom_rbound[feet] = draws["foot_radius"]
        joints = (("joint_damping", "dof_damping", 6), ("joint_armature", "dof_armature", 6),
                  ("joint_frictionloss", "dof_frictionloss", 6), ("joint_stiffness", "jnt_stiffness", 1))
        for key, field, first in joints:  # the free joint's 6 dofs (1 joint) first, then the 12 motors
            if key in draws:
                getattr(model, field)[first:] = draws[key]
        asymmetry = np.asarray(draws.get("motor_asymmetry", np.ones((3, C.NUM_JOINTS))))
        strength = draws.get("motor_strength", 1.0) * asymmetry[0]
        kp = self.kp * draws.get("kp_factor", 1.0) * asymmetry[1]
        kd = self.kd * draws.get("kd_factor", 1.0) * asymmetry[2]
        offset = np.asarray(draws.get("joint_offset", np.zeros(C.NUM_JOINTS)))
        if any(key in draws for key in ("motor_asymmetry", "motor_strength", "kp_factor", "kd_factor", "joint_offset")):
            # tau = clip(strength (kp (q* - (q + offset)) - kd dq), +-strength limit): the drive holds the measured
            # angle q + offset
            model.actuator_gainprm[:, 0] = strength * kp
            model.actuator_biasprm[:, 0] = -strength * kp * offset
            model.actuator_biasprm[:, 1] = -strength * kp
            model.actuator_biasprm[:, 2] = -strength * kd
            model.actuator_forcerange[:] = np.stack([-strength * self.torque_limit, strength * self.torque_limit], 1)
        if data is not None:
            mujoco.mj_setConst(model, data)
        interval = self.ranges.get("push_interval", C.DOMAIN_RANDOMIZATION["default"]["push_interval"])
        self.push_probability = control_dt / interval if "push_velocity" in self.ranges else 0.0

    def push(self, rng: np.random.Generator, data: mujoco.MjData) -> list[float] | None:
        """Maybe push the trunk (before a step): with probability ``control_dt / push_interval``, a velocity drawn
        from ``push_velocity`` on each axis is added to the trunk's (probability 1/2) or replaces it, times
        ``push_factor``.

        :param rng: the env's generator.
        :param data: the env's data (the free joint's linear velocity, world frame, is changed).
        :return: the drawn push (m/s, world frame), or None if there was none.
        """
        if not self.push_probability or rng.random() >= self.push_probability:
            return None
        low, high = self.ranges["push_velocity"]
        velocity = rng.uniform(low, high, 3)
        if rng.random() < 0.5:
            data.qvel[:3] += velocity
        else:
            factor = self.ranges.get("push_factor", C.DOMAIN_RANDOMIZATION["default"]["push_factor"])
            data.qvel[:3] = velocity * factor
        return velocity.tolist()
