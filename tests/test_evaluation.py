"""sb3_crossq_loco.evaluation: the figures evaluate_locomotion reads from a known episode."""

import math

import gymnasium as gym
import numpy as np
import pytest

from sb3_crossq_loco.evaluation import (
    COMPASS_DIRECTIONS,
    along_across,
    compass,
    config_evaluation_env_kwargs,
    evaluate_locomotion,
    evaluation_env_kwargs,
    turned,
)


class CirclingEnv(gym.Env):
    """Walks 0.5 m/s forward and turns 0.54 rad/s for 400 steps of 1/40 s (309.4 deg), reporting what the
    HoneyBadger envs report; ``with_heading=False`` leaves the heading out, as the real robot's env does."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, with_heading: bool = True) -> None:
        self.with_heading = with_heading

    def _info(self) -> dict:
        info = {"velocity": np.array([0.5, 0.0, 0.0]), "command": np.array([0.5, 0.0]), "action_rate": 0.0}
        if self.with_heading:
            info["heading"] = math.remainder(0.3 + 0.54 * self.t / 40, 2 * math.pi)
        return info

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), self._info()

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, False, self.t >= 400, self._info()


class StandStill:
    def predict(self, obs, deterministic=True):
        return np.zeros(1, np.float32), None


gym.register("CirclingStub-v0", entry_point=CirclingEnv)


def test_a_circle_reads_as_its_whole_turn_and_a_robot_without_heading_reads_none():
    summary = evaluate_locomotion(StandStill(), "CirclingStub-v0", episodes=2)
    assert summary["yaw_drift_deg"] == pytest.approx(math.degrees(0.54 * 10), rel=1e-9)  # 309.4, not 50.6
    assert summary["tracking_error"] == pytest.approx(0.0) and summary["mean_vx"] == pytest.approx(0.5)
    assert evaluate_locomotion(StandStill(), "CirclingStub-v0", episodes=1,
                               env_kwargs={"with_heading": False})["yaw_drift_deg"] is None


def test_turned_unwraps_and_keeps_the_sign():
    headings = [math.remainder(3.0 + 0.1 * k, 2 * math.pi) for k in range(100)]  # crosses +-pi
    assert turned(headings) == pytest.approx(9.9, rel=1e-9)
    assert turned([-h for h in headings]) == pytest.approx(-9.9, rel=1e-9)
    assert turned([1.0]) == 0.0
    # a wobble that ends where it began has turned nothing
    wobble = [0.05 * math.sin(2 * math.pi * 2 * k / 40) for k in range(401)]
    assert turned(wobble) == pytest.approx(wobble[-1] - wobble[0], abs=1e-12)


class RipplingEnv(gym.Env):
    """Stands for the first second, then trots at its command on average: the command plus a speed ripple of
    +-0.2 m/s along x that flips every step, while it drifts sideways 0.1 m per metre; it reports position and
    heading (0). ``length`` steps per episode."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, length: int = 400) -> None:
        self.length = length

    def _info(self) -> dict:
        moving = self.t > 40
        ripple = 0.2 if self.t % 2 else -0.2
        velocity = np.array([self.command[0] + ripple, self.command[1], 0.0]) if moving else np.zeros(3)
        self.position += velocity[:2] / 40 + np.array([0.0, abs(velocity[0]) / 400])
        return {"velocity": velocity, "command": self.command.copy(), "action_rate": 0.0, "heading": 0.0,
                "position": np.array([*self.position, 0.4])}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.position = 0, np.zeros(2)
        self.command = np.array((options or {}).get("command", (0.5, 0.0)), dtype=float)
        return np.zeros(1, np.float32), self._info()

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, False, self.t >= self.length, self._info()


gym.register("RipplingStub-v0", entry_point=RipplingEnv)


def test_the_steady_figures_leave_out_the_start_and_the_mean_velocity_error_the_ripple():
    """40 steps standing, then 360 steps at the command +-0.2 m/s: per step the error is 0.5 then 0.2, so 0.23 over
    the episode and 0.2 after the start; the episode's mean velocity after the start is the command exactly."""
    summary = evaluate_locomotion(StandStill(), "RipplingStub-v0", commands=[(0.5, 0.0), (0.0, -0.5)])
    assert summary["tracking_error"] == pytest.approx((40 * 0.5 + 360 * 0.2) / 400)
    assert summary["steady_tracking_error"] == pytest.approx(0.2)
    assert summary["mean_velocity_error"] == pytest.approx(0.0, abs=1e-12)
    assert [c["steps"] for c in summary["per_command"]] == [400, 400]
    assert summary["per_command"][1]["command"] == [0.0, -0.5]
    assert summary["per_command"][1]["mean_velocity"] == pytest.approx([0.0, -0.5], abs=1e-12)
    assert summary["per_command"][1]["steady_tracking_error"] == pytest.approx(np.hypot(0.2, 0.0))
    assert summary["lateral_drift"] is None  # commanded directions: no "sideways" to speak of
    forward = evaluate_locomotion(StandStill(), "RipplingStub-v0", episodes=2)
    assert forward["steady_vx"] == pytest.approx(0.5) and forward["mean_vx"] == pytest.approx(0.5 * 360 / 400)
    # 0.1 m sideways per metre of |v_x|, which the ripple makes 0.7 and 0.3 m/s in turn: 0.1 per metre walked
    assert forward["lateral_drift"] == pytest.approx(0.1, rel=1e-9)
    assert forward["early_ends"] == [] and forward["yaw_drift_deg"] == 0.0


def test_an_episode_shorter_than_the_start_has_no_steady_figures():
    short = evaluate_locomotion(StandStill(), "RipplingStub-v0", commands=[(0.5, 0.0)], env_kwargs={"length": 30})
    assert short["steady_vx"] is None and short["steady_tracking_error"] is None
    assert short["mean_velocity_error"] is None and short["per_command"][0]["mean_velocity_error"] is None
    assert short["per_command"][0]["mean_velocity"] is None
    assert short["tracking_error"] == pytest.approx(0.5)
    # the start-up is a keyword: with none, every step counts as steady
    none = evaluate_locomotion(StandStill(), "RipplingStub-v0", commands=[(0.5, 0.0)], env_kwargs={"length": 30},
                               startup_steps=0)
    assert none["steady_tracking_error"] == pytest.approx(0.5) and none["mean_velocity_error"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="startup_steps must be 0 or more"):
        evaluate_locomotion(StandStill(), "RipplingStub-v0", startup_steps=-1)


def test_the_compass_runs_counter_clockwise_from_forward_at_one_speed():
    commands = compass(0.5)
    assert len(commands) == len(COMPASS_DIRECTIONS) == 8 and COMPASS_DIRECTIONS[2] == "left"
    assert commands[0] == pytest.approx((0.5, 0.0)) and commands[2] == pytest.approx((0.0, 0.5), abs=1e-12)
    assert commands[1] == pytest.approx((0.5 / math.sqrt(2), 0.5 / math.sqrt(2)))
    assert commands[6] == pytest.approx((0.0, -0.5), abs=1e-12) and compass(0.2)[4] == pytest.approx((-0.2, 0.0))
    assert all(math.hypot(*c) == pytest.approx(0.3) for c in compass(0.3))
    with pytest.raises(ValueError, match="positive speed"):
        compass(0.0)


def test_along_across_splits_a_vector_or_a_path_in_a_heading_frame():
    north = (math.cos(math.pi / 2), math.sin(math.pi / 2))
    along, across = along_across((0.3, 1.0), north)  # facing +y, +x is to the right
    assert (along, across) == pytest.approx((1.0, -0.3))
    path = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    along, across = along_across(path, (math.sqrt(0.5), math.sqrt(0.5)))
    assert along == pytest.approx([0.0, math.sqrt(2), math.sqrt(2)])
    assert across == pytest.approx([0.0, 0.0, -math.sqrt(2)])
    assert np.hypot(along, across) == pytest.approx(np.hypot(path[:, 0], path[:, 1]))  # a rotation keeps lengths


class Alternating:
    """Acts +0.5 and -0.5 in turn, so each kept action says which step it was."""

    def __init__(self) -> None:
        self.calls = 0

    def predict(self, obs, deterministic=True):
        self.calls += 1
        return np.array([0.5 if self.calls % 2 else -0.5], np.float32), None


def test_trajectories_keep_each_episodes_actions_velocities_and_path_from_the_reset():
    summary = evaluate_locomotion(Alternating(), "RipplingStub-v0", commands=[(0.5, 0.0), (0.0, 0.3)],
                                  env_kwargs={"length": 60}, trajectories=True)
    first, second = summary["trajectories"]
    assert first["actions"].shape == (60, 1) and first["actions"][:4, 0].tolist() == [0.5, -0.5, 0.5, -0.5]
    assert second["actions"][0, 0] == 0.5  # the policy's 61st call: an episode's actions are its own
    assert first["velocity"].shape == (60, 2) and np.all(first["velocity"][:40] == 0.0)
    assert first["velocity"][40:, 0] == pytest.approx([0.5 + (0.2 if t % 2 else -0.2) for t in range(41, 61)])
    assert second["velocity"][45] == pytest.approx([-0.2, 0.3])  # step 46: the command (0, 0.3), the ripple -0.2
    assert first["heading"].shape == (61,) and first["position"].shape == (61, 2)
    assert np.all(first["position"][0] == 0.0)  # the reset's position comes first
    steps = np.diff(second["position"], axis=0)[40:]  # walking: 1/40 s of velocity plus the sideways drift
    assert steps[:, 1] == pytest.approx(0.3 / 40 + np.abs(second["velocity"][40:, 0]) / 400)
    assert "trajectories" not in evaluate_locomotion(StandStill(), "RipplingStub-v0", env_kwargs={"length": 5})
    no_heading = evaluate_locomotion(StandStill(), "CirclingStub-v0", env_kwargs={"with_heading": False},
                                     episodes=1, trajectories=True)["trajectories"][0]
    assert no_heading["heading"] is None and no_heading["position"] is None and len(no_heading["actions"]) == 400


def test_evaluation_env_kwargs_turn_off_only_the_curriculum_and_copy():
    trained = {"curriculum": True, "reward_scale": 10, "action_filter": "one_euro"}
    kept = evaluation_env_kwargs(trained)
    assert kept == {"reward_scale": 10, "action_filter": "one_euro", "curriculum": False}
    assert trained["curriculum"] is True  # the training keywords stay as they were
    # off even where the keywords do not name it: TrackXY-JTP is registered with the curriculum on
    assert evaluation_env_kwargs({}) == {"curriculum": False}
    assert gym.make("HoneyBadger-TrackXY-JTP-v0").unwrapped.core.task.curriculum is not None
    assert gym.make("HoneyBadger-TrackXY-JTP-v0", **evaluation_env_kwargs({})).unwrapped.core.task.curriculum is None


def test_a_config_trained_model_is_evaluated_with_the_configs_keywords_its_overrides_and_no_curriculum(tmp_path):
    import yaml

    from sb3_crossq_loco.configs import load_hyperparams

    entry = load_hyperparams("HoneyBadger-TrackXY-JTP-v0")[1]
    assert entry["curriculum"] is True  # what is turned off is on in training
    plain = config_evaluation_env_kwargs("HoneyBadger-TrackXY-JTP-v0", "crossq")
    assert plain == {**entry, "curriculum": False} and plain["reward_scale"] == 10
    trained = config_evaluation_env_kwargs("HoneyBadger-TrackXY-JTP-v0", "crossq",
                                           {"action_filter": "none", "curriculum": True})
    assert trained == {**plain, "action_filter": "none"}
    # a YAML file of the user's, and a real-robot id taking its simulated env's entry
    own = tmp_path / "mine.yml"
    own_entry = {"env_kwargs": {"reward_scale": 3, "curriculum": False}}
    own.write_text(yaml.safe_dump({"HoneyBadger-TrackX-CPG-v0": own_entry}))
    assert config_evaluation_env_kwargs("HoneyBadger-TrackX-CPG-v0", own) == {"reward_scale": 3, "curriculum": False}
    assert config_evaluation_env_kwargs("HoneyBadger-Real-TrackX-CPG-v0", own) == {"reward_scale": 3,
                                                                                   "curriculum": False}
    with pytest.raises(KeyError, match="HoneyBadger-MaxX-JTP-v0"):
        config_evaluation_env_kwargs("HoneyBadger-MaxX-JTP-v0", own)
