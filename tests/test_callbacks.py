"""LocomotionMetricsCallback: the logged figures equal hand computations on a fake env with known infos."""

import csv

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_crossq_loco.callbacks import LocomotionMetricsCallback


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
