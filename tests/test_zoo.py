"""The rl_zoo3 integration: configs that plain rl_zoo3 reads, our command line, sweeps across workers."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import sb3_contrib
import yaml
from helpers import postgres_server

import honeybadger_gym
from sb3_crossq_loco import CommandRelabelingReplayBuffer, CrossQ, zoo
from sb3_crossq_loco.configs import load_hyperparams

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "zoo_configs"
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}  # several processes on 2 cores: one thread each
TINY = ["-n", "300", "-params", "learning_starts:100", "--eval-freq", "-1", "--seed", "0"]


def run(args, cwd, timeout=300):
    result = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                            env=ENV, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def test_every_config_has_the_six_envs_and_the_papers_figures():
    for name in ("crossq", "sac", "droq", "redq", "aqe"):
        config = yaml.safe_load((CONFIGS / f"{name}.yml").read_text())
        for env_id in honeybadger_gym.SIM_ENV_IDS:
            entry = config[env_id]
            assert entry["n_timesteps"] == (50_000 if "TrackXY" in env_id else 20_000)
            env_kwargs = load_hyperparams(env_id, name)[1]  # the registered env's keywords under the entry's
            assert entry["gamma"] == 0.99 and env_kwargs.get("action_filter", "one_euro") == "one_euro"
            # the released experiments' reward x10 before the clip, for every env (results/sim_results.md)
            assert env_kwargs["reward_scale"] == 10
    crossq = yaml.safe_load((CONFIGS / "crossq.yml").read_text())
    assert crossq["HoneyBadger-TrackX-JTP-v0"]["learning_rate"] == 0.005
    assert crossq["HoneyBadger-TrackX-JTP-v0"]["batch_size"] == 128
    assert load_hyperparams("HoneyBadger-TrackXY-JTP-v0")[1]["curriculum"] is True
    assert "curriculum" not in load_hyperparams("HoneyBadger-TrackXY-CPG-v0")[1]
    sac = yaml.safe_load((CONFIGS / "sac.yml").read_text())
    assert sac["HoneyBadger-MaxX-CPG-v0"]["learning_rate"] == 0.003 and sac["HoneyBadger-MaxX-CPG-v0"][
        "batch_size"] == 256


def test_plain_rl_zoo3_trains_with_the_papers_config_and_sb3_contribs_crossq(tmp_path):
    run(["-m", "rl_zoo3.train", "--algo", "crossq", "--env", "HoneyBadger-TrackX-JTP-v0", "--gym-packages",
         "honeybadger_gym", "-conf", str(CONFIGS / "crossq_paper.yml"), "-f", "logs", *TINY], cwd=tmp_path)
    assert (tmp_path / "logs/crossq/HoneyBadger-TrackX-JTP-v0_1/HoneyBadger-TrackX-JTP-v0.zip").is_file()


def test_a_target_entropy_schedule_in_a_config_trains_through_plain_rl_zoo3(tmp_path):
    """The ``callback`` key of an entry (rl_zoo3's own) with sb3_crossq_loco's TargetEntropySchedule, read by plain
    rl_zoo3 training sb3_contrib's CrossQ: the target entropy ends where the schedule ends."""
    entry = yaml.safe_load((CONFIGS / "crossq_paper.yml").read_text())["HoneyBadger-TrackX-JTP-v0"]
    entry["callback"] = [{"sb3_crossq_loco.callbacks.TargetEntropySchedule":
                          {"start": -6.0, "end": -9.0, "start_step": 150, "end_step": 250}}]
    config = tmp_path / "scheduled.yml"
    config.write_text(yaml.safe_dump({"HoneyBadger-TrackX-JTP-v0": entry}))
    run(["-m", "rl_zoo3.train", "--algo", "crossq", "--env", "HoneyBadger-TrackX-JTP-v0", "--gym-packages",
         "honeybadger_gym", "-conf", str(config), "-f", "logs", *TINY], cwd=tmp_path)
    model = sb3_contrib.CrossQ.load(tmp_path / "logs/crossq/HoneyBadger-TrackX-JTP-v0_1/HoneyBadger-TrackX-JTP-v0.zip")
    assert model.target_entropy == -9.0  # the entry's -6 without the schedule


def test_a_config_that_names_our_replay_buffer_trains_through_our_command_line(tmp_path):
    """``crossq_relabel.yml`` names ``CommandRelabelingReplayBuffer`` (with mirroring) and the symmetric actor: rl_zoo3
    evaluates the name in its own namespace, where ``register()`` put it."""
    run(["-m", "sb3_crossq_loco.zoo", "train", "--env", "HoneyBadger-TrackXY-CPG-v0", "-conf", "crossq_relabel", *TINY,
         "--env-kwargs", "max_episode_steps:100"], cwd=tmp_path)
    model = CrossQ.load(tmp_path / "logs/crossq/HoneyBadger-TrackXY-CPG-v0_1/HoneyBadger-TrackXY-CPG-v0.zip")
    assert model.replay_buffer_class is CommandRelabelingReplayBuffer and model.actor.mirror is not None
    assert model.replay_buffer.mirror and model.replay_buffer.command_relabeling == 0.5


def test_our_command_line_trains_evaluates_plots_and_replays_a_video(tmp_path):
    # 100-step episodes, so that the 300 training steps finish episodes (the trot no longer falls by itself); MaxX-CPG,
    # whose recommended actor is the plain one: near the zero action it trots without falling
    result = run(["-m", "sb3_crossq_loco.zoo", "train", "--env", "HoneyBadger-MaxX-CPG-v0", *TINY,
                  "--env-kwargs", "max_episode_steps:100"], cwd=tmp_path)
    folder = tmp_path / "logs/crossq/HoneyBadger-MaxX-CPG-v0_1"
    model = CrossQ.load(folder / "HoneyBadger-MaxX-CPG-v0.zip")  # ours, not sb3_contrib's
    assert isinstance(model, CrossQ) and model.batch_size == 128
    summary = json.loads((folder / "evaluation.json").read_text())
    assert summary["env"] == "HoneyBadger-MaxX-CPG-v0" and summary["episodes"] == 3
    # --env-kwargs changed only its key: the config's reward scale and filter trained too, and the summary
    # evaluated in that env (100-step episodes)
    saved = yaml.load((folder / "HoneyBadger-MaxX-CPG-v0" / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(saved["env_kwargs"]) == {"reward_scale": 10, "max_episode_steps": 100}  # the registered env's scale
    # every eval episode ended at its 100th step, or by a fall before (the env's own length is 400 steps)
    ends = summary["early_ends"]
    assert all(end["steps"] < 100 for end in ends)
    if len(ends) < 3:
        full = summary["mean_episode_steps"] * 3 - sum(end["steps"] for end in ends)
        assert full == pytest.approx(100 * (3 - len(ends)))
    assert summary["tracking_error"] is None and summary["max_vx"] >= summary["mean_vx"]  # MaxX: no command
    assert summary["training_episodes"] >= 1
    assert (folder / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert '"falls"' in result.stdout and "100%" in result.stdout  # the summary and the progress bar
    video = tmp_path / "replay.gif"
    try:
        # in the env it trained in: its first episode ends the 400 steps asked for, at the 100-step limit or by a
        # fall before (a frame every 2 steps: at most 50 frames; the env's own 400-step limit would allow 200)
        replay = run(["-m", "sb3_crossq_loco.zoo", "enjoy", "--algo", "crossq", "--env", "HoneyBadger-MaxX-CPG-v0",
                      "-n", "400", "--video", str(video)], cwd=tmp_path)
    except AssertionError as error:
        if "rendering failed" in str(error):
            pytest.skip("no OpenGL context for offscreen rendering")
        raise
    frames = re.search(r"wrote (\d+) frames", replay.stdout)
    assert video.read_bytes()[:6] == b"GIF89a" and frames and 1 <= int(frames.group(1)) <= 50, replay.stdout


def test_the_baselines_are_registered_and_train_from_their_configs(tmp_path):
    zoo.register()
    from rl_zoo3 import utils

    from sb3_crossq_loco import AQE, REDQ, DroQ

    assert (utils.ALGOS["droq"], utils.ALGOS["redq"], utils.ALGOS["aqe"]) == (DroQ, REDQ, AQE)
    for name in ("droq", "redq", "aqe"):
        config = yaml.safe_load((CONFIGS / f"{name}.yml").read_text())
        assert set(honeybadger_gym.SIM_ENV_IDS) <= set(config)
    run(["-m", "sb3_crossq_loco.zoo", "train", "--algo", "droq", "--env", "HoneyBadger-TrackX-JTP-v0", "-n", "120",
         "-params", "learning_starts:100", "gradient_steps:2", "--eval-freq", "-1"], cwd=tmp_path)
    assert isinstance(DroQ.load(tmp_path / "logs/droq/HoneyBadger-TrackX-JTP-v0_1/HoneyBadger-TrackX-JTP-v0.zip"),
                      DroQ)


def _store_dict(tokens):
    """The keywords rl_zoo3's train parses from ``--env-kwargs`` tokens (its own StoreDict)."""
    import argparse

    from rl_zoo3.utils import StoreDict

    parser = argparse.ArgumentParser()
    parser.add_argument("--env-kwargs", nargs="+", action=StoreDict)
    return parser.parse_args(["--env-kwargs", *tokens]).env_kwargs


def _tokens(argv, flag):
    """The values of ``flag`` in ``argv``, up to the next option."""
    i = argv.index(flag) + 1
    end = next((k for k in range(i, len(argv)) if argv[k].startswith("-")), len(argv))
    return argv[i:end]


def test_env_kwargs_on_the_command_line_change_only_their_keys_and_reach_the_evaluation_env():
    env = ["--env", "HoneyBadger-TrackX-CPG-v0"]
    argv = zoo.with_defaults("train", [*env, "--env-kwargs", "max_episode_steps:100", "reward_scale:2", "-n", "5"])
    # the config's keywords the user did not give, then the user's
    assert _tokens(argv, "--env-kwargs") == ["max_episode_steps:100", "reward_scale:2"]
    assert argv[argv.index("--env-kwargs") + 3 : argv.index("--env-kwargs") + 5] == ["-n", "5"]
    parsed = _store_dict(_tokens(argv, "--env-kwargs"))
    assert parsed == {"reward_scale": 2, "max_episode_steps": 100}
    # the evaluation env gets the same keywords (rl_zoo3 alone would give it none of the config's)
    assert _store_dict(_tokens(argv, "--eval-env-kwargs")) == parsed
    # --flag=value, with more values after it, and argparse's abbreviations, read as the full option
    for given in (["--env-kwargs=velocity_source:'estimated'", "max_episode_steps:100"],
                  ["--env-kw", "velocity_source:'estimated'", "max_episode_steps:100"]):
        inline = zoo.with_defaults("train", [*env, *given])
        expected = {"reward_scale": 10, "velocity_source": "estimated",
                    "max_episode_steps": 100}
        assert _store_dict(_tokens(inline, "--env-kwargs")) == expected, inline
        assert _store_dict(_tokens(inline, "--eval-env-kwargs")) == expected
    with pytest.raises(SystemExit, match="give --env-kwargs once"):
        zoo.with_defaults("train", [*env, "--env-kwargs", "a:1", "--env-kwargs", "b:2"])
    # nothing added to the training's keywords without --env-kwargs, nor anything for an env the config lacks
    # (rl_zoo3 reports that itself)
    assert zoo.with_defaults("train", env).count("--env-kwargs") == 0
    assert zoo.with_defaults("train", ["--env", "Pendulum-v1", "--env-kwargs", "g:9.0"])[1:4] == [
        "Pendulum-v1", "--env-kwargs", "g:9.0"]
    assert "--eval-env-kwargs" not in zoo.with_defaults("train", ["--env", "Pendulum-v1"])
    # TrackXY-JTP trains with the curriculum; its evaluation env draws from the task's whole command range
    omni = zoo.with_defaults("train", ["--env", "HoneyBadger-TrackXY-JTP-v0"])
    evaluated = _store_dict(_tokens(omni, "--eval-env-kwargs"))
    assert evaluated == {"reward_scale": 10, "curriculum": False}
    assert "--env-kwargs" not in omni  # training: the config's, as rl_zoo3 reads it
    import gymnasium as gym

    assert gym.make("HoneyBadger-TrackXY-JTP-v0", **evaluated).unwrapped.core.task.curriculum is None
    assert gym.make("HoneyBadger-TrackXY-JTP-v0", curriculum=True).unwrapped.core.task.curriculum is not None
    # -params env_kwargs: rl_zoo3 trains with those instead of the entry's, so the evaluation env gets those too,
    # under either name of the option, abbreviated or inline
    for given in (["-params", "learning_starts:100", "env_kwargs:dict(reward_scale=3, curriculum=True)"],
                  ["-p", "env_kwargs:dict(reward_scale=3, curriculum=True)"],
                  ["--hyperparams=env_kwargs:dict(reward_scale=3, curriculum=True)", "gamma:0.9"]):
        params = zoo.with_defaults("train", ["--env", "HoneyBadger-TrackXY-JTP-v0", *given])
        assert _store_dict(_tokens(params, "--eval-env-kwargs")) == {"reward_scale": 3, "curriculum": False}, params
        assert "--env-kwargs" not in params
    with pytest.raises(SystemExit, match="env keywords given twice"):
        zoo.with_defaults("train", [*env, "-params", "env_kwargs:dict(reward_scale=3)", "--env-kwargs", "a:1"])
    with pytest.raises(SystemExit, match="give -params once"):
        zoo.with_defaults("train", [*env, "-params", "gamma:0.9", "--hyper", "learning_starts:10"])
    # hyperparameters without env keywords, or an expression rl_zoo3 will refuse itself: the config's, as before
    for given in (["-params", "gamma:0.9"], ["-params", "env_kwargs:dict(reward_scale="]):
        assert _store_dict(_tokens(zoo.with_defaults("train", [*env, *given]), "--eval-env-kwargs")) == {
            "reward_scale": 10}
    # the user's own evaluation keywords are left alone, abbreviated too
    for flag in ("--eval-env-kwargs", "--eval-env"):
        own = zoo.with_defaults("train", ["--env", "HoneyBadger-TrackXY-JTP-v0", flag, "reward_scale:1"])
        assert own.count("--eval-env-kwargs") == 1 and _tokens(own, "--eval-env-kwargs") == ["reward_scale:1"]


def test_config_keywords_that_are_no_python_literal_and_configs_that_are_no_yaml(tmp_path, capsys):
    env_id = "HoneyBadger-TrackX-CPG-v0"
    odd = tmp_path / "odd.yml"
    odd.write_text(f"{env_id}:\n  env_kwargs:\n    reward_scale: .inf\n    since: 2026-12-18\n")
    with pytest.raises(SystemExit, match=r"since=datetime.date\(2026, 12, 18\) cannot be written"):
        zoo.with_defaults("train", ["--env", env_id, "-conf", str(odd), "--env-kwargs", "reward_scale:2"])
    # the user overriding it needs no literal of it; an infinite float is written so that it evaluates back
    fine = zoo.with_defaults("train", ["--env", env_id, "-conf", str(odd), "--env-kwargs", "since:None"])
    assert _store_dict(_tokens(fine, "--env-kwargs")) == {"reward_scale": float("inf"), "since": None}
    # without --env-kwargs, rl_zoo3 reads the config itself: training is as before, with a note
    plain = zoo.with_defaults("train", ["--env", env_id, "-conf", str(odd)])
    assert "--eval-env-kwargs" not in plain and "cannot be written" in capsys.readouterr().err
    # a Python config (rl_zoo3 takes those): left to rl_zoo3
    py = tmp_path / "hyperparams.py"
    py.write_text(f"hyperparams = {{'{env_id}': {{'env_kwargs': {{'reward_scale': 3}}}}}}\n")
    argv = ["--env", env_id, "-conf", str(py), "--env-kwargs", "max_episode_steps:100"]
    assert _tokens(zoo.with_defaults("train", argv), "--env-kwargs") == ["max_episode_steps:100"]


def test_defaults_are_added_only_where_missing():
    argv = zoo.with_defaults("train", ["--env", "HoneyBadger-TrackX-JTP-v0"])
    assert argv[argv.index("--algo") + 1] == "crossq" and "--progress" in argv
    assert argv[argv.index("-conf") + 1].endswith("crossq.yml") and "honeybadger_gym" in argv
    mine = zoo.with_defaults("train", ["--algo", "sac", "-conf", "my.yml", "--env", "X", "-optimize"])
    assert mine.count("-conf") == 1 and mine[mine.index("-conf") + 1] == "my.yml" and "--progress" not in mine
    with pytest.raises(SystemExit, match="no zoo config"):
        zoo.with_defaults("train", ["--algo", "ppo", "--env", "X"])
    from sb3_crossq_loco.configs import ZOO_CONFIGS

    # a shipped config's name stands for its file, with either spelling of the flag; a wrong name lists them
    for flags in (["-conf", "crossq_mirror"], ["--conf-file=crossq_mirror"]):
        named = zoo.with_defaults("train", ["--env", "X", *flags])
        resolved = str(ZOO_CONFIGS / "crossq_mirror.yml")
        assert resolved in named or f"--conf-file={resolved}" in named
        assert not {"crossq_mirror", "--conf-file=crossq_mirror"} & set(named)
    with pytest.raises(SystemExit, match=r"crossq_mirorr\.yml does not exist.*'crossq_mirror'"):
        zoo.with_defaults("train", ["--env", "X", "-conf", "crossq_mirorr"])


def test_crossq_sampler_gives_valid_constructor_keywords():
    zoo.register()
    from rl_zoo3 import hyperparams_opt, utils

    assert utils.ALGOS["crossq"] is CrossQ and hyperparams_opt.HYPERPARAMS_SAMPLER["crossq"] is zoo.sample_crossq_params
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(5):
        params = zoo.sample_crossq_params(study.ask(), 12, 1, {})
        assert 0.95 < params["gamma"] < 1 and params["batch_size"] in (64, 128, 256)
        model = CrossQ("MlpPolicy", "Pendulum-v1", **params)
        assert model.policy_delay == params["policy_delay"]


def _two_workers(tmp_path, storage):
    """Two ``-optimize`` workers, one trial each, on one study at ``storage``; both must finish."""
    args = ["-m", "sb3_crossq_loco.zoo", "train", "--env", "HoneyBadger-TrackX-JTP-v0", "-optimize",
            "--n-trials", "1", "--n-jobs", "1", "--sampler", "random", "--pruner", "none", "--n-evaluations", "1",
            "--eval-episodes", "1", "--storage", str(storage), "--study-name", "shared", "-n", "150",
            "-params", "learning_starts:50"]
    workers = [subprocess.Popen([sys.executable, *args, "-f", f"logs{i}", "--seed", str(i)], cwd=tmp_path,
                                env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
               for i in range(2)]
    outputs = [w.communicate(timeout=600)[0] for w in workers]
    assert all(w.returncode == 0 for w in workers), "\n".join(o[-2000:] for o in outputs)


def _two_complete_trials(study):
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2, [t.state for t in study.trials]  # one trial from each worker, one study
    assert len({t.params["learning_rate"] for t in complete}) == 2


def test_two_workers_share_one_study_through_a_journal_storage(tmp_path):
    storage = tmp_path / "study.log"
    _two_workers(tmp_path, storage)
    _two_complete_trials(optuna.load_study(study_name="shared", storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(storage)))))


@pytest.fixture
def postgres_url():
    """A PostgreSQL server of the test's own on 127.0.0.1, empty (psycopg from the tests extra)."""
    url, stop = postgres_server()
    try:
        yield url
    finally:
        stop()


def test_two_workers_share_one_study_through_a_postgresql_url(tmp_path, postgres_url):
    """The docs' sweep across machines: a database URL as the storage."""
    _two_workers(tmp_path, postgres_url)
    _two_complete_trials(optuna.load_study(study_name="shared", storage=postgres_url))


def test_workers_that_open_an_empty_database_at_once_all_get_its_tables(postgres_url):
    """Optuna's schema is created by whichever worker comes first; the others, racing it, try again instead of
    failing on a duplicate key."""
    import threading

    barrier, errors = threading.Barrier(6), []

    def open_storage():
        barrier.wait()
        try:
            zoo.prepare_storage(postgres_url)
        except Exception as error:  # noqa: BLE001 (collected for the assertion)
            errors.append(error)

    threads = [threading.Thread(target=open_storage) for _ in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    assert optuna.storages.RDBStorage(postgres_url).get_all_studies() == []  # the tables are there, and empty


@pytest.mark.parametrize("name", ["droq", "redq", "aqe"])
def test_baseline_samplers_give_the_algorithms_their_defining_settings(name):
    """``-optimize --algo droq|redq|aqe`` works: each sampler's keywords build the algorithm with what defines it
    (DroQ: 2 layer-normalised critics with the sampled dropout; REDQ: the sampled ensemble and target subset; AQE:
    the sampled share of the highest target values dropped), and the converter rl_zoo3 uses to load a study's
    best trial gives the same keywords from the stored values."""
    zoo.register()
    from rl_zoo3 import hyperparams_opt, utils

    assert hyperparams_opt.HYPERPARAMS_SAMPLER[name] is zoo.SAMPLERS[name]
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(4):
        trial = study.ask()
        params = zoo.SAMPLERS[name](trial, 1, 1, {})
        assert zoo.CONVERTERS[name](trial.params) == params
        assert params["gamma"] == 1.0 - trial.params["one_minus_gamma"] and params["train_freq"] == 1
        model = utils.ALGOS[name]("MlpPolicy", "Pendulum-v1", **params)
        critic = model.policy.critic
        assert model.gradient_steps == trial.params["gradient_steps"] and model.tau == trial.params["tau"]
        if name == "droq":
            assert critic.n_critics == 2 and critic.layer_norm and critic.dropout_rate == trial.params["dropout_rate"]
        elif name == "redq":
            assert critic.n_critics == trial.params["n_critics"]
            assert model.n_target_critics == trial.params["n_target_critics"]
        else:
            values = trial.params["n_critics"] * trial.params["n_heads"]
            assert (critic.n_critics, critic.n_heads) == (trial.params["n_critics"], trial.params["n_heads"])
            assert model.n_dropped == int(trial.params["drop_fraction"] * values + 0.5) < values
    fixed = optuna.trial.FixedTrial({"learning_rate": 3e-4, "batch_size": 256, "one_minus_gamma": 0.01, "tau": 0.005,
                                     "gradient_steps": 5, "net_arch": "medium", "n_critics": 5, "n_heads": 1,
                                     "drop_fraction": 0.1})
    if name == "aqe":
        assert zoo.sample_aqe_params(fixed, 1, 1, {})["n_dropped"] == 1  # 0.1 of 5 values: half a value, rounded up


def test_the_summary_after_training_evaluates_without_the_curriculum(tmp_path, monkeypatch):
    """TrackXY-JTP trains with the curriculum; the summary's evaluation sets its own commands, so it leaves it out."""
    import gymnasium as gym

    from sb3_crossq_loco import evaluation

    env_id = "HoneyBadger-TrackXY-JTP-v0"
    folder = tmp_path / "logs" / "crossq" / f"{env_id}_1"
    folder.mkdir(parents=True)
    CrossQ("MlpPolicy", gym.make(env_id), seed=0).save(folder / f"{env_id}.zip")
    seen = {}

    def fake_evaluation(model, env, episodes, seed, env_kwargs):
        seen.update(env_kwargs=env_kwargs, episodes=episodes, model=type(model))
        return {"env": env}

    monkeypatch.setattr(evaluation, "evaluate_locomotion", fake_evaluation)
    zoo.register()
    summary = zoo.summarise_run(["--algo", "crossq", "--env", env_id, "-conf", str(CONFIGS / "crossq.yml"),
                                 "-f", str(tmp_path / "logs")])
    config = load_hyperparams(env_id)[1]
    assert config["curriculum"] is True
    assert seen["env_kwargs"] == {**config, "curriculum": False}
    assert seen["model"] is CrossQ and seen["episodes"] == 3
    assert summary["training_episodes"] == 0 and json.loads((folder / "evaluation.json").read_text())["env"] == env_id


def test_a_run_is_replayed_and_evaluated_in_the_env_it_trained_in(tmp_path):
    from collections import OrderedDict

    env_id = "HoneyBadger-TrackXY-JTP-v0"
    run_folder = tmp_path / f"{env_id}_1"
    (run_folder / env_id).mkdir(parents=True)
    trained = {"action_filter": "none", "reward_scale": 10, "curriculum": True, "observation_noise": "robot"}
    with open(run_folder / env_id / "config.yml", "w") as f:  # as rl_zoo3 saves it
        yaml.dump(OrderedDict([("env_kwargs", trained), ("n_timesteps", 300)]), f)
    assert zoo.trained_env_kwargs(run_folder, env_id) == {"action_filter": "none", "reward_scale": 10,
                                                          "observation_noise": "robot", "curriculum": False}
    # the command line's, when rl_zoo3 saved some (an entry without env_kwargs keeps them out of config.yml)
    with open(run_folder / env_id / "args.yml", "w") as f:
        yaml.dump(OrderedDict([("env", env_id), ("env_kwargs", {"reward_scale": 4, "curriculum": True})]), f)
    assert zoo.trained_env_kwargs(run_folder, env_id) == {"reward_scale": 4, "curriculum": False}
    with open(run_folder / env_id / "args.yml", "w") as f:  # none given: config.yml's
        yaml.dump(OrderedDict([("env", env_id), ("env_kwargs", None)]), f)
    assert zoo.trained_env_kwargs(run_folder, env_id)["observation_noise"] == "robot"
    # a run that saved none: the config's, without the curriculum
    config = load_hyperparams(env_id)[1]
    assert zoo.trained_env_kwargs(tmp_path / "none", env_id) == {**config, "curriculum": False}
    assert zoo.trained_env_kwargs(tmp_path / "none", "Pendulum-v1") == {}  # no entry, no keywords
    # enjoy --video replays there, its own --env-kwargs over them key by key, read as rl_zoo3 reads them:
    # abbreviated, or inline
    env = ["--algo", "crossq", "--env", env_id]
    for given in (["--env-kwargs", "reward_scale:2", "max_episode_steps:50"],
                  ["--env-kw", "reward_scale:2", "max_episode_steps:50", "-n", "10"],
                  ["--env-kwargs=reward_scale:2", "max_episode_steps:50"]):
        assert zoo.replay_env_kwargs([*env, *given], run_folder, env_id, "crossq") == {
            "action_filter": "none", "reward_scale": 2, "observation_noise": "robot", "max_episode_steps": 50,
            "curriculum": False}, given
    assert zoo.replay_env_kwargs(env, run_folder, env_id, "crossq")["reward_scale"] == 10
    with pytest.raises(SystemExit, match="give --env-kwargs once"):
        zoo.replay_env_kwargs([*env, "--env-kw", "a:1", "--env-kwargs", "b:2"], run_folder, env_id, "crossq")
