"""LocomotionMetricsCallback: the logged figures equal hand computations on a fake env with known infos.
TargetEntropySchedule: the target each update uses, for CrossQ, sb3-contrib's CrossQ and SAC."""

import csv

import gymnasium as gym
import numpy as np
import pytest
import sb3_contrib
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.callbacks import LocomotionMetricsCallback, TargetEntropySchedule


class FakeLocomotionEnv(gym.Env):
    """Episodes of 5 steps; step t (1-based) of an episode reports velocity (0.1 t, 0.2, 0), command (0.5, 0),
    action rate t, a safety trigger at t = 2 and a fall at t = 5 (ending the episode)."""

    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, with_command: bool = True) -> None:
        self.t = 0
        self.with_command = with_command

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        info = {
            "velocity": np.array([0.1 * self.t, 0.2, 0.0]),
            "action_rate": float(self.t),
            "safety_trigger": "fr_j2" if self.t == 2 else None,
            "fell": self.t == 5,
        }
        if self.with_command:
            info["command"] = np.array([0.5, 0.0])
        return np.zeros(2, np.float32), 0.0, self.t == 5, False, info


def _expected_means(steps: int) -> dict[str, float]:
    t = (np.arange(steps) % 5 + 1).astype(float)
    vx = 0.1 * t
    return {
        "locomotion/forward_velocity": vx.mean(),
        "locomotion/tracking_error": np.hypot(vx - 0.5, 0.2).mean(),
        "locomotion/action_rate": t.mean(),
    }


def _read_csv(path: str) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_logged_values_match_known_infos(tmp_path) -> None:
    # PPO dumps its logs after every rollout of n_steps: each row covers exactly one rollout of 10 steps (2 episodes)
    env = make_vec_env(FakeLocomotionEnv, n_envs=1)
    model = PPO("MlpPolicy", env, n_steps=10, batch_size=10, n_epochs=1, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = LocomotionMetricsCallback()
    model.learn(30, callback=callback)
    rows = _read_csv(str(tmp_path / "progress.csv"))
    assert len(rows) == 3
    expected = _expected_means(10)
    for i, row in enumerate(rows, start=1):
        for key, value in expected.items():
            assert float(row[key]) == pytest.approx(value, rel=1e-6), key
        assert int(float(row["locomotion/falls"])) == 2 * i  # cumulative: one fall per 5-step episode
        assert int(float(row["locomotion/safety_triggers"])) == 2 * i
        assert int(float(row["locomotion/episodes"])) == 2 * i
    assert (callback.falls, callback.safety_triggers, callback.episodes) == (6, 6, 6)


def test_counts_over_several_envs_and_an_off_policy_window(tmp_path) -> None:
    from stable_baselines3 import SAC

    env = make_vec_env(FakeLocomotionEnv, n_envs=2)
    # off-policy: SAC dumps every log_interval=1 episode(s); with 2 envs in lock-step both end at steps 5, 10, ...
    model = SAC("MlpPolicy", env, learning_starts=1000, seed=0, policy_kwargs=dict(net_arch=[8]))
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = LocomotionMetricsCallback()
    model.learn(20, callback=callback, log_interval=1)
    assert (callback.falls, callback.safety_triggers, callback.episodes) == (4, 4, 4)
    # two envs finishing at the same step make SB3 dump twice; the second row is empty
    rows = [r for r in _read_csv(str(tmp_path / "progress.csv")) if r["locomotion/falls"]]
    assert len(rows) == 2  # 10 steps per env: two episode ends
    last = rows[-1]
    assert int(float(last["locomotion/falls"])) == 4
    # the steps since the previous dump are one whole 5-step episode per env
    assert float(last["locomotion/action_rate"]) == pytest.approx(3.0)
    assert float(last["locomotion/forward_velocity"]) == pytest.approx(0.3)


def test_no_tracking_error_without_a_target(tmp_path) -> None:
    model = PPO("MlpPolicy", make_vec_env(FakeLocomotionEnv, n_envs=1), n_steps=10, batch_size=10, n_epochs=1)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(10, callback=LocomotionMetricsCallback(track_velocity=False))
    row = _read_csv(str(tmp_path / "progress.csv"))[0]
    assert "locomotion/tracking_error" not in row
    assert float(row["locomotion/action_rate"]) == pytest.approx(3.0)


class CurriculumEnv(FakeLocomotionEnv):
    """FakeLocomotionEnv whose curriculum opens one more left bin every 5 steps."""

    def __init__(self) -> None:
        super().__init__()
        self.total = 0

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = super().step(action)
        self.total += 1
        info["curriculum_open_bins"] = (1 + (self.total - 1) // 5, 1)
        return obs, reward, terminated, truncated, info


def test_curriculum_bins_are_logged(tmp_path) -> None:
    model = PPO("MlpPolicy", make_vec_env(CurriculumEnv, n_envs=1), n_steps=10, batch_size=10, n_epochs=1)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(20, callback=LocomotionMetricsCallback())
    rows = _read_csv(str(tmp_path / "progress.csv"))
    assert [int(float(r["locomotion/curriculum_left"])) for r in rows] == [2, 4]  # the value at steps 10 and 20
    assert [int(float(r["locomotion/curriculum_right"])) for r in rows] == [1, 1]


def test_maxx_env_id_switches_tracking_off() -> None:
    import honeybadger_gym  # noqa: F401

    model = PPO("MlpPolicy", "HoneyBadger-MaxX-JTP-v0", n_steps=8, batch_size=8, n_epochs=1)
    callback = LocomotionMetricsCallback()
    model.learn(8, callback=callback)
    assert callback.track_velocity is False
    model = PPO("MlpPolicy", "HoneyBadger-TrackX-JTP-v0", n_steps=8, batch_size=8, n_epochs=1)
    callback = LocomotionMetricsCallback()
    model.learn(8, callback=callback)
    assert callback.track_velocity is True


def test_a_fall_that_trips_a_safety_limit_counts_once():
    """On the robot a tilt beyond 30 deg is a fall and a safety trigger at once: one fall, no safety trigger."""
    from types import SimpleNamespace

    from stable_baselines3.common.logger import configure

    callback = LocomotionMetricsCallback()
    callback.init_callback(SimpleNamespace(logger=configure(None, []), get_env=lambda: None, num_timesteps=0))
    steps = [{"fell": True, "fall_cause": "tilt", "safety_trigger": "tilt"},
             {"fell": False, "safety_trigger": "torque:fr_j1"}, {"fell": False, "safety_trigger": None}]
    for info in steps:
        callback.locals = {"infos": [info], "dones": np.array([info["safety_trigger"] is not None])}
        callback.on_step()
    assert (callback.falls, callback.safety_triggers) == (1, 1)


# ------------------------------------------------------------------------------------ TargetEntropySchedule
FAST_CROSSQ = {"learning_starts": 20, "batch_size": 16, "policy_kwargs": {"net_arch": [16, 16]}, "seed": 0,
               "target_entropy": -1.0, "n_threads": 1}


@pytest.fixture()
def one_thread():
    """Restore torch's thread count, which ``n_threads=1`` sets process-wide."""
    threads = th.get_num_threads()
    yield
    th.set_num_threads(threads)


def _record_targets(model) -> list[tuple[int, float]]:
    """Patch ``model.train`` to note (env steps, target entropy) at each call."""
    seen: list[tuple[int, float]] = []
    train = model.train

    def noting(*args, **kwargs):
        seen.append((model.num_timesteps, float(model.target_entropy)))
        return train(*args, **kwargs)

    model.train = noting
    return seen


def test_the_schedule_is_linear_between_its_steps_and_flat_outside() -> None:
    schedule = TargetEntropySchedule(start=-6.0, end=-24.0, start_step=10_000, end_step=20_000)
    assert schedule.value(0) == schedule.value(10_000) == -6.0
    assert schedule.value(12_500) == pytest.approx(-10.5)
    assert schedule.value(15_000) == pytest.approx(-15.0)
    assert schedule.value(20_000) == schedule.value(50_000) == -24.0
    rising = TargetEntropySchedule(start=-3.0, end=-1.0, start_step=0, end_step=4)
    assert [rising.value(step) for step in range(6)] == [-3.0, -2.5, -2.0, -1.5, -1.0, -1.0]


@pytest.mark.parametrize(("kwargs", "named"), [
    ({"start": -6.0, "end": -24.0, "start_step": 100, "end_step": 100}, "end_step"),
    ({"start": -6.0, "end": -24.0, "start_step": -1, "end_step": 100}, "start_step"),
    ({"start": -6.0, "end": float("nan"), "start_step": 0, "end_step": 100}, "finite"),
])
def test_a_schedule_with_bad_figures_is_refused_by_name(kwargs, named) -> None:
    with pytest.raises(ValueError, match=named):
        TargetEntropySchedule(**kwargs)


def test_each_update_of_crossq_uses_the_target_of_its_step_and_the_log_shows_it(tmp_path, one_thread) -> None:
    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    seen = _record_targets(model)
    schedule = TargetEntropySchedule(start=-1.0, end=-4.0, start_step=40, end_step=70)
    model.learn(80, callback=schedule)
    assert [step for step, _ in seen] == list(range(21, 81))  # one update per step after learning_starts
    for step, target in seen:
        assert target == schedule.value(step)
    assert seen[0][1] == -1.0 and seen[-1][1] == -4.0 and model.target_entropy == -4.0
    assert {round(target, 6) for _, target in seen} >= {-1.0, -2.0, -3.0, -4.0}
    # logged when the logs are dumped, at an episode's end (Pendulum's are 200 steps): mid-ramp, then at its end
    logged = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    logged.set_logger(configure(str(tmp_path), ["csv"]))
    logged.learn(400, callback=TargetEntropySchedule(start=-1.0, end=-4.0, start_step=150, end_step=350),
                 log_interval=1)
    rows = _read_csv(str(tmp_path / "progress.csv"))
    assert [float(row["train/target_entropy"]) for row in rows] == [-1.75, -4.0]  # steps 200 and 400


def test_the_schedule_equals_setting_the_target_before_each_train_call(one_thread) -> None:
    """The callback (set after each env step) gives the same run, to the last bit, as changing ``target_entropy``
    at the top of every ``train`` call, the way the one-off of studies/one_off/entropy_late.py did."""
    schedule = TargetEntropySchedule(start=-1.0, end=-5.0, start_step=30, end_step=60)
    by_callback = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    by_callback.learn(70, callback=schedule)
    by_hand = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    train = by_hand.train

    def train_with_target(*args, **kwargs):
        by_hand.target_entropy = schedule.value(by_hand.num_timesteps)
        return train(*args, **kwargs)

    by_hand.train = train_with_target
    by_hand.learn(70)
    ours, theirs = by_callback.policy.state_dict(), by_hand.policy.state_dict()
    for key in ours:
        assert th.equal(ours[key], theirs[key]), key
    assert th.equal(by_callback.log_ent_coef, by_hand.log_ent_coef)
    # and against a run without it: the schedule changed the entropy coefficient's updates
    plain = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    plain.learn(70)
    assert not th.equal(plain.log_ent_coef, by_callback.log_ent_coef)


def test_a_resumed_run_continues_the_schedule_where_the_steps_are(one_thread) -> None:
    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    model.learn(40, callback=TargetEntropySchedule(start=-1.0, end=-3.0, start_step=30, end_step=50))
    assert model.target_entropy == pytest.approx(-2.0)
    seen = _record_targets(model)
    model.learn(20, callback=TargetEntropySchedule(start=-1.0, end=-3.0, start_step=30, end_step=50),
                reset_num_timesteps=False)
    assert seen[0] == (41, pytest.approx(-2.1)) and seen[-1] == (60, -3.0)


@pytest.mark.parametrize("algorithm", ["sac", "sb3_contrib"])
def test_sac_and_sb3_contribs_crossq_follow_the_schedule_too(algorithm, one_thread) -> None:
    small = {"learning_starts": 20, "batch_size": 16, "policy_kwargs": {"net_arch": [16, 16]}, "seed": 0}
    cls = SAC if algorithm == "sac" else sb3_contrib.CrossQ
    model = cls("MlpPolicy", "Pendulum-v1", **small)
    seen = _record_targets(model)
    schedule = TargetEntropySchedule(start=-1.0, end=-2.0, start_step=25, end_step=35)
    model.learn(40, callback=schedule)
    assert [target for _, target in seen] == [schedule.value(step) for step, _ in seen]
    assert model.target_entropy == -2.0


@pytest.mark.parametrize("model_kind", ["fixed", "ppo"])
def test_a_model_without_a_tuned_entropy_coefficient_is_refused(model_kind, one_thread) -> None:
    if model_kind == "fixed":
        model = CrossQ("MlpPolicy", "Pendulum-v1", **{**FAST_CROSSQ, "ent_coef": 0.1})
        named = "fixed entropy coefficient"
    else:
        model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32)
        named = "PPO"
    with pytest.raises(ValueError, match=named):
        model.learn(30, callback=TargetEntropySchedule(start=-1.0, end=-2.0, start_step=0, end_step=10))


def test_verbose_prints_where_the_change_begins_and_ends(capsys, one_thread) -> None:
    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST_CROSSQ)
    model.learn(60, callback=TargetEntropySchedule(start=-1.0, end=-2.0, start_step=30, end_step=50, verbose=1))
    lines = [line for line in capsys.readouterr().out.splitlines() if "target entropy" in line]
    assert lines == ["step 31: the target entropy moves from -1.0 to -2.0",
                     "step 50: the target entropy has reached -2.0"]
