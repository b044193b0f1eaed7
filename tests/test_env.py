"""The six registered envs: API conformance, determinism, control timing, observation, episode ends, bad input."""

import copy
import dataclasses
import math
import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from helpers import stand
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import honeybadger_gym
from honeybadger_gym import constants as C
from honeybadger_gym import rewards
from honeybadger_gym.locomotion import observation_slices

ALL_IDS = honeybadger_gym.SIM_ENV_IDS


def test_six_ids_are_registered_with_10_s_episodes():
    assert set(ALL_IDS) == {f"HoneyBadger-{t}-{c}-v0" for t in ("TrackX", "MaxX", "TrackXY") for c in ("JTP", "CPG")}
    for env_id in ALL_IDS:
        assert gym.spec(env_id).max_episode_steps == 400


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_and_sb3_check_env(env_id, make_env):
    gym_check_env(make_env(env_id), skip_render_check=True)
    sb3_check_env(make_env(env_id, wrapped=True), warn=True)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_spaces_and_layout(env_id, make_env):
    env = make_env(env_id)
    size = 55 if env_id.endswith("CPG-v0") else 53
    assert env.observation_space.shape == (size,)
    assert env.action_space.shape == (12,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    assert max(s.stop for s in observation_slices(env.control).values()) == size


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_standing_still_with_zero_action_lasts_the_whole_episode(env_id, make_env):
    env = make_env(env_id, wrapped=True)
    env.reset(seed=0)
    infos, ended = stand(env, 401)
    assert ended == 400, "the episode must be truncated by the time limit at step 400"
    assert not any(i["fell"] for i in infos) and not any(i["safety_trigger"] for i in infos)
    # and it did end as a truncation, not a termination
    env.reset(seed=0)
    for _ in range(399):
        _, _, terminated, truncated, _ = env.step(np.zeros(12))
        assert not terminated and not truncated
    _, _, terminated, truncated, _ = env.step(np.zeros(12))
    assert truncated and not terminated


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_same_seed_same_trajectory(env_id, make_env):
    actions = np.random.default_rng(0).uniform(-1, 1, (60, 12))

    def rollout(seed):
        env = make_env(env_id, wrapped=True, observation_noise="robot")
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, reward, terminated, truncated, _ = env.step(a)
            out.append(np.append(obs, reward))
            if terminated or truncated:
                out.append(env.reset()[0])
        return out

    first, second, other = rollout(3), rollout(3), rollout(4)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other))


def test_envs_pickle_and_run_in_subprocesses():
    for env_id in ALL_IDS:
        env = gym.make(env_id)
        clone = pickle.loads(pickle.dumps(env))
        obs, _ = clone.reset(seed=1)
        assert obs.shape == env.observation_space.shape
        env.close()
        clone.close()
    for env_id in ("HoneyBadger-TrackX-JTP-v0", "HoneyBadger-TrackXY-CPG-v0"):
        vec = SubprocVecEnv([lambda env_id=env_id: gym.make(env_id)] * 2, start_method="fork")
        try:
            vec.seed(0)
            obs = vec.reset()
            for _ in range(5):
                obs, rewards, dones, infos = vec.step(np.zeros((2, 12)))
            assert obs.shape == (2, gym.spec(env_id).kwargs and vec.observation_space.shape[0])
            assert np.all(np.isfinite(rewards)) and "reward_terms" in infos[0]
        finally:
            vec.close()


# ------------------------------------------------------------------------------------------ timing
def test_constructor_sets_the_control_timing(make_env):
    env = make_env(control_frequency=20.0, physics_dt=0.005, kp=25.0, kd=1.0, torque_limit=15.0)
    assert env.n_substeps == 10 and env.control_dt == pytest.approx(0.05)
    np.testing.assert_allclose(env.model.actuator_gainprm[:, 0], 25.0)
    np.testing.assert_allclose(env.model.actuator_biasprm[:, :3], [[0.0, -25.0, -1.0]] * 12)
    np.testing.assert_allclose(env.model.actuator_forcerange, [[-15.0, 15.0]] * 12)
    assert make_env().n_substeps == 5
    with pytest.raises(ValueError, match="whole number of substeps"):
        make_env(control_frequency=30.0)


def test_pd_runs_every_substep_with_the_facts_gains_and_the_torque_clip(make_env):
    # one substep per step: the torque after a step is the PD law at the state the step started from
    env = make_env(control_frequency=200.0, action_delay_range=(0.0, 0.0), action_filter="none")
    env.reset(seed=0)
    q0, dq0 = env.data.qpos[7:].copy(), env.data.qvel[6:].copy()
    action = np.linspace(-1, 1, 12)
    env.step(action)
    target = C.NOMINAL_JOINT_POS + action * np.tile(C.JTP_ACTION_SCALE, 4)
    expected = np.clip(C.KP * (target - q0) - C.KD * dq0, -C.TORQUE_LIMIT, C.TORQUE_LIMIT)
    np.testing.assert_allclose(env.data.actuator_force, expected, atol=1e-9)
    assert np.abs(expected).max() == C.TORQUE_LIMIT  # the clip was exercised
    # and at 40 Hz the law is applied at each of the 5 substeps: equal to a manual loop
    env = make_env(action_delay_range=(0.0, 0.0), action_filter="none")
    env.reset(seed=0)
    m, d = env.model, copy.copy(env.data)
    env.step(action)
    for _ in range(5):
        q, dq = d.qpos[7:].copy(), d.qvel[6:].copy()
        d.ctrl[:] = np.clip(target, C.JOINT_LOWER, C.JOINT_UPPER)
        mujoco.mj_step(m, d)
        # mj_step's torques are the PD law at the substep's starting state
        np.testing.assert_allclose(d.actuator_force, np.clip(C.KP * (target - q) - C.KD * dq, -16, 16), atol=1e-9)
    np.testing.assert_allclose(env.data.qpos, d.qpos, atol=1e-12)


@pytest.mark.parametrize("delay", [0, 1, 3, 4, 7])
def test_action_delay_is_a_whole_number_of_substeps(delay, make_env):
    env = make_env(action_filter="none")
    env.reset(seed=0, options={"action_delay_substeps": delay})
    m, d = env.model, copy.copy(env.data)
    actions = [np.full(12, 0.8), np.full(12, -0.8)]
    for a in actions:
        env.step(a)
    # the same by hand: each new target reaches the drives `delay` substeps after its step began
    targets = [C.NOMINAL_JOINT_POS + a * np.tile(C.JTP_ACTION_SCALE, 4) for a in actions]
    schedule = {k * 5 + delay: np.clip(t, C.JOINT_LOWER, C.JOINT_UPPER) for k, t in enumerate(targets)}
    for substep in range(10):
        if substep in schedule:
            d.ctrl[:] = schedule[substep]
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(env.data.qpos, d.qpos, atol=1e-12)
    if delay >= 1:
        # a delay of one substep really changes the motion
        undelayed = make_env(action_filter="none")
        undelayed.reset(seed=0, options={"action_delay_substeps": 0})
        for a in actions:
            undelayed.step(a)
        assert np.abs(undelayed.data.qpos - env.data.qpos).max() > 1e-6


def test_delays_are_drawn_per_episode_from_the_range(make_env):
    env = make_env()  # default 0 .. 20 ms at 5 ms substeps
    drawn = {env.reset(seed=s)[1]["action_delay_substeps"] for s in range(60)}
    assert drawn == {0, 1, 2, 3, 4}
    env = make_env(action_delay_range=(0.01, 0.01))
    assert {env.reset(seed=s)[1]["action_delay_substeps"] for s in range(5)} == {2}
    with pytest.raises(ValueError):
        make_env(action_delay_range=(0.02, 0.01))


# ------------------------------------------------------------------------------------------ observation
def test_observation_layout_by_index(make_env):
    env = make_env("HoneyBadger-TrackXY-CPG-v0", reset_noise_scale=0.0)
    obs, info = env.reset(seed=0, options={"command": (0.3, -0.2)})
    s = observation_slices("cpg")
    assert (s["joint_pos"].start, s["joint_vel"].start, s["prev_action"].start, s["linear_acceleration"].start,
            s["angular_acceleration"].start, s["linear_velocity"].start, s["angular_velocity"].start,
            s["command"].start, s["gravity"].start, s["cpg_phase"].start) == (0, 12, 24, 36, 39, 42, 45, 48, 50, 53)
    np.testing.assert_allclose(obs[0:12], 0.0, atol=1e-12)  # nominal pose, no reset noise
    np.testing.assert_allclose(obs[24:36], 0.0)  # no previous action
    np.testing.assert_allclose(obs[39:42], 0.0)  # no angular acceleration before the first period
    np.testing.assert_allclose(obs[48:50], [0.3, -0.2])
    np.testing.assert_allclose(obs[50:53], [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(obs[53:55], [0.0, 0.5])
    action = np.linspace(-0.5, 0.5, 12)
    for _ in range(40):
        obs, *_ = env.step(action)
    np.testing.assert_allclose(obs[24:36], action)
    np.testing.assert_allclose(obs[53:55], [0.0, 0.5], atol=1e-9)  # 40 steps at 2 Hz = 2 whole cycles
    # scales: the raw readings times the documented scales
    state = env._read_state()
    np.testing.assert_allclose(obs[12:24], state.joint_vel * C.OBSERVATION_SCALES["joint_vel"])
    np.testing.assert_allclose(obs[36:39], state.linear_acceleration * C.OBSERVATION_SCALES["linear_acceleration"])
    np.testing.assert_allclose(obs[42:45], state.linear_velocity * C.OBSERVATION_SCALES["linear_velocity"])
    np.testing.assert_allclose(obs[45:48], state.angular_velocity * C.OBSERVATION_SCALES["angular_velocity"])


def test_cpg_phase_observation_as_sin_and_cos_is_smooth_over_the_cycle_where_the_raw_phases_jump(make_env):
    smooth = make_env("HoneyBadger-TrackX-CPG-v0", reset_noise_scale=0.0, cpg_phase_observation="sin_cos")
    raw = make_env("HoneyBadger-TrackX-CPG-v0", reset_noise_scale=0.0)
    o_smooth, _ = smooth.reset(seed=0)
    o_raw, _ = raw.reset(seed=0)
    seen_smooth, seen_raw = [o_smooth[53:55]], [o_raw[53:55]]
    for _ in range(25):  # a cycle and a quarter: pair A's phase wraps from 0.95 to 0 at step 20
        action = np.zeros(12)
        o_smooth, *_ = smooth.step(action)
        o_raw, *_ = raw.step(action)
        seen_smooth.append(o_smooth[53:55])
        seen_raw.append(o_raw[53:55])
        np.testing.assert_allclose(o_smooth[:53], o_raw[:53])  # only the clock's block differs
    seen_smooth, seen_raw = np.array(seen_smooth), np.array(seen_raw)
    # the raw phases are psi_A and psi_B = psi_A + 1/2, each jumping by 1 once a cycle
    np.testing.assert_allclose(seen_raw[:, 0], np.mod(np.arange(26) / 20, 1.0), atol=1e-9)
    np.testing.assert_allclose(seen_raw[:, 1], np.mod(np.arange(26) / 20 + 0.5, 1.0), atol=1e-9)
    assert np.abs(np.diff(seen_raw, axis=0)).max() == pytest.approx(0.95)
    # sin and cos of the same clock: on the unit circle, no step larger than the clock's 2 pi / 20, and the
    # angle they encode is the phase
    np.testing.assert_allclose(np.linalg.norm(seen_smooth, axis=1), 1.0)
    chord = 2 * math.sin(math.pi / 20)
    np.testing.assert_allclose(np.linalg.norm(np.diff(seen_smooth, axis=0), axis=1), chord, atol=1e-9)
    angle = np.mod(np.arctan2(seen_smooth[:, 0], seen_smooth[:, 1]) / (2 * math.pi), 1.0)
    np.testing.assert_allclose(np.minimum(angle, 1 - angle), np.minimum(seen_raw[:, 0], 1 - seen_raw[:, 0]),
                               atol=1e-9)
    with pytest.raises(ValueError, match="phase_observation 'degrees'"):
        make_env("HoneyBadger-TrackX-CPG-v0", cpg_phase_observation="degrees")


def test_standing_robot_observes_gravity_through_its_imu(make_env):
    env = make_env(reset_noise_scale=0.0, observation_scales={"linear_acceleration": 1.0})
    env.reset(seed=0)
    obs, *_ = stand(env, 80)[0][-1:] and env.step(np.zeros(12))
    np.testing.assert_allclose(obs[36:39], [0, 0, 9.81], atol=0.1)
    np.testing.assert_allclose(obs[42:45], 0.0, atol=0.01)  # standing: no trunk velocity
    with pytest.raises(ValueError, match="unknown observation_scales"):
        make_env(observation_scales={"lidar": 1.0})


def test_angular_acceleration_is_the_gyro_difference_over_the_period(make_env):
    env = make_env(observation_scales={"angular_acceleration": 1.0, "angular_velocity": 1.0})
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    obs, *_ = env.step(rng.uniform(-1, 1, 12))
    for _ in range(5):
        previous_gyro = obs[45:48]
        obs, *_ = env.step(rng.uniform(-1, 1, 12))
        np.testing.assert_allclose(obs[39:42], (obs[45:48] - previous_gyro) * 40.0, atol=1e-9)


def test_robot_observation_noise_has_the_facts_standard_deviations(make_env):
    noisy = make_env(observation_noise="robot", observation_scales={"joint_vel": 1.0, "angular_velocity": 1.0},
                     reset_noise_scale=0.0)
    samples = np.array([noisy.reset(seed=s)[0] for s in range(300)])
    assert samples[:, 12:24].std() == pytest.approx(C.NOISE_JOINT_VEL, rel=0.1)
    assert samples[:, 45:48].std() == pytest.approx(C.NOISE_GYRO, rel=0.15)
    assert samples[:, 0:12].std() == pytest.approx(C.NOISE_JOINT_POS, rel=0.1)
    clean = make_env(reset_noise_scale=0.0)
    assert np.array([clean.reset(seed=s)[0] for s in range(3)])[:, 12:24].std() == 0.0
    with pytest.raises(ValueError, match="observation_noise"):
        make_env(observation_noise="lots")


# ------------------------------------------------------------------------------------------ reward
def test_reward_terms_at_a_known_state(make_env):
    env = make_env(reset_noise_scale=0.0, reward_scale=1.0)  # the paper's formula (registered: the release's x10)
    env.reset(seed=0)
    state = env._read_state()
    state.linear_velocity = np.array([0.75, 0.0, 0.0])  # inside the full-reward band
    state.angular_velocity = np.array([0.0, 0.0, 1.0])
    state.joint_torque = np.full(12, 2.0)
    reward, terms = env.core.reward(state)
    assert terms["task"] == 1.0
    assert terms["yaw"] == pytest.approx(-0.1)
    assert terms["energy"] == pytest.approx(-3e-4 * 48)
    assert terms["upright"] == pytest.approx(0.0, abs=1e-12)
    assert reward == pytest.approx(1.0 - 0.1 - 0.0144)


def _yaw_terms(core, state, yaw_rates):
    """r_yaw of each step of an episode whose gyro reads omega_z = each of ``yaw_rates`` in turn."""
    core.reset(np.array([0.5, 0.0]))
    terms = []
    for wz in yaw_rates:
        reading = dataclasses.replace(state, angular_velocity=np.array([0.0, 0.0, wz]), _orientation=None)
        terms.append(core.finish_step(reading, reading, np.zeros(3))[3]["reward_terms"]["yaw"])
    return np.array(terms)


def test_yaw_rate_window_charges_a_steady_turn_and_not_the_gaits_rocking(make_env):
    paper, windowed = make_env(reset_noise_scale=0.0), make_env(reset_noise_scale=0.0, yaw_rate_window=0.5)
    paper.reset(seed=0)
    windowed.reset(seed=0)
    state = paper._read_state()
    steps = np.arange(60)
    rocking = 0.6 * np.sin(2 * np.pi * 2.0 * steps / C.CONTROL_FREQUENCY)  # a 2 Hz trot's yaw rocking
    turn = 0.2 + rocking  # the same rocking on a steady 0.2 rad/s turn
    # The paper's r_yaw charges each step's |omega_z|: the rocking costs, and the turn adds little to it.
    np.testing.assert_allclose(_yaw_terms(paper.core, state, rocking), -0.1 * np.abs(rocking))
    paper_turn_cost = np.mean(_yaw_terms(paper.core, state, rocking) - _yaw_terms(paper.core, state, turn))
    assert paper_turn_cost < 0.1 * 0.2 * 0.5
    # Over a 0.5 s window (20 steps, one 2 Hz cycle) the rocking averages out and the turn costs c_yaw * rate.
    window = windowed.core._yaw_rate.size
    assert window == 20
    rocking_terms = _yaw_terms(windowed.core, state, rocking)
    np.testing.assert_allclose(rocking_terms[window - 1:], 0.0, atol=1e-12)
    turn_terms = _yaw_terms(windowed.core, state, turn)
    np.testing.assert_allclose(turn_terms[window - 1:], -0.1 * 0.2, atol=1e-12)
    # Before the window fills, the mean of the episode's steps so far.
    for k in (0, 4, 11):
        assert turn_terms[k] == pytest.approx(-0.1 * abs(turn[:k + 1].mean()))
    # A new episode forgets the last one's turn.
    assert _yaw_terms(windowed.core, state, [0.0])[0] == 0.0
    with pytest.raises(ValueError, match="yaw_rate_window"):
        make_env(yaw_rate_window=-0.5)


def test_action_gain_reaches_the_box_at_one_over_the_gain_and_is_sending_the_gained_action_clipped(make_env):
    plain = make_env("HoneyBadger-MaxX-JTP-v0", action_filter="none")
    gained = make_env("HoneyBadger-MaxX-JTP-v0", action_filter="none", action_gain=1.25)
    phi = np.tile(C.JTP_ACTION_SCALE, 4)
    # the box +-phi is reached at |a| = 1 / 1.25 = 0.8, and below it the offset is 1.25 times as large
    np.testing.assert_allclose(gained.core.joint_targets(np.full(12, 0.8)), C.NOMINAL_JOINT_POS + phi)
    np.testing.assert_allclose(gained.core.joint_targets(np.full(12, -1.0)), C.NOMINAL_JOINT_POS - phi)
    np.testing.assert_allclose(gained.core.joint_targets(np.full(12, 0.4)), C.NOMINAL_JOINT_POS + 0.5 * phi)
    np.testing.assert_allclose(plain.core.joint_targets(np.full(12, 0.8)), C.NOMINAL_JOINT_POS + 0.8 * phi)
    # stepping a with the gain is stepping clip(1.25 a) without it: the same physics, observation (its previous
    # action is the gained one) and reward, step for step
    filtered = [make_env("HoneyBadger-MaxX-JTP-v0", **kw) for kw in ({}, {"action_gain": 1.25})]
    for env in filtered:
        env.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 12))
    prev = filtered[1].core.slices["prev_action"]
    for a in actions:
        obs_plain, r_plain, *_ = filtered[0].step(np.clip(1.25 * a, -1, 1))
        obs_gain, r_gain, *_ = filtered[1].step(a)
        np.testing.assert_array_equal(obs_gain, obs_plain)
        assert r_gain == r_plain
    np.testing.assert_allclose(obs_gain[prev], np.clip(1.25 * actions[-1], -1, 1))
    assert not np.allclose(obs_gain[prev], actions[-1])
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"action_gain must be a finite number in \(0, inf\)"):
            make_env(action_gain=bad)


def test_step_reward_is_the_clipped_sum_of_its_terms(make_env):
    for env_id in ("HoneyBadger-TrackX-JTP-v0", "HoneyBadger-MaxX-CPG-v0", "HoneyBadger-TrackXY-JTP-v0"):
        env = make_env(env_id, reward_scale=1.0)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        for _ in range(30):
            _, reward, terminated, _, info = env.step(rng.uniform(-1, 1, 12))
            assert set(info["reward_terms"]) == {"task", "yaw", "upright", "energy"}
            assert reward == pytest.approx(max(sum(info["reward_terms"].values()), 0.0))
            if terminated:
                break
    scaled = make_env()  # registered with the release's scale of 10
    scaled.reset(seed=0)
    _, reward, *_ = scaled.step(np.zeros(12))
    plain = make_env(reward_scale=1.0)
    plain.reset(seed=0)
    _, reward_plain, *_ = plain.step(np.zeros(12))
    assert reward == pytest.approx(10 * reward_plain)


def test_trackxy_command_from_reset_options_and_curriculum(make_env):
    env = make_env("HoneyBadger-TrackXY-JTP-v0")
    _, info = env.reset(seed=0, options={"command": (-0.4, 0.1)})
    np.testing.assert_allclose(info["command"], [-0.4, 0.1])
    _, _, _, _, step_info = env.step(np.zeros(12))
    np.testing.assert_allclose(step_info["command"], [-0.4, 0.1])
    commands = np.array([env.reset(seed=s)[1]["command"] for s in range(50)])
    assert np.all(np.abs(commands) <= 0.5) and commands.std() > 0.2
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"comand": (0.1, 0.1)})
    cur = make_env("HoneyBadger-TrackXY-CPG-v0", curriculum=True)
    angles = [np.arctan2(*cur.reset(seed=s)[1]["command"][::-1]) for s in range(30)]
    assert min(abs(a) for a in angles) >= 3 * np.pi / 4 - 1e-9  # the curriculum starts walking backward
    with pytest.raises(ValueError, match="curriculum"):
        make_env("HoneyBadger-TrackX-JTP-v0", curriculum=True)


def test_track_xy_reward_release_changes_only_the_task_term(make_env):
    """The same step under the paper's r_track-xy and the release's error term: the other terms are equal, and
    the task term is each function of the step's true body velocity."""
    steps = {}
    for name in ("paper", "release"):
        env = make_env("HoneyBadger-TrackXY-CPG-v0", track_xy_reward=name)
        env.reset(seed=4, options={"command": (0.3, -0.4)})
        for _ in range(20):
            *_, info = env.step(np.full(12, 0.3))
        steps[name] = info
    paper, release = steps["paper"], steps["release"]
    for term in ("yaw", "upright", "energy"):
        assert paper["reward_terms"][term] == pytest.approx(release["reward_terms"][term])
    vx, vy = paper["velocity"][:2]
    np.testing.assert_allclose(release["velocity"], paper["velocity"])
    assert release["reward_terms"]["task"] == pytest.approx(rewards.track_xy_error(vx, vy, np.array([0.3, -0.4])))
    assert paper["reward_terms"]["task"] == pytest.approx(rewards.track_xy_velocity(vx, vy, np.array([0.3, -0.4])))
    assert release["reward_terms"]["task"] != pytest.approx(paper["reward_terms"]["task"])
    with pytest.raises(ValueError, match="track_xy_reward"):
        make_env("HoneyBadger-TrackX-CPG-v0", track_xy_reward="release")


def test_step_info_reports_the_curriculum_open_bins(make_env):
    cur = make_env("HoneyBadger-TrackXY-JTP-v0", curriculum=True)
    _, info = cur.reset(seed=3)
    assert cur.step(np.zeros(12))[4]["curriculum_open_bins"] == (1, 1)
    curriculum = cur.unwrapped.core.task.curriculum
    half = curriculum.last[0]
    assert curriculum.update(0.5, 400)  # an episode at the full commanded speed opens that half's next bin
    expected = (2, 1) if half == "left" else (1, 2)
    assert cur.step(np.zeros(12))[4]["curriculum_open_bins"] == expected
    plain = make_env("HoneyBadger-TrackXY-JTP-v0", curriculum=False)  # registered with it on
    plain.reset(seed=0)
    assert "curriculum_open_bins" not in plain.step(np.zeros(12))[4]


def _episode_of_speeds(env, speeds_along, sideways=0.0):
    """Feed an episode of true velocities (along the command, plus a perpendicular part) through the core's
    curriculum bookkeeping, then start the next episode (which reports this one); return whether a bin opened."""
    core = env.unwrapped.core
    curriculum = core.task.curriculum
    env.reset(seed=1)
    command = core.command / np.linalg.norm(core.command)
    normal = np.array([-command[1], command[0]])
    before = dict(curriculum.open_bins)
    for v in speeds_along:
        core._track_speed_along(np.array([*(v * command + sideways * normal), 0.0]))
        core.episode_steps += 1
    core.start_episode(np.random.default_rng(0))
    return curriculum.open_bins != before


def test_the_curriculum_opens_a_bin_when_the_speed_reaches_95_percent_over_a_second(make_env):
    """"Once an episode reaches 95 % of the target velocity": the velocity along the command, averaged over a
    sliding 1 s window, must get to 0.475 m/s at some point; the start-up does not count against it, a spike
    shorter than the window does not count for it, and sideways speed does not count at all."""
    env = make_env("HoneyBadger-TrackXY-JTP-v0", wrapped=True, curriculum=True)
    ramp = [*np.linspace(0.0, 0.5, 200), *([0.5] * 60)]  # the whole episode's mean is 0.31 m/s
    assert np.mean(ramp) < 0.95 * 0.5
    assert _episode_of_speeds(env, ramp)
    spike = [0.2] * 100 + [1.0] * 10 + [0.2] * 100  # one step at 1.0 m/s, but 0.4 m/s at best over 1 s
    assert not _episode_of_speeds(env, spike)
    assert not _episode_of_speeds(env, [0.3] * 200, sideways=0.5)  # 0.58 m/s in all, 0.3 along the command
    assert not _episode_of_speeds(env, [0.5] * 39 + [0.0])  # shorter than the curriculum's 80 steps


# ------------------------------------------------------------------------------------------ episode ends
def _set_trunk(env, quat=None, angular_velocity=None, height=None):
    if quat is not None:
        env.data.qpos[3:7] = quat
    if angular_velocity is not None:
        env.data.qvel[3:6] = angular_velocity
    if height is not None:
        env.data.qpos[2] = height
    mujoco.mj_forward(env.model, env.data)


def test_falls_end_the_episode_and_name_their_cause(make_env):
    env = make_env(reset_noise_scale=0.0)
    env.reset(seed=0)
    tilt = np.deg2rad(40) / 2
    _set_trunk(env, quat=[np.cos(tilt), np.sin(tilt), 0, 0], height=0.5)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["fell"] and info["fall_cause"] == "tilt"
    env.reset(seed=0)
    _set_trunk(env, angular_velocity=[0.0, 0.0, 8.0])
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["fall_cause"] == "angular_speed"
    # limp drives: the robot collapses onto its trunk (angular speed and joint limits not counted here)
    env = make_env(reset_noise_scale=0.0, terminate_on_safety=False, fall_angular_speed=1e9)
    env.reset(seed=0)
    env.model.actuator_gainprm[:, 0] = 0.0
    env.model.actuator_biasprm[:, :3] = 0.0
    infos, ended = stand(env, 80)
    assert ended is not None and infos[-1]["fall_cause"] == "trunk_contact"
    assert env.data.qpos[2] < 0.1
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(12))


def test_joint_near_its_limit_is_a_safety_trigger(make_env):
    env = make_env(reset_noise_scale=0.0)
    env.reset(seed=0)
    env.data.qpos[7 + C.JOINT_NAMES.index("fl_j2")] = np.deg2rad(2.0)  # 2 deg from the knee's limit at 0
    env.data.qvel[:] = 0
    mujoco.mj_forward(env.model, env.data)
    state = env._read_state()
    assert env.core.safety_trigger(state) == "joint_limit:fl_j2"
    lenient = make_env(reset_noise_scale=0.0, terminate_on_safety=False)
    for e, should_end in ((env, True), (lenient, False)):
        e.reset(seed=0)
        # place the knee 1 deg from its limit and keep it there for the step with limp drives
        e.model.actuator_gainprm[:, 0] = 0.0
        e.model.actuator_biasprm[:, :3] = 0.0
        e.data.qpos[7 + C.JOINT_NAMES.index("fl_j2")] = np.deg2rad(1.0)
        mujoco.mj_forward(e.model, e.data)
        _, _, terminated, _, info = e.step(np.zeros(12))
        assert info["safety_trigger"] == "joint_limit:fl_j2"
        assert terminated is should_end and not info["fell"]


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("bad, message", [
    (np.full(12, np.nan), "NaN or infinite"),
    (np.array([0.0] * 11 + [np.inf]), "NaN or infinite.*rr_j2"),
    (np.zeros(11), r"shape \(12,\)"),
    (np.zeros((2, 12)), r"shape \(12,\)"),
])
def test_bad_actions_raise_and_leave_the_env_usable(bad, message, make_env):
    env = make_env(wrapped=True)
    env.reset(seed=0)
    env.step(np.zeros(12))
    inner = env.unwrapped
    before = (inner.data.qpos.copy(), inner.data.time, inner.core.action.copy())
    with pytest.raises(ValueError, match=message):
        env.step(bad)
    after = (inner.data.qpos, inner.data.time, inner.core.action)
    assert np.array_equal(before[0], after[0]) and before[1] == after[1] and np.array_equal(before[2], after[2])
    obs, reward, terminated, truncated, info = env.step(np.zeros(12))
    assert np.all(np.isfinite(obs)) and not terminated


def test_unknown_keyword_lists_the_valid_ones():
    with pytest.raises(TypeError, match="unknown keyword.*'kpp'.*valid keywords:.*kp, kd, torque_limit"):
        gym.make("HoneyBadger-TrackX-JTP-v0", kpp=30.0)
    with pytest.raises(ValueError, match="unknown control"):
        gym.make("HoneyBadger-TrackX-JTP-v0", control="mpc")
    with pytest.raises(ValueError, match="unknown action_filter"):
        gym.make("HoneyBadger-TrackX-JTP-v0", action_filter="median")


def test_physics_blow_up_ends_the_episode_and_reset_recovers(make_env):
    env = make_env(wrapped=True)
    env.reset(seed=0)
    inner = env.unwrapped
    inner.data.qvel[:] = 1e12  # MuJoCo's own checks catch this and reset mjData
    obs, reward, terminated, truncated, info = env.step(np.zeros(12))
    assert terminated and info["physics_error"] and reward == 0.0 and np.all(np.isfinite(obs))
    obs, info = env.reset(seed=1)
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert not terminated and not info["physics_error"] and inner.data.qpos[2] > 0.25


# ------------------------------------------------------------------------------------------ rendering
def test_rgb_array_rendering():  # conftest.py sets MUJOCO_GL=egl before MuJoCo is imported
    env = gym.make("HoneyBadger-TrackX-CPG-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    env.step(np.zeros(12))
    try:
        frame = env.render()
    except Exception as error:  # no GL context on this machine (no EGL / OSMesa library, no display)
        env.close()
        pytest.skip(f"no OpenGL context for offscreen rendering: {error}")
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a picture, not a blank
    for _ in range(5):  # the trot lifts two feet: the picture changes
        env.step(np.zeros(12))
    assert np.abs(env.render().astype(int) - frame).mean() > 0.1
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("HoneyBadger-TrackX-CPG-v0", render_mode="video")


def test_joint_targets_never_leave_the_joint_ranges(make_env):
    for env_id, kwargs in (("HoneyBadger-TrackX-JTP-v0", {"jtp_action_scale": (0.2, 0.4, 1.6)}),
                           ("HoneyBadger-TrackX-JTP-v0", {}), ("HoneyBadger-TrackX-CPG-v0", {})):
        env = make_env(env_id, **kwargs)
        env.reset(seed=0)
        for sign in (1.0, -1.0):
            targets = env.core.joint_targets(np.full(12, sign))
            assert np.all(targets >= C.JOINT_LOWER) and np.all(targets <= C.JOINT_UPPER)
    wide = make_env(jtp_action_scale=(0.2, 0.4, 1.6))  # nominal -1.4 + 1.6 would pass the fr knee's 0 limit
    wide.reset(seed=0)
    assert wide.core.joint_targets(np.ones(12))[2] == 0.0


def test_info_has_the_trunk_heading_and_world_position(make_env):
    env = make_env(reset_noise_scale=0.0)
    _, info = env.reset(seed=0)
    assert info["heading"] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(info["position"], [0.0, 0.0, C.SPAWN_TRUNK_HEIGHT])
    # turn the trunk by 30 deg about z and move it: heading and position follow the world pose
    yaw = np.deg2rad(30.0)
    env.data.qpos[:3] = (0.4, -0.2, C.SPAWN_TRUNK_HEIGHT)
    env.data.qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    mujoco.mj_forward(env.model, env.data)
    _, _, _, _, info = env.step(np.zeros(12))
    assert info["heading"] == pytest.approx(yaw, abs=0.02)
    np.testing.assert_allclose(info["position"][:2], [0.4, -0.2], atol=0.02)
    kept = info["position"].copy()
    env.step(np.zeros(12))
    env.data.qpos[:3] += 1.0
    np.testing.assert_array_equal(info["position"], kept)  # a copy, not a view that changes under the caller


def test_cpg_offset_box_is_the_tasks(make_env):
    np.testing.assert_allclose(make_env("HoneyBadger-TrackX-CPG-v0").core.controller.bound, C.CPG_OFFSET_BOUND)
    np.testing.assert_allclose(make_env("HoneyBadger-MaxX-CPG-v0").core.controller.bound, C.CPG_OFFSET_BOUND)
    np.testing.assert_allclose(make_env("HoneyBadger-TrackXY-CPG-v0").core.controller.bound, C.CPG_OFFSET_BOUND_OMNI)
    np.testing.assert_allclose(make_env("HoneyBadger-TrackXY-CPG-v0", cpg_offset_bound=(0.1, 0.1, 0.1))
                               .core.controller.bound, 0.1)
    for env_id in ("HoneyBadger-TrackX-CPG-v0", "HoneyBadger-TrackXY-CPG-v0"):  # joint space: the release's, any task
        joint = make_env(env_id, cpg_offset_space="joint").core.controller
        assert joint.offset_space == "joint"
        np.testing.assert_allclose(joint.bound, C.CPG_JOINT_OFFSET_BOUND)


def _falls_in_random_steps(make_env, steps: int = 2000, **kwargs) -> int:
    """Falls of TrackX-CPG (with ``kwargs``) under uniformly random actions, training's first steps."""
    env = make_env("HoneyBadger-TrackX-CPG-v0", wrapped=True, **kwargs)
    rng = np.random.default_rng(0)
    falls, episodes = 0, 0
    env.reset(seed=0)
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 12))
        if terminated or truncated:
            falls, episodes = falls + int(info["fell"]), episodes + 1
            env.reset(seed=episodes)
    return falls


def test_random_actions_in_the_forward_cpg_box_seldom_topple_the_trot(make_env):
    """Training starts with uniformly random actions: the forward box keeps the trot up, the earlier
    (0.15, 0.08, 0.06) m box toppled it in almost every episode."""
    assert _falls_in_random_steps(make_env, cpg_offset_bound=C.CPG_OFFSET_BOUND) <= 6  # observed 2-5 over three seeds
    assert _falls_in_random_steps(make_env, cpg_offset_bound=(0.15, 0.08, 0.06)) >= 20  # observed 26-35


def test_random_joint_offsets_without_the_filter_keep_the_trot_up(make_env):
    """The released experiments' CPG (joint offsets after the IK, no filter) under training's random actions:
    it does not fall, where the forward Cartesian box without the filter falls often. A uniform
    joint offset turns the footprint instead of shifting it (tests/test_control.py)."""
    assert _falls_in_random_steps(make_env, action_filter="none", cpg_offset_space="joint") <= 1  # observed 0
    assert _falls_in_random_steps(make_env, action_filter="none") >= 10  # observed 16 (the filter brings it to 5)


#: Left <-> right: FR <-> FL and RL <-> RR, in the canonical joint order.
MIRROR_JOINTS = np.array([3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8])


@pytest.mark.parametrize("control", ["jtp", "cpg"])
def test_the_sim_is_mirror_symmetric_so_a_turn_comes_from_the_policy(control, make_env):
    """Mirror the actions left <-> right and the robot turns the other way by exactly as much.

    JTP: the MAB joint convention mirrors a left joint as minus the right one (the home pose
    (0.05, 0.7, -1.4) vs (-0.05, -0.7, 1.4)), so the mirrored action is -a with the legs swapped. CPG:
    the feet swap and y offsets flip sign; the mirror of pair A (FR + RL) is pair B (FL + RR), so the
    mirrored trot starts half a cycle later. From the symmetric home pose (no reset noise, one fixed
    delay) any asymmetry of the model, the IK, the filter or the action mapping would show as a
    yaw rate that does not flip sign exactly.
    """
    env_id = f"HoneyBadger-TrackX-{control.upper()}-v0"
    if control == "jtp":
        mirror = lambda a: -a[MIRROR_JOINTS]  # noqa: E731
    else:
        mirror = lambda a: (a * np.tile([1.0, -1.0, 1.0], 4))[MIRROR_JOINTS]  # noqa: E731
    rng = np.random.default_rng(3)
    actions = np.clip(np.cumsum(rng.normal(0.0, 0.05, (120, 12)), axis=0), -0.5, 0.5)  # smooth, asymmetric

    def rollout(mirrored):
        env = make_env(env_id, reset_noise_scale=0.0)
        env.reset(seed=0, options={"action_delay_substeps": 2})
        if mirrored and control == "cpg":
            env.core.controller.cpg.reset(0.5)
        out = []
        for a in actions:
            _, _, terminated, _, info = env.step(mirror(a) if mirrored else a)
            assert not terminated
            terms = info["reward_terms"]
            out.append((env.data.qvel[5], info["heading"], *info["position"][:2], terms["yaw"], terms["task"]))
        return np.array(out)

    plain, mirrored = rollout(False), rollout(True)
    assert np.abs(plain[:, 0]).max() > 0.3  # the actions do turn the robot
    np.testing.assert_allclose(mirrored[:, 0], -plain[:, 0], atol=1e-6)  # yaw rate
    np.testing.assert_allclose(mirrored[:, 1], -plain[:, 1], atol=1e-6)  # heading
    np.testing.assert_allclose(mirrored[:, 2], plain[:, 2], atol=1e-7)  # forward position
    np.testing.assert_allclose(mirrored[:, 3], -plain[:, 3], atol=1e-7)  # sideways position
    np.testing.assert_allclose(mirrored[:, 4:], plain[:, 4:], atol=1e-7)  # the reward pays both the same


@pytest.mark.parametrize("env_id, kwargs, command", [
    ("HoneyBadger-TrackX-JTP-v0", {}, None),
    ("HoneyBadger-TrackX-CPG-v0", {}, None),
    ("HoneyBadger-TrackX-CPG-v0", {"cpg_offset_space": "joint", "action_filter": "none"}, None),
    ("HoneyBadger-MaxX-CPG-v0", {"cpg_phase_observation": "sin_cos"}, None),
    ("HoneyBadger-TrackXY-JTP-v0", {}, (0.3, 0.2)),
    ("HoneyBadger-TrackXY-CPG-v0", {}, (-0.2, 0.4)),
])
def test_mirror_maps_map_each_transition_to_its_mirror_image(env_id, kwargs, command, make_env):
    """``env.mirror_maps``: the mirrored actions from the mirrored start give, step for step, the mirror image
    of every observation and the same reward: what mirrored replay relies on."""
    rng = np.random.default_rng(5)
    actions = np.clip(np.cumsum(rng.normal(0.0, 0.05, (80, 12)), axis=0), -0.5, 0.5)
    maps = make_env(env_id, **kwargs).mirror_maps
    by_hand = (lambda a: -a[MIRROR_JOINTS]) if "JTP" in env_id or kwargs.get("cpg_offset_space") == "joint" \
        else (lambda a: (a * np.tile([1.0, -1.0, 1.0], 4))[MIRROR_JOINTS])
    np.testing.assert_array_equal(maps.action(actions), np.array([by_hand(a) for a in actions]))

    def rollout(mirrored):
        env = make_env(env_id, reset_noise_scale=0.0, **kwargs)
        options = {"action_delay_substeps": 2}
        if command is not None:
            options["command"] = (command[0], -command[1]) if mirrored else command
        obs, _ = env.reset(seed=0, options=options)
        if mirrored and "CPG" in env_id:
            env.core.controller.cpg.reset(0.5)
            obs = env.core.observe(env._read_state())  # the phase block at the new phase
        out_obs, out_reward = [obs], []
        for a in actions:
            obs, reward, terminated, _, _ = env.step(maps.action(a) if mirrored else a)
            assert not terminated
            out_obs.append(obs)
            out_reward.append(reward)
        return np.array(out_obs), np.array(out_reward)

    (plain_obs, plain_reward), (mirror_obs, mirror_reward) = rollout(False), rollout(True)
    gyro = observation_slices("cpg" if "CPG" in env_id else "jtp")["angular_velocity"]
    assert np.abs(plain_obs[:, gyro]).max() > 0.05  # the robot does turn (scaled by 0.25: 0.2 rad/s)
    np.testing.assert_allclose(mirror_obs, maps.observation(plain_obs), atol=1e-6)
    np.testing.assert_allclose(mirror_reward, plain_reward, atol=1e-7)
    assert np.abs(plain_obs - maps.observation(plain_obs)).max() > 0.1  # the mirror is not the identity here
    np.testing.assert_array_equal(maps.observation(maps.observation(plain_obs)), plain_obs)  # an involution


@pytest.mark.parametrize("kwargs, message", [(dict(control="wheels"), "control 'wheels'"),
                                             (dict(control="cpg", cpg_offset_space="hip"), "cpg_offset_space 'hip'"),
                                             (dict(control="cpg", cpg_phase_observation="clock"), "'clock'")])
def test_mirror_maps_name_a_setting_they_do_not_know(kwargs, message):
    from honeybadger_gym.locomotion import mirror_maps

    with pytest.raises(ValueError, match=message):
        mirror_maps(**kwargs)
