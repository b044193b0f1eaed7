"""Filters, JTP, the CPG's clock and spline, and the PD law."""

import math

import numpy as np
import pytest

from honeybadger_gym import constants as C
from honeybadger_gym.control import (
    CPGController,
    JTPController,
    LowPassFilter,
    NoFilter,
    OneEuroFilter,
    TrotCPG,
    foot_height,
    make_filter,
    pd_torque,
)
from honeybadger_gym.control.filters import smoothing_factor
from honeybadger_gym.kinematics import HoneyBadgerKinematics

DT = 1.0 / C.CONTROL_FREQUENCY


# ------------------------------------------------------------------------------------------ filters
def test_low_pass_step_response_is_first_order_with_the_papers_cutoff():
    f = LowPassFilter(DT)  # 0.4 Hz
    alpha = 1.0 / (1.0 + 1.0 / (2 * math.pi * 0.4 * DT))
    assert f.alpha == pytest.approx(alpha)
    assert f(np.zeros(3)).tolist() == [0, 0, 0]  # the first sample passes
    ys = [f(np.ones(3))[0] for _ in range(40)]
    np.testing.assert_allclose(ys, 1 - (1 - alpha) ** np.arange(1, 41))
    # after one time constant tau = 1 / (2 pi fc) the response is close to 1 - 1/e
    tau_steps = int(round(1 / (2 * math.pi * 0.4) / DT))
    assert ys[tau_steps - 1] == pytest.approx(1 - math.exp(-1), abs=0.03)


def test_one_euro_with_beta_zero_is_a_low_pass_at_mincutoff():
    euro = OneEuroFilter(DT, mincutoff=2.5, beta=0.0)
    low = LowPassFilter(DT, cutoff=2.5)
    rng = np.random.default_rng(0)
    for x in rng.normal(size=(50, 12)):
        np.testing.assert_allclose(euro(x), low(x), atol=1e-12)


def test_one_euro_lags_less_when_the_signal_moves_fast():
    ramp = np.linspace(0, 1, 20)[:, None] * np.ones((1, 2))
    slow = OneEuroFilter(DT, beta=0.0)
    adaptive = OneEuroFilter(DT)  # paper: beta 0.1
    lag_slow = [r[0] - slow(r)[0] for r in ramp][-1]
    lag_adaptive = [r[0] - adaptive(r)[0] for r in ramp][-1]
    assert 0 < lag_adaptive < lag_slow


def test_one_euro_holds_a_constant_and_its_cutoff_follows_the_paper():
    f = OneEuroFilter(DT)
    for _ in range(10):
        np.testing.assert_allclose(f(np.full(12, 0.3)), 0.3)
    # one jump of size s: dx = s / dt, low-passed once at dcutoff, then f_c = mincutoff + beta |dx_hat|
    f = OneEuroFilter(DT)
    f(np.zeros(1))
    s = 0.5
    dx_hat = smoothing_factor(C.ONE_EURO_DCUTOFF, DT) * s / DT
    alpha = smoothing_factor(C.ONE_EURO_MINCUTOFF + C.ONE_EURO_BETA * dx_hat, DT)
    assert f(np.array([s]))[0] == pytest.approx(alpha * s)


def test_filters_reset_and_make_filter_validates():
    f = make_filter("one_euro", DT)
    f(np.zeros(2))
    f(np.ones(2))
    f.reset()
    np.testing.assert_allclose(f(np.full(2, 7.0)), 7.0)  # after reset the first sample passes
    assert isinstance(make_filter("none", DT), NoFilter)
    assert isinstance(make_filter("low_pass", DT, cutoff=1.0), LowPassFilter)
    with pytest.raises(ValueError, match="unknown action_filter 'kalman'"):
        make_filter("kalman", DT)
    with pytest.raises(ValueError):
        OneEuroFilter(DT, mincutoff=-1)


@pytest.mark.parametrize("name, kwargs", [("one_euro", {}), ("one_euro", {"beta": 0.0}), ("low_pass", {"cutoff": 2.5})])
def test_a_filter_started_at_zero_smooths_the_first_samples_as_if_it_had_been_fed_zeros(name, kwargs):
    rng = np.random.default_rng(1)
    xs = rng.uniform(-1, 1, size=(20, 12))
    started = make_filter(name, DT, start="zero", **kwargs)
    fed = make_filter(name, DT, **kwargs)
    for _ in range(2):  # and again after a reset
        started.reset()
        fed.reset()
        fed(np.zeros(12))  # a filter that saw the zero action first (at rest: its derivative is zero)
        for x in xs:
            np.testing.assert_allclose(started(x), fed(x), atol=1e-12)


def test_one_euro_started_at_zero_ramps_a_jump_from_rest_over_a_few_steps():
    f = OneEuroFilter(DT, start="zero")
    ys = [f(np.ones(1))[0] for _ in range(6)]
    # the paper's figures at 40 Hz: half of a full-scale jump at the first sample, 0.8 at the third, rising
    assert ys[0] == pytest.approx(0.496, abs=1e-3) and ys[2] == pytest.approx(0.816, abs=1e-3)
    assert all(a < b < 1.0 for a, b in zip(ys, ys[1:]))
    assert OneEuroFilter(DT)(np.ones(1))[0] == 1.0  # the default: the first sample passes
    with pytest.raises(ValueError, match="unknown filter start 'rest'"):
        make_filter("low_pass", DT, start="rest")
    # switched off, a config's start still holds (there is no state to start) and is still checked
    x = np.linspace(-1, 1, 12)
    np.testing.assert_array_equal(make_filter("none", DT, start="zero")(x), x)
    with pytest.raises(ValueError, match="unknown filter start 'rest'"):
        make_filter("none", DT, start="rest")
    with pytest.raises(ValueError, match="takes no keywords but start, got \\['cutoff'\\]"):
        make_filter("none", DT, cutoff=1.0)


# ------------------------------------------------------------------------------------------ JTP
def test_jtp_targets_are_nominal_plus_phi_times_action():
    jtp = JTPController(NoFilter())
    np.testing.assert_allclose(jtp.joint_targets(np.zeros(12)), C.NOMINAL_JOINT_POS)
    np.testing.assert_allclose(jtp.joint_targets(np.ones(12)) - C.NOMINAL_JOINT_POS, [0.2, 0.4, 0.4] * 4)
    a = np.linspace(-1, 1, 12)
    np.testing.assert_allclose(jtp.joint_targets(a), C.NOMINAL_JOINT_POS + a * np.tile([0.2, 0.4, 0.4], 4))
    with pytest.raises(ValueError):
        JTPController(NoFilter(), action_scale=(0.2, 0.4))


def test_jtp_filters_before_scaling():
    jtp = JTPController(LowPassFilter(DT, cutoff=0.4))
    jtp.joint_targets(np.zeros(12))
    first = jtp.joint_targets(np.ones(12)) - C.NOMINAL_JOINT_POS
    np.testing.assert_allclose(first, jtp.filter.alpha * np.tile([0.2, 0.4, 0.4], 4))


# ------------------------------------------------------------------------------------------ CPG
def test_cpg_foot_height_spline_over_a_cycle():
    h = C.CPG_FOOT_HEIGHT
    assert foot_height(0.0) == 0.0
    assert foot_height(0.125) == pytest.approx(h / 2)
    assert foot_height(0.25) == pytest.approx(h)
    assert foot_height(0.375) == pytest.approx(h / 2)
    assert foot_height(0.5) == pytest.approx(0.0, abs=1e-15)
    for stance in (0.51, 0.75, 0.99):
        assert foot_height(stance) == 0.0
    assert foot_height(1.25) == pytest.approx(h)  # periodic
    # the paper's cubic: h(-2t^3 + 3t^2) rising, t = 4 psi
    t = 0.3
    assert foot_height(t / 4) == pytest.approx(h * (-2 * t**3 + 3 * t**2))
    # smooth: zero slope at lift-off, apex and touch-down
    eps = 1e-6
    for psi in (eps, 0.25, 0.5 - eps):
        slope = (foot_height(psi + eps) - foot_height(psi - eps)) / (2 * eps)
        assert abs(slope) < 1e-3
    np.testing.assert_allclose(foot_height(np.array([0.0, 0.25])), [0.0, h])


def test_trot_pairs_are_half_a_cycle_apart_and_the_clock_runs_at_the_frequency():
    cpg = TrotCPG(frequency=2.0, dt=DT)
    np.testing.assert_allclose(cpg.leg_phases, [0.0, 0.5, 0.0, 0.5])  # FR+RL vs FL+RR
    np.testing.assert_allclose(cpg.pair_phases, [0.0, 0.5])
    cpg.advance()
    assert cpg.phase == pytest.approx(2.0 * DT)
    for _ in range(19):
        cpg.advance()
    assert cpg.phase == pytest.approx(0.0, abs=1e-9) or cpg.phase == pytest.approx(1.0)  # 20 steps = 0.5 s = 1 cycle
    heights = []
    cpg.reset()
    for _ in range(20):
        heights.append(cpg.foot_heights())
        cpg.advance()
    heights = np.array(heights)
    # a diagonal pair swings together, and the two pairs never swing at the same time
    np.testing.assert_allclose(heights[:, 0], heights[:, 2])
    np.testing.assert_allclose(heights[:, 1], heights[:, 3])
    assert np.all(np.minimum(heights[:, 0], heights[:, 1]) == 0.0)
    assert heights[:, 0].max() == pytest.approx(C.CPG_FOOT_HEIGHT)


def test_cpg_controller_tracks_the_trot_through_the_ik():
    kin = HoneyBadgerKinematics()
    ctrl = CPGController(NoFilter(), TrotCPG(dt=DT), kin)
    ctrl.reset()
    for _ in range(20):
        q = ctrl.joint_targets(np.zeros(12))
        feet = kin.foot_positions(q)
        expected = kin.nominal_foot_positions.copy()
        expected[:, 2] += ctrl.cpg.foot_heights()
        np.testing.assert_allclose(feet, expected, atol=1e-9)
        ctrl.advance()
    # a full action moves each foot by the bound
    ctrl.reset()
    action = np.tile([1.0, -1.0, 0.5], 4)
    feet = kin.foot_positions(ctrl.joint_targets(action))
    np.testing.assert_allclose(feet - kin.nominal_foot_positions, np.tile(np.array(C.CPG_OFFSET_BOUND) *
                                                                         [1, -1, 0.5], (4, 1)), atol=1e-9)
    np.testing.assert_allclose(ctrl.observation(), [0.0, 0.5])  # the two pairs' phases
    smooth = CPGController(NoFilter(), TrotCPG(dt=DT), kin, phase_observation="sin_cos")
    np.testing.assert_allclose(smooth.observation(), [0.0, 1.0])  # sin, cos of pair A's phase angle
    for _ in range(3):
        smooth.advance()
        ctrl.advance()
    np.testing.assert_allclose(ctrl.observation(), [0.15, 0.65])  # 3 periods of 0.05 cycle
    np.testing.assert_allclose(smooth.observation(), [math.sin(0.3 * math.pi), math.cos(0.3 * math.pi)])


def test_cpg_joint_offsets_add_the_bound_to_the_trots_ik_targets():
    """The released experiments' variant: the IK solves the bare trot, and the action moves each joint by its bound."""
    kin = HoneyBadgerKinematics()
    joint = CPGController(NoFilter(), TrotCPG(dt=DT), kin, C.CPG_JOINT_OFFSET_BOUND, offset_space="joint")
    cartesian = CPGController(NoFilter(), TrotCPG(dt=DT), kin)
    action = np.tile([1.0, -1.0, 0.5], 4)
    for ctrl in (joint, cartesian):
        ctrl.reset()
        for _ in range(7):  # mid-swing for one pair
            ctrl.advance()
    bare = cartesian.joint_targets(np.zeros(12))
    np.testing.assert_allclose(joint.joint_targets(np.zeros(12)), bare, atol=1e-12)  # no action: the same trot
    moved = joint.joint_targets(action)
    np.testing.assert_allclose(moved - bare, np.tile(np.array(C.CPG_JOINT_OFFSET_BOUND) * [1, -1, 0.5], 4), atol=1e-12)
    # foot_targets reports where those joint targets put the feet
    np.testing.assert_allclose(joint.foot_targets(action), kin.foot_positions(moved), atol=1e-12)
    with pytest.raises(ValueError, match="offset_space 'hip'"):
        CPGController(NoFilter(), TrotCPG(dt=DT), kin, offset_space="hip")
    with pytest.raises(ValueError, match=r"non-negative angles \(j0, j1, j2\)"):
        CPGController(NoFilter(), TrotCPG(dt=DT), kin, (0.1, -0.1, 0.1), offset_space="joint")


def test_a_uniform_joint_offset_turns_the_footprint_where_a_cartesian_one_shifts_it():
    """Why the joint-space CPG falls less: by the MAB joint convention (a left joint mirrors minus the right),
    the same j0 or j1 offset on every leg moves the feet opposite ways, front against rear or left against
    right, so the footprint turns about the trunk and its centre stays under the trunk. The same Cartesian
    offset moves all four feet one way, which puts the support off the centre of mass (the fall mode of
    a held offset)."""
    kin = HoneyBadgerKinematics()
    joint = CPGController(NoFilter(), TrotCPG(dt=DT), kin, C.CPG_JOINT_OFFSET_BOUND, offset_space="joint")
    cartesian = CPGController(NoFilter(), TrotCPG(dt=DT), kin)
    for axis in (0, 1):  # j0 and j1, or x and y (the knee's j2 and z mostly lift the foot)
        action = np.tile(np.eye(3)[axis], 4)
        for ctrl in (joint, cartesian):
            ctrl.reset()
            shift = (ctrl.foot_targets(action) - ctrl.foot_targets(np.zeros(12)))[:, :2]  # horizontal, per foot
            size = np.linalg.norm(shift, axis=1).mean()
            centre = np.linalg.norm(shift.mean(axis=0))
            if ctrl is cartesian:
                assert centre == pytest.approx(size) and size > 0.01  # all four feet move together
            else:
                assert size > 0.04 and centre < 0.05 * size  # the footprint turns in place
    # the signs behind it: j1 swings fr and rr forward and fl and rl back; j0 moves the front feet left, the rear right
    joint.reset()
    shift = joint.foot_targets(np.tile([0.0, 1.0, 0.0], 4)) - joint.foot_targets(np.zeros(12))
    np.testing.assert_array_equal(np.sign(shift[:, 0]), [1, -1, -1, 1])
    shift = joint.foot_targets(np.tile([1.0, 0.0, 0.0], 4)) - joint.foot_targets(np.zeros(12))
    np.testing.assert_array_equal(np.sign(shift[:, 1]), [1, 1, -1, -1])


# ------------------------------------------------------------------------------------------ PD
def test_pd_law_and_its_clip():
    q, dq = np.zeros(3), np.array([0.0, 1.0, 0.0])
    tau = pd_torque(np.array([0.1, 0.0, 1.0]), q, dq, kp=60, kd=3, torque_limit=16)
    np.testing.assert_allclose(tau, [6.0, -3.0, 16.0])


def test_filters_keep_actions_inside_their_range_so_jtp_targets_stay_in_nominal_plus_phi():
    rng = np.random.default_rng(0)
    for f in (OneEuroFilter(DT), LowPassFilter(DT), OneEuroFilter(DT, beta=10.0)):
        out = np.array([f(rng.choice([-1.0, 1.0], 12)) for _ in range(400)])
        assert out.min() >= -1.0 and out.max() <= 1.0
