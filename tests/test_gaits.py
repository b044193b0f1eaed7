"""honeybadger_gym.gaits: the open-loop families are mirrored trots on each leg's phase, in both offset spaces."""

import math

import numpy as np
import pytest

from honeybadger_gym import constants as C
from honeybadger_gym import gaits as gait
from honeybadger_gym.kinematics import HoneyBadgerKinematics


def test_jtp_family_is_a_mirrored_trot():
    params = (2.0, 0.8, 0.5, 0.7, 0.1, -0.2, 0.0, 0.0)
    for t in np.linspace(0.0, 0.5, 7):
        a = gait.jtp_action(params, t).reshape(4, 3)
        np.testing.assert_allclose(a[:, 0], 0.0)  # no abduction amplitude: j0 stays at the nominal pose
        fr, fl, rl, rr = a
        # a diagonal pair moves together: FR with RL mirrored, FL with RR mirrored
        np.testing.assert_allclose(fr, -rl, atol=1e-12)
        np.testing.assert_allclose(rr, -fl, atol=1e-12)
        # half a cycle later (f = 2 Hz: 0.25 s) pair A does what pair B did
        later = gait.jtp_action(params, t + 0.25).reshape(4, 3)
        np.testing.assert_allclose(later[0], a[3], atol=1e-12)
    # j1 at t = 0 for pair A: b1 + a1 sin(0), in the right legs' sign
    np.testing.assert_allclose(gait.jtp_action(params, 0.0)[1], 0.1, atol=1e-12)
    assert math.copysign(1.0, C.NOMINAL_JOINT_POS[1]) == gait.JTP_SIDE[0]
    # amplitudes beyond 1 clip to the action's box
    assert np.abs(gait.jtp_action((3.0, 2.5, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0), 0.1)).max() == 1.0
    # the abduction moves every foot the same way sideways: the same sign of foot y for the same pair phase
    kin = HoneyBadgerKinematics()
    sideways = (2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, math.pi / 2)  # j0 = 0.5 cos(theta): pair A left, B right
    q = C.NOMINAL_JOINT_POS + gait.jtp_action(sideways, 0.0) * np.tile(C.JTP_ACTION_SCALE, 4)
    dy = (kin.foot_positions(q) - kin.nominal_foot_positions)[:, 1]
    assert dy[0] > 0.02 and dy[2] > 0.02 and dy[1] < -0.02 and dy[3] < -0.02  # FR, RL left; FL, RR right


def test_cpg_family_follows_each_legs_phase():
    params = (0.5, 0.0, 0.25, math.pi / 2, 0.0, 0.0)
    a = gait.cpg_action(params, np.array([0.0, 0.5, 0.0, 0.5])).reshape(4, 3)
    np.testing.assert_allclose(a[:, 0], 0.0, atol=1e-12)  # sin(0) and sin(pi)
    np.testing.assert_allclose(a[:, 1], [0.25, -0.25, 0.25, -0.25], atol=1e-12)  # cos: the pairs opposite
    np.testing.assert_allclose(a[:, 2], 0.0)
    quarter = gait.cpg_action(params, np.array([0.25, 0.75, 0.25, 0.75])).reshape(4, 3)
    np.testing.assert_allclose(quarter[:, 0], [0.5, -0.5, 0.5, -0.5], atol=1e-12)


def test_cpg_family_in_joint_space_moves_every_foot_alike():
    """In joint space the family's x, y and z drive j1, j0 and j2, signed so that each foot moves the same way."""
    from honeybadger_gym.control.cpg import CPGController, TrotCPG
    from honeybadger_gym.control.filters import NoFilter

    kin = HoneyBadgerKinematics()
    ctrl = CPGController(NoFilter(), TrotCPG(dt=0.025), kin, C.CPG_JOINT_OFFSET_BOUND, offset_space="joint")
    ctrl.reset()
    phases = np.full(4, 0.25)  # sin = 1 on every leg
    bare = ctrl.foot_targets(np.zeros(12))
    for axis, (amplitudes, moved) in enumerate((((1.0, 0.0, 0.0), 0), ((0.0, 1.0, 0.0), 1))):
        params = (amplitudes[0], 0.0, amplitudes[1], 0.0, amplitudes[2], 0.0)
        shift = ctrl.foot_targets(gait.cpg_action(params, phases, "joint")) - bare
        assert np.all(shift[:, moved] > 0.03), (axis, shift)  # x: j1 swings every foot forward; y: j0 left
    np.testing.assert_allclose(gait.cpg_action((0.5, 0.0, 0.0, 0.0, 0.0, 0.0), phases, "joint").reshape(4, 3)[:, 1],
                               0.5 * gait.JTP_SIDE)  # the left legs' j1 mirrored
    with pytest.raises(ValueError, match="offset_space 'hip'"):
        gait.cpg_action((0.5, 0.0, 0.0, 0.0, 0.0, 0.0), phases, "hip")


def test_split_abduction_scales_only_the_rear_hips():
    sideways = (2.0, 0.3, 0.2, 0.4, 0.0, 0.0, 0.5, math.pi / 2)
    assert gait.JTP_REAR.tolist() == [False, False, True, True]  # fr, fl, rl, rr
    for t in (0.0, 0.07, 0.19):
        alike = gait.jtp_action(sideways, t).reshape(4, 3)
        np.testing.assert_array_equal(gait.jtp_action((*sideways, 1.0), t).reshape(4, 3), alike)  # k0 = 1: alike
        split = gait.jtp_action((*sideways, 0.4), t).reshape(4, 3)
        np.testing.assert_array_equal(split[:2], alike[:2])  # the front legs untouched
        np.testing.assert_allclose(split[2:, 0], 0.4 * alike[2:, 0], atol=1e-12)  # the rear hips' j0 scaled
        np.testing.assert_array_equal(split[2:, 1:], alike[2:, 1:])  # their j1 and j2 untouched
    names = gait.FAMILIES["jtp_split"]["names"]
    assert names[:8] == gait.FAMILIES["jtp"]["names"] and names[8] == "k0"
