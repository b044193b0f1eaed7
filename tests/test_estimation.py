"""The velocity estimator: leg odometry, IMU integration, the stance weights, and the fused estimate."""

import gymnasium as gym
import numpy as np
import pytest

from honeybadger_gym import constants as C
from honeybadger_gym.estimation import VelocityEstimator, leg_odometry, scripted_trot_action, stance_weights
from honeybadger_gym.kinematics import HoneyBadgerKinematics


@pytest.fixture(scope="module")
def kin():
    return HoneyBadgerKinematics()


def test_leg_odometry_recovers_the_trunk_velocity_when_the_feet_stand_still(kin):
    q = C.NOMINAL_JOINT_POS + np.random.default_rng(0).uniform(-0.2, 0.2, 12)
    v, w = np.array([0.4, -0.1, 0.05]), np.array([0.2, -0.3, 0.5])
    feet, jac = kin.foot_positions(q), kin.foot_jacobians(q)
    dq = np.zeros(12)
    for leg in range(4):  # joint velocities that keep each foot still in the world
        rel = -(v + np.cross(w, feet[leg]))
        cols = slice(3 * leg, 3 * leg + 3)
        dq[cols] = np.linalg.solve(jac[leg][:, cols], rel)
    np.testing.assert_allclose(leg_odometry(kin, q, dq, w), v, atol=1e-9)
    np.testing.assert_allclose(leg_odometry(kin, q, dq, w, contact=[1, 0, 0, 1]), v, atol=1e-9)


def test_stance_weights_favour_the_lowest_feet():
    feet = np.array([[0.2, -0.1, -0.30], [0.2, 0.1, -0.25], [-0.2, 0.1, -0.30], [-0.2, -0.1, -0.25]])
    w = stance_weights(feet, np.array([1.0, 0, 0, 0]), height_scale=0.01)
    np.testing.assert_allclose(w, [1, np.exp(-5), 1, np.exp(-5)])
    # "lowest" is along gravity: pitched 90 deg nose-down, the front feet are the low ones
    nose_down = np.array([np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0])
    w = stance_weights(feet, nose_down, height_scale=0.01)
    assert w[0] == 1.0 and w[1] == 1.0 and w[2] < 1e-6


def test_imu_integration_of_a_constant_acceleration(kin):
    est = VelocityEstimator(kin, use_odometry=False)
    level = np.array([1.0, 0, 0, 0])
    for _ in range(200):  # 1 s at 200 Hz, accelerating forward at 0.5 m/s^2
        est.predict(level, np.zeros(3), np.array([0.5, 0.0, 9.81]), 0.005)
    np.testing.assert_allclose(est.v, [0.5, 0.0, 0.0], atol=1e-9)
    # at rest the accelerometer reads +g in the body frame, whatever the tilt: no velocity builds up
    est.reset()
    tilt = np.array([np.cos(0.1), np.sin(0.1), 0, 0])  # 0.2 rad roll
    gravity_reaction = np.array([0, 9.81 * np.sin(0.2), 9.81 * np.cos(0.2)])
    for _ in range(200):
        est.predict(tilt, np.zeros(3), gravity_reaction, 0.005)
    np.testing.assert_allclose(est.v, 0.0, atol=1e-9)


def test_the_kalman_correction_pulls_a_drifting_estimate_to_the_odometry(kin):
    est = VelocityEstimator(kin)
    est.reset(velocity=np.array([1.0, 0.0, 0.0]))  # wrong by 1 m/s, standing still
    for _ in range(200):  # 1 s at 200 Hz
        est.update(np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0, 0, 9.81]), C.NOMINAL_JOINT_POS,
                   np.zeros(12), 0.005)
    assert np.abs(est.v).max() < 0.01


@pytest.fixture(scope="module")
def trot_estimates():
    """10 s of an open-loop CPG trot with the robot's sensor noise: the true velocity and two estimates."""
    out = {}
    for name, kwargs in (("fused", {}), ("imu", {"use_odometry": False})):
        env = gym.make("HoneyBadger-TrackX-CPG-v0", observation_noise="robot", velocity_source="estimated",
                       estimator_kwargs=kwargs)
        env.reset(seed=0)
        cpg = env.unwrapped.core.controller.cpg
        true, est = [], []
        for _ in range(400):
            *_, terminated, truncated, info = env.step(scripted_trot_action(cpg.leg_phases))
            assert not terminated
            true.append(info["velocity"])
            est.append(info["velocity_estimate"])
        out[name] = (np.array(true), np.array(est))
        env.close()
    return out


def test_fused_estimate_stays_within_0_15_m_s_rms_over_10_s_of_trot(trot_estimates):
    true, est = trot_estimates["fused"]
    assert true[:, 0].mean() > 0.05 and np.abs(true[:, 0]).max() > 0.2  # it does walk, and sways
    rms = np.sqrt(((est - true)[:, :2] ** 2).mean(axis=0))
    assert rms[0] < 0.15 and rms[1] < 0.15
    assert abs((est - true)[:, 0].mean()) < 0.1  # (all four feet averaged instead: about -0.2)


def test_imu_alone_drifts(trot_estimates):
    true, est = trot_estimates["imu"]
    assert np.sqrt(((est - true)[:, 0] ** 2).mean()) > 0.3


def test_estimated_velocity_is_what_the_policy_and_the_reward_see():
    env = gym.make("HoneyBadger-TrackX-JTP-v0", velocity_source="estimated",
                   observation_scales={"linear_velocity": 1.0})
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(np.zeros(12))
    np.testing.assert_allclose(obs[42:45], info["velocity_estimate"])
    assert not np.allclose(info["velocity_estimate"], info["velocity"])  # the truth is kept apart
    assert info["reward_terms"]["task"] == pytest.approx(
        __import__("honeybadger_gym.rewards", fromlist=["x"]).track_velocity(info["velocity_estimate"][0], 0.5))
    with pytest.raises(ValueError, match="velocity_source"):
        gym.make("HoneyBadger-TrackX-JTP-v0", velocity_source="gps")


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rolling_joint_velocities(kin, q, v, w):
    """Joint velocities with which every foot sphere rolls on the ground without slipping while the (level) trunk
    moves at v and turns at w: each contact point (the sphere's lowest point) is still, its centre is not."""
    p, jv, jw = (np.array(a) for a in kin.leg_kinematics(q))
    ru = C.FOOT_RADIUS * np.array([0.0, 0.0, 1.0])
    dq = np.zeros(12)
    for leg in range(4):  # v + w x p + Jv dq - (w + Jw dq) x (r up) = 0, linear in dq
        lhs = jv[leg] + _skew(ru) @ jw[leg]
        dq[3 * leg:3 * leg + 3] = np.linalg.solve(lhs, -(v + np.cross(w, p[leg]) + np.cross(ru, w)))
    return dq


def test_rolling_feet_give_the_trunk_velocity_only_with_the_rolling_correction(kin):
    q = C.NOMINAL_JOINT_POS + np.random.default_rng(3).uniform(-0.2, 0.2, 12)
    v, w = np.array([0.8, -0.2, 0.0]), np.array([0.1, -0.2, 0.4])
    dq = _rolling_joint_velocities(kin, q, v, w)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    odometry, _ = VelocityEstimator(kin).foot_readings(q, dq, w, level)
    np.testing.assert_allclose(odometry, np.tile(v, (4, 1)), atol=1e-9)  # every foot says v
    centre_odometry, _ = VelocityEstimator(kin, rolling=False).foot_readings(q, dq, w, level)
    error = centre_odometry[:, 0] - v[0]
    assert np.all(np.abs(error) > 0.02)  # the still-centre model misreads a rolling foot


def test_effort_tells_a_loaded_foot_from_a_swinging_one(kin):
    """A leg's joint torques that hold up 60 N of ground force make its foot trusted; a swinging leg's small torques
    do not, whatever the foot's height (the height rule trusts the lowest foot, loaded or not)."""
    q = C.NOMINAL_JOINT_POS.copy()
    jac = kin.foot_jacobians(q)
    force = np.array([0.0, 0.0, 60.0])  # the ground pushes the foot up
    effort = np.zeros(12)
    for leg in (0, 2):  # legs FR and RL stand: tau = -J^T F (the joints hold the ground's force)
        cols = slice(3 * leg, 3 * leg + 3)
        effort[cols] = -jac[leg][:, cols].T @ force
    effort[3:6] = effort[9:12] = 0.1  # the others swing
    estimator = VelocityEstimator(kin)
    _, trust = estimator.foot_readings(q, np.zeros(12), np.zeros(3), np.array([1.0, 0, 0, 0]), effort)
    assert trust[0] > 0.99 and trust[2] > 0.99 and trust[1] < 0.05 and trust[3] < 0.05
    _, by_height = VelocityEstimator(kin, contact="height").foot_readings(q, np.zeros(12), np.zeros(3),
                                                                          np.array([1.0, 0, 0, 0]))
    assert by_height.min() > 0.5  # the standing pose: every foot as low, every foot trusted


def test_the_gate_leaves_out_a_slipping_foot(kin):
    """Three feet stand at 0.5 m/s and one slides (its odometry says 2.5 m/s): without the gate the estimate is
    dragged by a quarter of the slide, with it the slipping foot is left out."""
    estimates = {}
    for gate in (3.0, None):
        estimator = VelocityEstimator(kin, gate=gate)
        estimator.reset(velocity=np.array([0.5, 0.0, 0.0]))
        for _ in range(40):
            estimator.predict(np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0.0, 0.0, 9.81]), 0.005)
            odometry = [(0.5, 0.0, 0.0)] * 3 + [(2.5, 0.0, 0.0)]
            estimator._fuse(odometry, [1.0] * 4, 0.005)
        estimates[gate] = estimator.v[0]
        if gate is not None:
            assert estimator.weights[3] == 0.0 and min(estimator.weights[:3]) == 1.0
    assert estimates[3.0] == pytest.approx(0.5, abs=0.01)
    assert estimates[None] > 0.9  # the mean of the four odometries is 1.0


def test_a_wrong_start_recovers_through_the_lock_out(kin):
    """An estimate wrong by 1 m/s (a restart while walking) is far outside every foot's gate: after ``lock_time``
    of refusals the filter trusts the legs again and converges."""
    estimator = VelocityEstimator(kin)
    estimator.reset(velocity=np.array([-0.5, 1.0, 0.0]))
    for _ in range(100):  # 0.5 s at 200 Hz, the legs saying 0.5 m/s forward
        estimator.predict(np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0.0, 0.0, 9.81]), 0.005)
        estimator._fuse([(0.5, 0.0, 0.0)] * 4, [1.0] * 4, 0.005)
    np.testing.assert_allclose(estimator.v, [0.5, 0.0, 0.0], atol=0.02)
    stuck = VelocityEstimator(kin, lock_time=1e9)  # never let the legs back in: it stays wrong
    stuck.reset(velocity=np.array([-0.5, 1.0, 0.0]))
    for _ in range(100):
        stuck.predict(np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0.0, 0.0, 9.81]), 0.005)
        stuck._fuse([(0.5, 0.0, 0.0)] * 4, [1.0] * 4, 0.005)
    assert stuck.v[1] > 0.9


def test_the_estimate_holds_at_walking_speed_where_the_former_model_read_low(load_benchmark):
    """The benchmark's JTP 1.0 m/s trot, 3 s: the default estimate's bias stays within the goal (0.05 m/s), the
    model behind the previous default (the lowest feet, no rolling, no gate) reads it far too low."""
    bench = load_benchmark("velocity_estimation")
    env_id, family, params, command, _ = bench.GAITS["JTP 1.0 m/s"]
    result = bench.run(env_id, bench.open_loop_actor(family, params), seed=0, seconds=3.0, command=command)
    assert result["true"][0] > 0.8 and not result["fell"]
    assert abs(result["default"]["bias"][0]) < 0.05 and result["default"]["rms"][0] < 0.1
    assert result["former"]["bias"][0] < -0.3
    assert bench.meets(result) and not bench.meets(result, "former")
