"""What a misbehaving robot, or a user's typo, does to the real env, an on-robot session and the command line.

Each fault is sent by :class:`faulty_robot.FaultyRobot` through the transports' own decoders: NaN readings, zero and
wrongly scaled quaternions, malformed JointStates, slow streams. The tests read behaviour: what the env returns, what
it sends the robot, what enters the replay buffer, what a checkpoint holds, what a resume picks.
"""

from __future__ import annotations

import json
import math
import time

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from faulty_robot import FaultyRobot
from test_real_env import make_env as make_fake_env

import honeybadger_gym  # noqa: F401
from honeybadger_gym import constants as C
from honeybadger_gym.real.env import HoneyBadgerRealEnv
from honeybadger_gym.real.readings import unit_quaternion
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession
from sb3_crossq_loco.onrobot.checkpoint import CheckpointError

pytestmark = pytest.mark.realtime  # wall-clock loops: a failure says how loaded the machine was


def make_env(robot: FaultyRobot | None = None, **kwargs: object) -> tuple[HoneyBadgerRealEnv, FaultyRobot, list]:
    return make_fake_env(robot or FaultyRobot(), **kwargs)


def roll_quaternion(degrees: float) -> np.ndarray:
    half = math.radians(degrees) / 2
    return np.array([math.cos(half), math.sin(half), 0.0, 0.0])


def run_until_done(env: HoneyBadgerRealEnv, steps: int = 40) -> tuple[list, dict]:
    """Step with zero actions until the episode ends; return the observations and the last info."""
    observations, info = [], {}
    for _ in range(steps):
        obs, reward, terminated, _, info = env.step(np.zeros(12))
        observations.append((obs, reward))
        if terminated:
            break
    return observations, info


# ------------------------------------------------------------------------------------------------ the env
def test_nan_joints_end_the_episode_with_no_nan_leaving_the_env_and_damping_never_carries_nan():
    env, robot, calls = make_env()
    env.reset(seed=0)
    env.step(np.zeros(12))
    robot.joints_nan(0.3)
    observations, info = run_until_done(env)
    obs, reward = observations[-1]
    assert info["safety_trigger"] == "nan" and info["observation_valid"] is False
    assert np.all(obs == 0.0) and reward == 0.0  # nothing non-finite leaves the env
    assert all(np.isfinite(o).all() and math.isfinite(r) for o, r in observations)
    time.sleep(0.1)  # the robot still sends NaN: damping repeats (keep_damping) with the last finite angles
    with env.keep_damping(rate=50.0):
        time.sleep(0.1)
    damping = robot.damping_commands()
    assert len(damping) >= 3
    for command in damping:
        assert np.isfinite(command["position"]).all()
    np.testing.assert_allclose(damping[-1]["position"], C.NOMINAL_JOINT_POS, atol=1e-9)  # where it last stood
    time.sleep(0.3)  # the fault is over: the next reset stands the robot up again, and the env walks on
    env.reset()
    assert calls == ["start", "safety:nan"]
    observations, info = run_until_done(env, 10)
    assert info.get("safety_trigger") is None and all(np.isfinite(o).all() for o, _ in observations)
    env.close()
    robot.close()


def test_a_zero_quaternion_is_refused_and_the_env_recovers_once_the_imu_is_sound_again():
    """An all-zero quaternion used to make the velocity estimate NaN for good, and every reset fail after."""
    env, robot, calls = make_env()
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(12))
    robot.zero_quaternion(0.2)
    observations, info = run_until_done(env)
    assert info["safety_trigger"] == "quaternion_norm" and info["observation_valid"] is False
    assert np.isfinite(env.estimator.v).all()
    assert robot.last_is_damping()
    time.sleep(0.25)
    obs, _ = env.reset()  # succeeds: the estimate was never poisoned
    assert calls == ["start", "safety:quaternion_norm"]
    assert np.isfinite(obs).all()
    observations, info = run_until_done(env, 10)
    assert info.get("safety_trigger") is None and np.isfinite(info["velocity"]).all()
    env.close()
    robot.close()


def test_a_quaternion_of_the_wrong_norm_is_refused_not_read_as_a_smaller_tilt():
    """A robot rolled 45 deg whose AHRS sends norm 0.5 read as 10.8 deg before: no tilt trigger, commands went on."""
    q = roll_quaternion(45.0)
    assert unit_quaternion(0.5 * q) is None and unit_quaternion(2.0 * q) is None
    np.testing.assert_allclose(unit_quaternion(1.005 * q), q)  # within the tolerance: renormalised
    env, robot, _ = make_env()
    env.reset(seed=0)
    robot.quat = q
    robot.scale_quaternion(0.5, 5.0)
    sent_before = len(robot.commands)
    _, info = run_until_done(env, 5)
    assert info["safety_trigger"] == "quaternion_norm"
    assert len(robot.commands) - sent_before <= 2  # the step that saw it, then damping
    assert robot.last_is_damping()
    env.close()
    robot.close()


def test_a_slightly_long_quaternion_is_renormalised_and_the_tilt_read_right():
    env, robot, _ = make_env(safety_tilt=math.radians(30.0))
    env.reset(seed=0)
    robot.quat = roll_quaternion(35.0)  # beyond the 30 deg safety tilt
    robot.scale_quaternion(1.005, 5.0)
    _, info = run_until_done(env, 5)
    assert info["safety_trigger"] == "tilt"
    env.close()
    robot.close()


@pytest.mark.parametrize(("kind", "message"), [("duplicate_name", r"lists joint\(s\) \['fl_j1'\] more than once"),
                                               ("missing_joint", r"lacks joint\(s\) \['fr_j0'\]"),
                                               ("short_position", "11 position values for 12 joint names")])
def test_a_malformed_joint_state_damps_then_raises_and_the_next_reset_works(kind, message):
    env, robot, calls = make_env()
    env.reset(seed=0)
    env.step(np.zeros(12))
    robot.send_bad_joint_states(kind)
    with pytest.raises(RuntimeError, match=message):
        run_until_done(env)
    assert robot.last_is_damping()  # the robot is not left on a position target
    assert robot.joints.latest() is not None and np.isfinite(robot.joints.latest().position).all()
    env.reset()  # the robot sends good messages again: the env is usable again
    assert calls == ["start", "safety:transport_error"]
    _, info = run_until_done(env, 5)
    assert info.get("safety_trigger") is None
    env.close()
    robot.close()


def test_a_stream_slower_than_the_minimum_is_a_safety_trigger_with_a_warning():
    """At 20 Hz half of the 40 Hz steps reused the previous reading, unflagged."""
    env, robot, _ = make_env()
    env.reset(seed=0)
    _, info = run_until_done(env, 25)
    assert info["sensor_rate"]["joint_states"] == pytest.approx(C.SENSOR_RATE, rel=0.2)
    robot.rate = 20.0
    with pytest.warns(RuntimeWarning, match=r"/joint_states arrives at \d+ Hz, below min_sensor_rate 100 Hz"):
        _, info = run_until_done(env, 60)
    assert info["safety_trigger"] == "sensor_rate:joint_states" and info["observation_valid"] is False
    assert robot.last_is_damping()
    with pytest.raises(RuntimeError, match="did not stand up in 3 attempts.*sensor_rate"):
        env.reset()  # a robot that publishes too slowly does not get stood up
    assert robot.last_is_damping()
    env.close()
    robot.close()
    # the check is the env's keyword (0: off), documented and checked
    with pytest.raises(ValueError, match=r"min_sensor_rate must be a finite number in \[0, 200\] Hz"):
        HoneyBadgerRealEnv(transport=FaultyRobot(), min_sensor_rate=-1.0)


@pytest.mark.parametrize(("keyword", "value", "message"), [
    ("kp", -1.0, r"kp must be a finite number in \(0, 200\] N m/rad, got -1.0"),
    ("kd", float("nan"), r"kd must be a finite number in \[0, 20\] N m s/rad, got nan"),
    ("damping_kd", -3.0, r"damping_kd must be a finite number in \[0.1, 20\]"),
    ("damping_kd", float("nan"), r"damping_kd must be a finite number"),
    ("stale_timeout", float("nan"), r"stale_timeout must be a finite number in \[0.001, 1\] s"),
    ("safety_torque", float("inf"), r"safety_torque must be a finite number"),
    ("reward_scale", "x", r"reward_scale must be a number in \(0, inf\), got 'x' \(str\)"),
    ("cpg_offset_bound", -0.1, r"cpg_offset_bound must be 3 numbers, got -0.1"),
])
def test_unsafe_keywords_of_the_real_env_are_refused_before_anything_is_sent(keyword, value, message):
    robot = FaultyRobot()
    for control in ("jtp", "cpg"):  # a CPG keyword is checked on JTP too: it is never silently carried
        with pytest.raises(ValueError, match=message):
            HoneyBadgerRealEnv(control=control, transport=robot, operator=lambda env, reason: None, **{keyword: value})
    assert robot.commands == []
    robot.close()


@pytest.mark.parametrize(("keyword", "value", "message"), [
    ("kd", float("nan"), r"kd must be a finite number in \[0, 20\]"),
    ("kp", -1.0, r"kp must be a finite number in \[0, 200\]"),
    ("torque_limit", 100.0, r"torque_limit must be a finite number in \(0, 18\] N m, got 100.0"),
    ("reward_scale", -1.0, r"reward_scale must be a finite number in \(0, inf\), got -1.0"),
    ("cpg_offset_bound", -0.1, r"cpg_offset_bound must be 3 numbers"),
    ("energy_coefficient", float("nan"), r"energy_coefficient must be a finite number"),
])
def test_unsafe_keywords_of_the_sim_env_are_refused(keyword, value, message):
    for env_id in ("HoneyBadger-TrackX-JTP-v0", "HoneyBadger-TrackX-CPG-v0"):
        with pytest.raises(ValueError, match=message):
            gym.make(env_id, **{keyword: value})


# ------------------------------------------------------------------------------------------------ the learner
def test_crossq_refuses_a_non_finite_update_and_keeps_its_last_good_weights():
    """A NaN row in the replay buffer (what a robot's NaN reading used to put there) poisons a batch: the update is
    refused (counted), the weights and the running statistics stay as they were, and the next clean batch learns."""
    env = gym.make("Pendulum-v1")
    model = CrossQ("MlpPolicy", env, learning_starts=0, batch_size=16, policy_delay=1, seed=0,
                   policy_kwargs={"net_arch": [32, 32]})
    model.learn(64)
    model._guard.snapshot()  # (taken every 64 updates: here now, so that "as they were" is exact)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    ent_before = model.log_ent_coef.detach().clone()
    buffer = model.replay_buffer
    bad = np.full((1, 3), np.nan, np.float32)
    for _ in range(4 * buffer.size()):  # four NaN rows for each good one: every batch of 16 holds some
        buffer.add(bad, bad, np.zeros((1, 1), np.float32), np.zeros(1), np.zeros(1), [{}])
    model.train(gradient_steps=3, batch_size=16)
    assert model.skipped_updates == 6  # 3 critic steps and 3 actor (with temperature) steps
    assert model.non_finite_parameters() == []
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, before[name]) or not value.is_floating_point(), name
    assert th.equal(model.log_ent_coef.detach(), ent_before)
    # a clean buffer learns again
    model.replay_buffer.reset()
    model.learn(64, reset_num_timesteps=False)
    assert model.skipped_updates == 6 and model.non_finite_parameters() == []
    assert any(not th.equal(v, before[k]) for k, v in model.policy.state_dict().items() if v.is_floating_point())
    model.logger.record("x", 0)
    model._record_train_stats()
    assert model.logger.name_to_value["train/skipped_updates"] == 6


# ------------------------------------------------------------------------------------------------ sessions
SMALL = {"learning_starts": 40, "batch_size": 32, "policy_kwargs": {"net_arch": [64, 64]}}


def _session_with_fault(tmp_path, fault, name, total_steps=200, at_step=100):
    robot = FaultyRobot()

    class Inject(gym.Wrapper):
        steps = 0

        def step(self, action):
            Inject.steps += 1
            if Inject.steps == at_step:
                fault(robot)
            return super().step(action)

    env = Inject(gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport=robot, stand_up_duration=0.1,
                          settle_duration=0.0, operator=lambda env, reason: None))
    session = OnRobotSession("HoneyBadger-Real-TrackX-CPG-v0", env=env, log_dir=tmp_path / name,
                             total_steps=total_steps, hyperparams=SMALL, checkpoint_every=50, console="none",
                             log_formats=("csv",), seed=0)
    return session, session.run(), robot


def _assert_nothing_poisoned(session, summary):
    storage = session.model.replay_buffer._storage[: summary["transitions"]]
    assert np.isfinite(storage).all()
    assert session.model.non_finite_parameters() == []
    checkpoint = CheckpointManager(session.log_dir / "checkpoints").latest()
    assert checkpoint.step == summary["steps"] and checkpoint.transitions == summary["transitions"]
    assert np.isfinite(np.concatenate([rows for _, rows in checkpoint.buffer_rows()])).all()
    loaded = CrossQ.load(checkpoint.model_path, device="cpu")
    assert loaded.non_finite_parameters() == []


@pytest.mark.parametrize("fault", ["joints_nan", "zero_quaternion"])
def test_a_fault_mid_session_is_not_learned_from_and_the_session_goes_on_and_resumes(tmp_path, fault):
    """The robot sends NaN joint angles (or a zero quaternion) for 0.1 s at step 100: the transition is rejected,
    the episode ends on the safety trigger, the session goes on after the next reset, and a resume continues."""
    session, summary, robot = _session_with_fault(tmp_path, lambda r: getattr(r, fault)(0.1), fault)
    assert summary["stopped"] == "completed" and summary["steps"] == 200
    # the one step that read the fault is not stored; it ended its episode, and the session went on after a reset
    assert summary["rejected_transitions"] == 1 and summary["transitions"] == 199
    assert summary["safety_triggers"] == 1 and summary["episodes"] == 1 and summary["interventions"] == 2
    assert summary["skipped_updates"] == 0
    _assert_nothing_poisoned(session, summary)
    log = (tmp_path / fault / "progress.csv").read_text().splitlines()
    header = log[0].split(",")
    assert "onrobot/rejected_transitions" in header
    returns = [float(line.split(",")[header.index("rollout/ep_rew_mean")]) for line in log[1:]
               if line.split(",")[header.index("rollout/ep_rew_mean")]]
    assert returns and all(math.isfinite(r) for r in returns)  # a rejected step's reward is not in the returns
    robot.close()

    robot = FaultyRobot()
    env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport=robot, stand_up_duration=0.1, settle_duration=0.0,
                   operator=lambda env, reason: None)
    resumed = OnRobotSession.resume(tmp_path / fault, env=env, total_steps=260, console="none", log_formats=("csv",))
    assert resumed.counters["transitions"] == summary["transitions"]
    more = resumed.run()
    assert more["steps"] == 260 and more["transitions"] == summary["transitions"] + 60
    _assert_nothing_poisoned(resumed, more)
    robot.close()


def test_a_checkpoint_is_never_written_from_non_finite_weights_and_a_resume_passes_over_one(tmp_path, capsys):
    session, summary, robot = _session_with_fault(tmp_path, lambda r: None, "poison", total_steps=100)
    robot.close()
    with th.no_grad():
        session.model.actor.flat_params[0] = float("nan")
    with pytest.raises(CheckpointError, match="refusing to checkpoint step 100: the model's weights hold non-finite"):
        session.save_model(tmp_path / "x.zip", 100)
    assert not (tmp_path / "x.zip").exists()
    # a poisoned checkpoint on disk (as an older version could write one) is passed over on resume
    manager = CheckpointManager(tmp_path / "poison" / "checkpoints")
    good = manager.latest()
    manager.adopt(good)
    buffer = session.model.replay_buffer
    state = {**good.state, "counters": {**good.state["counters"], "steps": 150, "transitions": 150}}
    rows = np.zeros((50, buffer._storage.shape[-1]), np.float32)
    manager.write(150, rows, buffer.buffer_size, {k: state[k] for k in ("env_id", "counters", "elapsed", "segment")},
                  lambda path: session.model.save(path) or {"n_updates": 999}, transitions=150)
    assert manager.complete()[-1].name.startswith("step_000000150")
    robot = FaultyRobot()
    env = gym.make("HoneyBadger-Real-TrackX-CPG-v0", transport=robot, stand_up_duration=0.1, settle_duration=0.0,
                   operator=lambda env, reason: None)
    resumed = OnRobotSession.resume(tmp_path / "poison", env=env, total_steps=120, console="none",
                                    log_formats=("csv",))
    err = capsys.readouterr().err
    assert "resuming from step 100, not from the newer checkpoint(s) step_000000150" in err
    assert "weights hold non-finite values" in err and "50 steps lost" in err
    assert resumed.counters["steps"] == 100
    more = resumed.run()
    assert more["resumed_from"]["steps_lost"] == 50 and more["resumed_from"]["passed_over"][0]["step"] == 150
    robot.close()


# ------------------------------------------------------------------------------------------------ the command line
def _tree(root):
    return {str(p.relative_to(root)): (p.stat().st_size, p.read_bytes() if p.is_file() else None)
            for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize(("argv", "message"), [
    (["--steps", "-5"], "--steps: must be at least 1, got -5"),
    (["--steps", "ten"], "--steps: 'ten' is not a whole number"),
    (["--utd", "nan"], "--utd: must be a finite number above 0"),
    (["--domain-id", "300"], "--domain-id: must be in 0..232"),
    (["-params", "batch_size:abc"], r"-params batch_size: 'abc' is not a Python literal: the bare name 'abc'"),
    (["--env-kwargs", "reward_scale:1+"], r"--env-kwargs reward_scale: '1\+' is not a Python value"),
])
def test_bad_options_are_usage_errors_before_anything_is_made(tmp_path, monkeypatch, capsys, argv, message):
    from sb3_crossq_loco.onrobot.cli import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--env", "HoneyBadger-TrackX-CPG-v0", *argv])
    assert exit_info.value.code == 2
    import re

    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["-params", "batch_sise:64"], r"unknown CrossQ hyperparameter\(s\) 'batch_sise' \(did you mean 'batch_size'\?\)"),
    (["--env-kwargs", "reward_scael:10"], r"unknown HoneyBadger-TrackX-CPG-v0 keyword\(s\) 'reward_scael' "
                                           r"\(did you mean 'reward_scale'\?\)"),
    (["--env-kwargs", "reward_scale:'x'"], r"reward_scale must be a number in \(0, inf\), got 'x' \(str\)"),
    (["--env-kwargs", "cpg_offset_bound:-0.1"], "cpg_offset_bound must be 3 numbers"),
])
def test_bad_hyperparameters_and_env_keywords_are_named_before_a_file_is_written(tmp_path, monkeypatch, argv,
                                                                                   message):
    from sb3_crossq_loco.onrobot.cli import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match=message):
        main(["train", "--env", "HoneyBadger-TrackX-CPG-v0", *argv])
    assert not (tmp_path / "logs").exists()


def test_bad_env_keywords_of_the_real_env_fail_before_the_robot_moves(tmp_path):
    robot = FaultyRobot()
    with pytest.raises(ValueError, match=r"reward_scale must be a number"):
        OnRobotSession("HoneyBadger-Real-TrackX-CPG-v0", log_dir=tmp_path / "run", total_steps=10, console="none",
                       env_kwargs={"transport": robot, "reward_scale": "x", "operator": lambda env, reason: None})
    assert robot.commands == [] and not (tmp_path / "run").exists()
    robot.close()


def test_a_yaml_error_names_the_file_and_the_line(tmp_path):
    from sb3_crossq_loco.onrobot.cli import main

    config = tmp_path / "broken.yml"
    config.write_text("HoneyBadger-TrackX-CPG-v0:\n  n_timesteps: 100\n  batch_size: [32\n  gamma: 0.9\n")
    message = rf"config file {config}: YAML error at line 4, column 8: expected ',' or '\]', but got ':'"
    with pytest.raises(SystemExit, match=message):
        main(["train", "--env", "HoneyBadger-TrackX-CPG-v0", "-conf", str(config)])


def test_a_refused_resume_changes_nothing_on_disk(tmp_path, capsys):
    from sb3_crossq_loco.onrobot.cli import main

    session, summary, robot = _session_with_fault(tmp_path, lambda r: None, "run", total_steps=60)
    robot.close()
    before = _tree(tmp_path / "run")
    with pytest.raises(SystemExit, match="is a session of HoneyBadger-Real-TrackX-CPG-v0, not of "
                                         "HoneyBadger-Real-TrackX-JTP-v0"):
        main(["train", "--resume", str(tmp_path / "run"), "--env", "HoneyBadger-Real-TrackX-JTP-v0"])
    with pytest.raises(SystemExit, match="total_steps 60 is not beyond the checkpoint's 60 steps"):
        main(["train", "--resume", str(tmp_path / "run"), "--steps", "60"])
    assert _tree(tmp_path / "run") == before
    saved = json.loads((tmp_path / "run" / "session.json").read_text())
    assert saved["env_id"] == "HoneyBadger-Real-TrackX-CPG-v0"


def test_a_reading_that_goes_bad_right_after_the_stand_up_is_a_failed_attempt_not_a_nan_observation():
    env, robot, calls = make_env()
    stand_up, attempts = env._stand_up, []

    def stand_up_then_fault():
        reason = stand_up()
        attempts.append(reason)
        if len(attempts) == 1:
            robot.gyro = np.full(3, np.nan)  # the IMU fails just as the episode would start
            time.sleep(0.02)
        return reason

    def operator(env_, reason):
        calls.append(reason)
        robot.gyro = np.zeros(3)

    env._stand_up, env.operator = stand_up_then_fault, operator
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all() and info["stand_up_attempts"] == 2
    assert calls == ["start", "safety:nan"]
    env.close()
    robot.close()


def test_empty_efforts_are_a_robot_without_torque_sensing_not_a_fault():
    from types import SimpleNamespace

    from honeybadger_gym.real.readings import JointStateDecoder

    stamp = SimpleNamespace(sec=1, nanosec=0)
    msg = SimpleNamespace(header=SimpleNamespace(stamp=stamp), name=list(C.JOINT_NAMES),
                          position=list(C.NOMINAL_JOINT_POS), velocity=[0.0] * 12, effort=[])
    reading = JointStateDecoder()(msg, 0.0)
    assert not reading.has_effort and np.array_equal(reading.effort, np.zeros(12))
    msg.effort = [1.0] * 5
    with pytest.raises(ValueError, match="5 effort values for 12 joint names"):
        JointStateDecoder()(msg, 0.0)


def test_a_loaded_model_keeps_its_own_running_statistics_when_an_update_is_refused(tmp_path):
    model = CrossQ("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=0, batch_size=16,
                   policy_kwargs={"net_arch": [16]}, seed=0)
    model.learn(80)
    model.save(tmp_path / "m.zip")
    loaded = CrossQ.load(tmp_path / "m.zip")
    trained = {k: v.clone() for k, v in loaded.policy.state_dict().items() if "ra_" in k}
    assert any(v.abs().sum() > 0 for k, v in trained.items() if "ra_mean" in k)
    for name in ("actor", "critic"):
        loaded._guard.restore(name)  # what a refused update does
    for key, value in loaded.policy.state_dict().items():
        if key in trained:
            assert th.equal(value, trained[key]), key  # the loaded statistics, not the initial zeros and ones


def test_numpy_arrays_are_accepted_where_numbers_are_expected():
    env = gym.make("HoneyBadger-TrackX-JTP-v0", jtp_action_scale=np.array([0.2, 0.4, 0.4]),
                   action_delay_range=np.array([0.0, 0.01]))
    assert env.unwrapped.core.controller.scale.shape == (12,)
    env.close()
