"""Pinocchio FK and Jacobians against MuJoCo; the analytic IK against FK."""

import mujoco
import numpy as np
import pytest

from honeybadger_gym import constants as C
from honeybadger_gym.kinematics import HoneyBadgerKinematics


@pytest.fixture(scope="module")
def kin():
    return HoneyBadgerKinematics()


def cpg_workspace(kin, rng, n):
    """Foot targets the CPG can ask for: nominal feet, plus the offset box, plus a swing height."""
    box = np.maximum(C.CPG_OFFSET_BOUND, C.CPG_OFFSET_BOUND_OMNI)  # both tasks' boxes
    for _ in range(n):
        offsets = rng.uniform(-1, 1, (4, 3)) * box
        offsets[:, 2] += rng.uniform(0, C.CPG_FOOT_HEIGHT, 4)
        yield kin.nominal_foot_positions + offsets


def test_pinocchio_feet_equal_mujoco_foot_sites(kin):
    m = mujoco.MjModel.from_xml_path(str(C.ROBOT_XML))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(C.JOINT_LOWER, C.JOINT_UPPER)
        d.qpos[:7] = (0, 0, 0, 1, 0, 0, 0)  # trunk at the origin, level: world = trunk frame
        d.qpos[7:] = q
        mujoco.mj_kinematics(m, d)
        mj_feet = np.stack([d.site(f).xpos for f in C.FOOT_NAMES])
        np.testing.assert_allclose(kin.foot_positions(q), mj_feet, atol=1e-6, rtol=0)


def test_nominal_feet_and_ik_of_them_is_the_nominal_pose(kin):
    feet = kin.nominal_foot_positions
    np.testing.assert_allclose(feet[:, 2], C.FOOT_RADIUS - C.HOME_TRUNK_HEIGHT, atol=1e-4)
    np.testing.assert_allclose(kin.inverse_kinematics(feet), C.NOMINAL_JOINT_POS, atol=1e-9)


def test_ik_then_fk_returns_the_target_over_the_cpg_workspace(kin):
    rng = np.random.default_rng(1)
    for target in cpg_workspace(kin, rng, 500):
        q = kin.inverse_kinematics(target)
        np.testing.assert_allclose(kin.foot_positions(q), target, atol=1e-6, rtol=0)
        assert np.all(q >= C.JOINT_LOWER) and np.all(q <= C.JOINT_UPPER), "CPG workspace leaves the joint ranges"


def test_fk_then_ik_recovers_joint_angles_on_the_nominal_knee_branch(kin):
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = C.NOMINAL_JOINT_POS + rng.uniform(-0.4, 0.4, 12)
        np.testing.assert_allclose(kin.inverse_kinematics(kin.foot_positions(q)), q, atol=1e-8)


def test_jacobians_match_finite_differences(kin):
    q = C.NOMINAL_JOINT_POS + np.random.default_rng(3).uniform(-0.3, 0.3, 12)
    jac = kin.foot_jacobians(q)
    assert jac.shape == (4, 3, 12)
    eps = 1e-6
    numeric = np.stack([(kin.foot_positions(q + eps * e) - kin.foot_positions(q - eps * e)) / (2 * eps)
                        for e in np.eye(12)], axis=-1)
    np.testing.assert_allclose(jac, numeric, atol=1e-8)
    # a foot moves only with its own leg's joints
    for leg in range(4):
        others = [j for j in range(12) if j // 3 != leg]
        assert np.all(jac[leg][:, others] == 0)


def test_unreachable_targets_raise_a_clear_error_or_clip(kin):
    far = kin.nominal_foot_positions.copy()
    far[2, 2] -= 0.5  # rear-left foot 0.8 m below the trunk: beyond the 0.4 m leg
    with pytest.raises(ValueError, match="leg rl is unreachable.*too far"):
        kin.inverse_kinematics(far)
    near = kin.nominal_foot_positions.copy()
    near[0] = C.HIP_PLACEMENT["fr"][0]  # the front-right foot inside its own hip
    with pytest.raises(ValueError, match="leg fr is unreachable"):
        kin.inverse_kinematics(near)
    q = kin.inverse_kinematics(far, clip=True)
    assert np.all(np.isfinite(q))
    # clipped: the rear-left leg stretched straight towards the target
    np.testing.assert_allclose(np.linalg.norm(kin.foot_positions(q)[2] - far[2]), 0.5 - 0.107, atol=0.02)


@pytest.mark.parametrize("bad", [np.zeros((4, 2)), np.zeros(12), np.full((4, 3), np.nan)])
def test_malformed_targets_raise(kin, bad):
    with pytest.raises(ValueError):
        kin.inverse_kinematics(bad)


def test_joint_angles_of_the_wrong_shape_raise(kin):
    with pytest.raises(ValueError, match="shape"):
        kin.foot_positions(np.zeros(11))
