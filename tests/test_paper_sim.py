"""benchmarks/paper_sim.py runs end to end on a tiny budget and writes its report."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from honeybadger_gym.constants import STARTUP_STEPS
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.evaluation import evaluate_locomotion

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "paper_sim.py"
ENV = "HoneyBadger-TrackXY-CPG-v0"


def test_paper_sim_smoke(tmp_path, load_benchmark):
    # the shipped mirror config: its plumbing, and mirrored replay on a real env, in one short run
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--envs", ENV, "--seeds", "0", "--steps", "150", "--learning-starts", "100",
         "--config", "crossq_mirror", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300,
        check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    report = (tmp_path / "sim_results.md").read_text()
    assert f"| `{ENV}` | 1 | 150 |" in report and "tracks both directions" in report
    assert "yaw drift (deg)" in report
    assert (tmp_path / f"sim_{ENV}_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "sim_summary.png").read_bytes()[:4] == b"\x89PNG"
    # 150 steps track nothing: the paper's figure is checked on the seed and not met
    assert f"| `{ENV}` | mean tracking error at most 0.15 m/s | 0 of 1 |" in report
    assert '"episodes": 8' in result.stdout  # TrackXY is evaluated on the 8 compass directions
    run = json.loads((tmp_path / "runs" / f"{ENV}_s0.json").read_text())
    assert len(run["per_command"]) == 8 and run["yaw_drift_deg"] >= 0.0
    assert run["train_steps"] == 150 and run["falls_during_training"] <= run["training_episodes"]
    assert sum(run["falls_during_training_by_cause"].values()) == run["falls_during_training"]
    assert set(run["falls_during_training_by_cause"]) <= {"tilt", "angular_speed", "trunk_contact"}
    assert run["compiled_updates"] is False  # 50 updates: "auto" stays eager
    assert run["code"] is None or len(run["code"].split("+")[0]) >= 7  # the commit the run was made with
    assert run["config"] == "crossq_mirror"
    assert run["machine"]["torch"] == torch.__version__ and run["machine"]["cpu_count"] >= 1
    module = load_benchmark("paper_sim")
    assert f"Machines the runs were made on (a seed's run differs from one CPU to another): " \
           f"{module.machine_label(run['machine'])}: 1 runs." in report
    assert f"Runs made with another config than `zoo_configs/crossq.yml`: `{ENV}` seed 0: crossq_mirror." in report
    # the report is rebuilt from the kept runs alone
    (tmp_path / "sim_results.md").unlink()
    again = subprocess.run([sys.executable, str(SCRIPT), "--report-only", "--out", str(tmp_path)],
                           capture_output=True, text=True, timeout=120, check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (tmp_path / "sim_results.md").read_text() == report
    # the report ends with the marker; hand-written notes below it survive a rewrite, what is above it is replaced
    assert report.endswith(f"\n\n{module.NOTES_MARKER}\n")
    notes = f"{module.NOTES_MARKER}\n\n## Why\n\nBecause.\n"
    (tmp_path / "sim_results.md").write_text("# an old table\n\n" + notes)
    module.write_report(module.load_runs(tmp_path), tmp_path)
    assert (tmp_path / "sim_results.md").read_text() == report.removesuffix(module.NOTES_MARKER + "\n") + notes
    # a report without the marker is kept whole beside the new one
    (tmp_path / "sim_results.md").write_text("# a hand-made report\n")
    module.write_report(module.load_runs(tmp_path), tmp_path)
    assert (tmp_path / "sim_results.md.bak").read_text() == "# a hand-made report\n"
    assert (tmp_path / "sim_results.md").read_text() == report


def test_algo_kwargs_merge_over_the_config_and_policy_kwargs_key_by_key(load_benchmark):
    paper_sim = load_benchmark("paper_sim")
    from sb3_crossq_loco.configs import load_hyperparams

    kwargs, _, _ = load_hyperparams("HoneyBadger-TrackX-CPG-v0")
    merged = paper_sim.merge_algo_kwargs(
        kwargs, {"target_entropy": -6.0, "policy_kwargs": {"renorm_warmup_steps": 1000}})
    assert merged["target_entropy"] == -6.0
    # the config's net_arch survives beside the new policy keyword
    assert merged["policy_kwargs"] == {**kwargs["policy_kwargs"], "renorm_warmup_steps": 1000}
    assert merged["policy_kwargs"]["net_arch"] == {"pi": [256, 256], "qf": [256, 256]}
    assert merged["learning_rate"] == kwargs["learning_rate"] == 0.005
    # the config's own dicts are not changed
    assert "target_entropy" not in kwargs and "renorm_warmup_steps" not in kwargs["policy_kwargs"]
    assert paper_sim.merge_algo_kwargs(kwargs, None) == kwargs


def test_curriculum_openings_are_read_from_the_monitor_file(tmp_path, load_benchmark):
    """The steps at which the curriculum's bins opened, from the Monitor's ``curriculum_open_bins`` column."""
    paper_sim = load_benchmark("paper_sim")
    path = tmp_path / "run.monitor.csv"
    path.write_text('#{"t_start": 0}\nr,l,t,fell,safety_trigger,curriculum_open_bins\n'
                    "1.0,400,1.0,False,,\"(1, 1)\"\n2.0,400,2.0,False,,\"(1, 2)\"\n"
                    "3.0,200,3.0,True,,\"(1, 2)\"\n4.0,400,4.0,False,,\"(2, 2)\"\n")
    assert paper_sim._curriculum_openings(str(path)) == [(800, 1, 2), (1400, 2, 2)]


def test_safety_triggers_and_fall_causes_are_read_from_the_monitor_file(tmp_path):
    """Empty or ``None`` cells are no cause; any other text is the cause, kept as written."""
    from sb3_crossq_loco.evaluation import read_monitor

    path = tmp_path / "run.monitor.csv"
    path.write_text('#{"t_start": 0}\nr,l,t,fell,fall_cause,safety_trigger\n'
                    "1.0,400,1.0,False,,\n2.0,21,2.0,False,None,joint_limit:fr_j1\n3.0,30,3.0,True,tilt,None\n")
    assert [(e["fell"], e["fall_cause"], e["safety_trigger"]) for e in read_monitor(path)] == [
        (False, None, None), (False, None, "joint_limit:fr_j1"), (True, "tilt", None)]


def test_training_falls_are_counted_by_their_cause_from_the_monitor(tmp_path, load_benchmark):
    """A Monitor logging ``fall_cause`` (as ``run`` sets it up) gives each training fall's cause back, by cause."""
    import gymnasium as gym
    import mujoco
    from stable_baselines3.common.monitor import Monitor

    from sb3_crossq_loco.evaluation import read_monitor

    paper_sim = load_benchmark("paper_sim")
    monitor = tmp_path / "run"
    env = Monitor(gym.make("HoneyBadger-TrackX-JTP-v0", reset_noise_scale=0.0, max_episode_steps=3), str(monitor),
                  info_keywords=("fell", "fall_cause", "safety_trigger"))
    inner = env.unwrapped
    tilt = np.deg2rad(40) / 2
    for trunk in ({"quat": [np.cos(tilt), np.sin(tilt), 0, 0], "height": 0.5}, {"spin": 8.0}, None,
                  {"quat": [np.cos(tilt), 0, np.sin(tilt), 0], "height": 0.5}):
        env.reset(seed=0)
        if trunk is not None and "quat" in trunk:
            inner.data.qpos[3:7], inner.data.qpos[2] = trunk["quat"], trunk["height"]
        elif trunk is not None:
            inner.data.qvel[5] = trunk["spin"]
        mujoco.mj_forward(inner.model, inner.data)
        for _ in range(3):  # a fall ends the episode at once; a standing robot is cut off after 3 steps
            if env.step(np.zeros(12))[2]:
                break
    env.close()
    episodes = read_monitor(f"{monitor}.monitor.csv")
    assert [(e["fell"], e["fall_cause"], e["length"]) for e in episodes] == [
        (True, "tilt", 1), (True, "angular_speed", 1), (False, None, 3), (True, "tilt", 1)]
    assert paper_sim.falls_by_cause(episodes) == {"tilt": 2, "angular_speed": 1}
    # a Monitor file of before the column: the falls are still counted, their cause unknown
    assert paper_sim.falls_by_cause([{"fell": True}, {"fell": False}, {"fell": True}]) == {"unknown": 2}
    assert paper_sim.falls_by_cause([]) == {}


def test_the_papers_figures_are_checked_exactly_on_each_run(load_benchmark):
    """A seed at 0.4496 m/s is short of TrackX's 0.45 though it prints as 0.45; bounds are inclusive."""
    paper_sim = load_benchmark("paper_sim")
    speed, eval_falls, training_falls = paper_sim.CRITERIA["HoneyBadger-TrackX-CPG-v0"]
    assert [speed.met({"mean_vx": v}) for v in (0.4496, 0.45, 0.7, 1.0, 1.01)] == [False, True, True, True, False]
    assert eval_falls.met({"falls": 0}) and not eval_falls.met({"falls": 1})
    assert training_falls.met({"falls_during_training": 0}) and not training_falls.met({"falls_during_training": 13})
    assert speed.met({"tracking_error": 0.1}) is None  # a run without the figure is not counted either way
    (max_jtp,) = paper_sim.CRITERIA["HoneyBadger-MaxX-JTP-v0"]
    assert max_jtp.met({"mean_vx": 1.5}) and not max_jtp.met({"mean_vx": 1.49}) and max_jtp.met({"mean_vx": 2.5})
    track_xy, walked = paper_sim.CRITERIA["HoneyBadger-TrackXY-CPG-v0"]
    assert track_xy.met({"tracking_error": 0.15}) and not track_xy.met({"tracking_error": 0.16})
    # a command whose episode a safety stop ends after 20 steps weighs 20 of the per-step error's steps, not 400:
    # the error can meet 0.15 while that direction is not walked, so the stop is a figure of its own
    assert walked.met({"falls": 0, "safety_triggers": 0}) and walked.value({"falls": 0, "safety_triggers": 1}) == 1
    assert not walked.met({"falls": 0, "safety_triggers": 1}) and not walked.met({"falls": 2, "safety_triggers": 0})
    assert walked.met({"falls": 0}) is None  # a run without either part is not counted
    assert set(paper_sim.CRITERIA) == set(paper_sim.PAPER)  # every env has its figures checked


class _ConstantPolicy:
    """A 'model' that always takes the same action."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=float)

    def predict(self, obs, deterministic=True):
        return self.action, None


def test_evaluation_names_why_an_episode_ended_early(tmp_path, load_benchmark):
    """A constant action that bends a rear j1 onto its limit ends the CPG's episodes by a safety trigger after about
    0.7 s; one that pushes every foot forward tips the trot over; a trot in place lasts the whole 10 s. The report
    says which episode ended when and why, for the forward tasks as for TrackXY."""
    paper_sim = load_benchmark("paper_sim")
    onto_the_limit = [1, -1, 0, 1, 1, -1, 0, 1, -1, 1, 0, -1]
    summary = evaluate_locomotion(_ConstantPolicy(onto_the_limit), "HoneyBadger-TrackXY-CPG-v0",
                                  commands=paper_sim.COMPASS[:2])
    assert [e["cause"] for e in summary["early_ends"]] == ["safety: joint_limit:rr_j1"] * 2
    assert [e["steps"] for e in summary["early_ends"]] == [c["steps"] for c in summary["per_command"]]
    assert all(20 <= e["steps"] <= 40 for e in summary["early_ends"])
    assert summary["safety_triggers"] == 2 and summary["falls"] == 0
    tipped = evaluate_locomotion(_ConstantPolicy(onto_the_limit), "HoneyBadger-TrackX-CPG-v0", episodes=2)
    assert [e["cause"] for e in tipped["early_ends"]] == ["fall: tilt"] * 2 and tipped["falls"] == 2
    in_place = evaluate_locomotion(_ConstantPolicy([1, -1, 1] * 4), "HoneyBadger-TrackX-CPG-v0", episodes=1)
    assert in_place["early_ends"] == [] and in_place["mean_episode_steps"] == paper_sim.MAX_EPISODE_STEPS
    # the steady speed leaves out the first second from standing: the start-up is what tells it from the mean
    assert STARTUP_STEPS == 40 and tipped["steady_vx"] is None  # both episodes ended within 40 steps
    assert in_place["steady_vx"] is not None and in_place["steady_vx"] != pytest.approx(in_place["mean_vx"])

    def run(env_id, summary, seed):
        episodes = [{"return": 1.0, "length": 400, "time": 1.0, "step": 400, "fell": False}]
        return {**summary, "env": env_id, "seed": seed, "train_steps": 400, "train_seconds": 1.0,
                "falls_during_training": 0, "safety_during_training": 0, "episodes_log": episodes}

    runs = {"HoneyBadger-TrackX-CPG-v0": [run("HoneyBadger-TrackX-CPG-v0", tipped, 3),
                                          run("HoneyBadger-TrackX-CPG-v0", in_place, 4)],
            "HoneyBadger-TrackXY-CPG-v0": [run("HoneyBadger-TrackXY-CPG-v0", summary, 5)]}
    report = paper_sim.write_report(runs, tmp_path).read_text()
    steps = [e["steps"] for e in tipped["early_ends"]]
    assert (f"`HoneyBadger-TrackX-CPG-v0` seed 3, eval episodes that ended early: episode 1 at step {steps[0]} "
            f"(fall: tilt), episode 2 at step {steps[1]} (fall: tilt).") in report
    assert "seed 4, eval episodes" not in report
    assert f"(+0.50, +0.00): {summary['per_command'][0]['tracking_error']:.2f} (ended at step " \
           f"{summary['per_command'][0]['steps']}, safety: joint_limit:rr_j1)" in report
    assert "| eval falls | eval safety stops |" in report
    # both TrackXY episodes ended within the first second: no steady figures to print
    assert summary["mean_velocity_error"] is None and "seed 5, after the first second" not in report
    steady = {**run("HoneyBadger-TrackXY-CPG-v0", summary, 8), "steady_tracking_error": 0.1234,
              "mean_velocity_error": 0.0567, "tracking_error": 0.2}
    (tmp_path / "xy").mkdir()
    xy_report = paper_sim.write_report({"HoneyBadger-TrackXY-CPG-v0": [steady]}, tmp_path / "xy").read_text()
    assert ("seed 8, after the first second from standing: tracking error 0.123 m/s per step, error of each "
            "episode's mean velocity 0.057 m/s") in xy_report
    maxx = {**run("HoneyBadger-MaxX-JTP-v0", in_place, 6), "steady_vx": 1.514, "mean_vx": 1.476}
    (tmp_path / "maxx").mkdir()
    maxx_report = paper_sim.write_report({"HoneyBadger-MaxX-JTP-v0": [maxx]}, tmp_path / "maxx").read_text()
    assert ("`HoneyBadger-MaxX-JTP-v0` seed 6, eval v_x after the first second from standing: 1.51 m/s (over the "
            "whole episodes 1.48).") in maxx_report
    assert "| `HoneyBadger-TrackXY-CPG-v0` | 1 | 400 |" in report and " | 0 | 2 | 0 | 0 | " in report
    assert "The velocity estimate in the evaluation" not in report  # no run estimated its velocity
    # a run trained on the estimate: its true figures beside the ones the policy saw
    on_estimate = evaluate_locomotion(_ConstantPolicy([1, -1, 1] * 4), "HoneyBadger-TrackX-CPG-v0", episodes=1,
                                      env_kwargs={"velocity_source": "estimated", "observation_noise": "robot"})
    estimate = on_estimate["estimate"]
    assert abs(estimate["bias"][0]) < 0.05 and estimate["tracking_error"] == pytest.approx(
        on_estimate["tracking_error"], abs=0.05)
    (tmp_path / "est").mkdir()
    est_report = paper_sim.write_report({"HoneyBadger-TrackX-CPG-v0": [run("HoneyBadger-TrackX-CPG-v0", on_estimate,
                                                                            9)]}, tmp_path / "est").read_text()
    assert (f"| `HoneyBadger-TrackX-CPG-v0` | 9 | {on_estimate['mean_vx']:.3f} | {estimate['mean_vx']:.3f} | "
            f"{on_estimate['tracking_error']:.3f} | {estimate['tracking_error']:.3f} |") in est_report


def test_checkpoint_evaluations_leave_training_as_it_was(tmp_path, load_benchmark):
    """``--eval-every``: the policy evaluated along the way, and training exactly what it is without them."""
    paper_sim = load_benchmark("paper_sim")
    env_id, overrides = "HoneyBadger-TrackX-CPG-v0", {"learning_starts": 60, "batch_size": 32}
    plain = paper_sim.run(env_id, 0, 150, tmp_path / "plain", algo_overrides=overrides)
    along = paper_sim.run(env_id, 0, 150, tmp_path / "along", algo_overrides=overrides, eval_every=50, eval_from=50)
    assert [c["step"] for c in along["checkpoint_evals"]] == [50, 100]  # the last step is the final evaluation's
    assert "checkpoint_evals" not in plain
    for key in ("mean_vx", "max_vx", "yaw_drift_deg", "action_rate", "falls_during_training", "training_episodes"):
        assert along[key] == plain[key], key
    assert [e["return"] for e in along["episodes_log"]] == [e["return"] for e in plain["episodes_log"]]
    # step 50 is still the random phase: its policy is the untrained one, not the final one
    assert along["checkpoint_evals"][0]["mean_vx"] != along["mean_vx"]
    assert 0.0 < along["checkpoint_eval_seconds"] and along["train_seconds"] > 0.0
    report = paper_sim.write_report(paper_sim.load_runs(tmp_path / "along"), tmp_path / "along").read_text()
    (line,) = [x for x in report.splitlines() if "along training" in x]
    assert line.startswith(f"`{env_id}` seed 0, eval mean v_x (m/s) along training: 50: "
                           f"{along['checkpoint_evals'][0]['mean_vx']:.2f}")
    assert f", 100: {along['checkpoint_evals'][1]['mean_vx']:.2f}" in line
    assert line.endswith(f"; at the end (150): {along['mean_vx']:.2f}.")
    assert (tmp_path / "along" / f"sim_{env_id}_along_training.png").stat().st_size > 1000
    paper_sim.write_report(paper_sim.load_runs(tmp_path / "plain"), tmp_path / "plain")
    assert not (tmp_path / "plain" / f"sim_{env_id}_along_training.png").exists()  # nothing along the way to draw
    stopped = {**along, "seed": 1, "checkpoint_evals": [{**along["checkpoint_evals"][0], "safety_triggers": 1}]}
    drawn = paper_sim.plot_along_training([plain, along, stopped], paper_sim.CRITERIA[env_id][0],
                                          tmp_path / "drawn.png", env_id)
    assert set(drawn) == {0, 1}  # the run without checkpoint evaluations is left out
    assert drawn[0] == [(50, along["checkpoint_evals"][0]["mean_vx"], False),
                        (100, along["checkpoint_evals"][1]["mean_vx"], False), (150, along["mean_vx"], False)]
    assert [ended for _, _, ended in drawn[1]] == [True, False]  # the safety stop is marked, the end is the run's
    with pytest.raises(ValueError, match="every > 0"):
        paper_sim.CheckpointEvaluation(env_id, {}, 0, None, 0, 0, 150)


def test_a_runs_config_callbacks_train_with_it_and_are_recorded(tmp_path, load_benchmark):
    """A config entry's ``callback`` key (here a target-entropy schedule) is used in training, as rl_zoo3 uses it."""
    paper_sim = load_benchmark("paper_sim")
    env_id, overrides = "HoneyBadger-TrackX-CPG-v0", {"learning_starts": 60, "batch_size": 32}
    schedule = {"sb3_crossq_loco.callbacks.TargetEntropySchedule":
                {"start": -2.0, "end": -8.0, "start_step": 60, "end_step": 120}}
    config = tmp_path / "scheduled.yml"
    config.write_text(yaml.safe_dump({env_id: {"n_timesteps": 150, "target_entropy": -2.0, "callback": [schedule],
                                               "policy_kwargs": "dict(net_arch=[32, 32])"}}))
    scheduled = paper_sim.run(env_id, 0, 150, tmp_path / "scheduled", algo_overrides=overrides, config=config,
                              models=tmp_path / "models")
    assert scheduled["config_callback"] == [schedule]
    assert CrossQ.load(tmp_path / "models" / f"{env_id}_s0.zip").target_entropy == -8.0
    plain_config = tmp_path / "plain.yml"
    plain_config.write_text(yaml.safe_dump({env_id: {"n_timesteps": 150, "target_entropy": -2.0,
                                                     "policy_kwargs": "dict(net_arch=[32, 32])"}}))
    plain = paper_sim.run(env_id, 0, 150, tmp_path / "plain", algo_overrides=overrides, config=plain_config,
                          models=tmp_path / "plain_models")
    assert plain["config_callback"] is None
    assert CrossQ.load(tmp_path / "plain_models" / f"{env_id}_s0.zip").target_entropy == -2.0
    assert scheduled["mean_vx"] != plain["mean_vx"]  # the updates differ from step 61 on


def test_the_machine_is_read_from_the_first_processor_of_cpuinfo(tmp_path, load_benchmark):
    module = load_benchmark("paper_sim")
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
                       "model name\t: AMD EPYC 9B45\nflags\t\t: fpu avx512f\n\n"
                       "processor\t: 1\ncpu family\t: 25\nmodel\t\t: 17\nmodel name\t: another CPU\n")
    machine = module.machine_description(cpuinfo)
    assert (machine["cpu"], machine["cpu_family"], machine["cpu_model"]) == ("AMD EPYC 9B45", "26", "2")
    assert machine["torch"] == torch.__version__
    assert machine["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    label = module.machine_label(machine)
    assert label == f"AMD EPYC 9B45 (family 26, model 2; torch {machine['torch_cpu_capability']})"
    # no cpuinfo (not Linux): the CPU fields stay empty and the label says what it knows
    bare = module.machine_description(tmp_path / "missing")
    assert bare["cpu_family"] is None and bare["cpu_model"] is None and bare["torch"] == torch.__version__
    assert module.machine_label({"cpu": None, "torch_cpu_capability": None}) == "unknown CPU"
    assert module.machine_label(None) is None  # a run file from before machines were recorded


def test_packed_runs_give_the_same_report_and_a_file_wins_over_its_packed_line(tmp_path, load_benchmark):
    """``--pack``'s form, one gzipped JSON line per run, is read as the run files were; nothing is lost packing."""
    paper_sim = load_benchmark("paper_sim")
    (tmp_path / "runs").mkdir()
    runs = {f"{ENV}_s{seed}.json": {"env": ENV, "seed": seed, "mean_vx": 0.1 * seed} for seed in (0, 1, 2)}
    for name, run in runs.items():
        (tmp_path / "runs" / name).write_text(json.dumps(run))
    before = paper_sim.load_runs(tmp_path)
    packed = paper_sim.pack_runs(tmp_path)
    assert not (tmp_path / "runs").exists() and packed.name == "runs.jsonl.gz"
    assert paper_sim.load_runs(tmp_path) == before == {ENV: list(runs.values())}
    # a new run file beside the packed ones: it adds up, and a rerun of a packed seed replaces that seed
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / f"{ENV}_s1.json").write_text(json.dumps({"env": ENV, "seed": 1, "mean_vx": 9.0}))
    (tmp_path / "runs" / f"{ENV}_s3.json").write_text(json.dumps({"env": ENV, "seed": 3, "mean_vx": 0.3}))
    merged = paper_sim.load_runs(tmp_path)[ENV]
    assert [run["seed"] for run in merged] == [0, 1, 2, 3] and merged[1]["mean_vx"] == 9.0
    paper_sim.pack_runs(tmp_path)
    assert paper_sim.load_runs(tmp_path)[ENV] == merged
    assert len(paper_sim.read_packed(packed)) == 4
