"""benchmarks/sim_to_sim.py: each condition is the env it names, and the twin's figures are its truth."""

import json

import gymnasium as gym
import numpy as np
import pytest

from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import load_hyperparams
from sb3_crossq_loco.evaluation import evaluate_locomotion, evaluation_env_kwargs


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    env = gym.make("HoneyBadger-TrackX-JTP-v0")
    model = CrossQ("MlpPolicy", env, seed=0, policy_kwargs=dict(net_arch=[16, 16]))
    path = tmp_path_factory.mktemp("model") / "model.zip"
    model.save(path)
    return CrossQ.load(path, device="cpu"), path


class _Twinlike(gym.Env):
    """A real env's info against the twin: ``velocity`` the estimate, ``true_velocity`` the truth."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (53,))
    action_space = gym.spaces.Box(-1.0, 1.0, (12,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(53, dtype=np.float32), {}

    def step(self, action):
        self.k += 1
        info = {"velocity": np.array([0.3, 0.1, 0.0]), "true_velocity": np.array([0.5, 0.0, 0.0]),
                "command": np.array([0.5, 0.0]), "action_rate": 0.0, "fell": False, "safety_trigger": None}
        return np.zeros(53, dtype=np.float32), 0.0, False, self.k >= 60, info


def test_evaluation_reads_the_twins_truth_and_reports_the_estimate_beside_it(policy):
    gym.register("Twinlike-v0", entry_point=_Twinlike)
    summary = evaluate_locomotion(policy[0], "Twinlike-v0", episodes=1)
    assert summary["mean_vx"] == pytest.approx(0.5) and summary["tracking_error"] == pytest.approx(0.0)
    assert summary["estimate"]["mean_vx"] == pytest.approx(0.3)
    np.testing.assert_allclose(summary["estimate"]["bias"], [-0.2, 0.1])


def test_the_sim_conditions_are_the_plain_and_the_randomised_env(load_benchmark, policy):
    bench = load_benchmark("sim_to_sim")
    model, _ = policy
    none = bench.evaluate(model, "HoneyBadger-TrackX-JTP-v0", "none", "crossq", 2, 5, 0, episode_steps=80)
    _, env_kwargs, _ = load_hyperparams("HoneyBadger-TrackX-JTP-v0")
    plain = evaluate_locomotion(model, "HoneyBadger-TrackX-JTP-v0", episodes=2, seed=5,
                                env_kwargs={**evaluation_env_kwargs(env_kwargs), "max_episode_steps": 80})
    assert none["mean_vx"] == plain["mean_vx"] and none["falls"] == plain["falls"]  # the same episodes, bit for bit
    hard = bench.evaluate(model, "HoneyBadger-TrackX-JTP-v0", "hard", "crossq", 2, 5, 0, episode_steps=80)
    assert hard["mean_vx"] != none["mean_vx"]  # the draws moved the robot
    assert none["episodes"] == hard["episodes"] == 2


def test_the_command_line_refuses_a_missing_model_and_prints_the_table(load_benchmark, policy, tmp_path, capsys):
    bench = load_benchmark("sim_to_sim")
    with pytest.raises(SystemExit):
        bench.main([str(tmp_path / "none.zip"), "--env", "HoneyBadger-TrackX-JTP-v0"])
    assert "no model file" in capsys.readouterr().err
    out = tmp_path / "figures.json"
    assert bench.main([str(policy[1]), "--env", "HoneyBadger-TrackX-JTP-v0", "--conditions", "none", "default",
                       "--episodes", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "none" in printed and "default" in printed and out.is_file()


@pytest.mark.realtime
def test_the_twin_condition_runs_the_real_env_against_a_twin_and_reads_its_truth(load_benchmark, policy, dds_domain):
    bench = load_benchmark("sim_to_sim")
    twin = bench.evaluate(policy[0], "HoneyBadger-TrackX-JTP-v0", "twin", "crossq", 1, 0, dds_domain,
                          episode_steps=60)  # 0.5 s after the first second
    assert twin["episodes"] == 1 and twin["yaw_drift_deg"] is None  # the real env reports no heading
    assert twin["estimate"] is not None  # the estimate the policy saw, beside the twin's truth
    assert abs(twin["estimate"]["bias"][0]) < 0.2  # a standing-to-shuffling robot: truth and estimate agree


def test_the_report_takes_medians_over_the_models_and_falls_per_episode(load_benchmark, tmp_path, capsys):
    bench = load_benchmark("sim_to_sim")

    def figures(vx, falls, drift):
        return {"episodes": 5, "mean_vx": vx, "steady_vx": vx, "tracking_error": abs(vx - 0.5), "falls": falls,
                "safety_triggers": 0, "yaw_drift_deg": drift}

    paths = []
    for i, (vx, falls, label) in enumerate([(0.4, 0, "plain"), (0.6, 1, "plain"), (0.8, 3, "plain"),
                                            (0.3, 0, "randomised")]):
        path = tmp_path / f"run{i}.json"
        path.write_text(json.dumps({"env": "HoneyBadger-TrackX-JTP-v0", "label": label,
                                    "results": {"none": figures(vx, falls, 10.0 * i), "hard": figures(vx, 0, None)}}))
        paths.append(str(path))
    assert bench.main(["--report", *paths]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| plain")]
    # the order of the conditions, the medians of three models, 4 falls in 15 episodes, no heading: "-"
    assert rows[0] == "| plain | 3 | none | 0.60 | 0.60 | 0.100 | 0.27 | 0.00 | 10 deg |"
    assert rows[1] == "| plain | 3 | hard | 0.60 | 0.60 | 0.100 | 0.00 | 0.00 | - |"
    with pytest.raises(SystemExit):
        bench.main(["--report", str(tmp_path / "missing.json")])
    assert "no such file" in capsys.readouterr().err
