"""The one reader of the rl_zoo3 config files (``sb3_crossq_loco.configs``)."""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C
from sb3_crossq_loco import CommandRelabelingReplayBuffer, CrossQ, MirrorReplayBuffer, TensorReplayBuffer
from sb3_crossq_loco.callbacks import LocomotionMetricsCallback, TargetEntropySchedule
from sb3_crossq_loco.configs import (
    ZOO_CONFIGS,
    config_path,
    entry_callbacks,
    json_keywords,
    load_callbacks,
    load_hyperparams,
    merge_env_kwargs,
    read_config,
    split_entry,
)
from sb3_crossq_loco.evaluation import config_evaluation_env_kwargs


def test_each_env_entry_splits_into_algorithm_env_and_length():
    kwargs, env_kwargs, steps = load_hyperparams("HoneyBadger-TrackX-JTP-v0")
    assert steps == 20_000
    assert env_kwargs == {"reward_scale": 10}  # the registered env's: the entry adds none
    assert kwargs["learning_rate"] == 0.005 and kwargs["batch_size"] == 128
    assert kwargs["policy_kwargs"] == {"net_arch": {"pi": [256, 256], "qf": [256, 256]}, "symmetric_actor": True}
    # rl_zoo3's own keys are not constructor arguments
    assert not {"n_timesteps", "policy", "env_kwargs", "monitor_kwargs"} & set(kwargs)
    assert "target_entropy" not in kwargs


def test_merged_entries_carry_the_release_figures_and_their_own_length():
    maxx, _, maxx_steps = load_hyperparams("HoneyBadger-MaxX-JTP-v0")
    omni, omni_env, omni_steps = load_hyperparams("HoneyBadger-TrackXY-CPG-v0")
    for kwargs in (maxx, omni):
        assert kwargs["target_entropy"] == -6.0
        assert kwargs["policy_kwargs"]["renorm_warmup_steps"] == 1000
    assert (maxx_steps, omni_steps) == (20_000, 50_000)
    jtp_omni, jtp_omni_env, _ = load_hyperparams("HoneyBadger-TrackXY-JTP-v0")
    assert jtp_omni["target_entropy"] == -6.0 and jtp_omni["policy_kwargs"]["renorm_warmup_steps"] == 1000
    assert jtp_omni_env["curriculum"] is True and "curriculum" not in omni_env


def test_a_real_robot_id_takes_its_simulated_envs_entry_and_overrides_win():
    sim = load_hyperparams("HoneyBadger-TrackX-CPG-v0")
    real = load_hyperparams("HoneyBadger-Real-TrackX-CPG-v0", overrides={"learning_starts": 200})
    assert real[0] == {**sim[0], "learning_starts": 200}
    assert real[1:] == sim[1:]
    with pytest.raises(KeyError, match="HoneyBadger-Nowhere-v0"):
        load_hyperparams("HoneyBadger-Nowhere-v0")


def test_every_algorithm_has_its_file_and_a_wrong_name_lists_them():
    assert config_path("droq") == ZOO_CONFIGS / "droq.yml"
    with pytest.raises(FileNotFoundError, match=r"crosq\.yml.*'crossq'"):
        read_config("crosq")


def test_keywords_on_the_command_line_must_be_a_json_object():
    assert json_keywords('{"action_filter": "none", "action_filter_kwargs": {"mincutoff": 5.0}}') == {
        "action_filter": "none", "action_filter_kwargs": {"mincutoff": 5.0}}
    with pytest.raises(argparse.ArgumentTypeError, match=r"not JSON .*\{noise\}"):
        json_keywords("{noise}")
    with pytest.raises(argparse.ArgumentTypeError, match="must be a JSON object"):
        json_keywords('["action_filter", "none"]')
    parser = argparse.ArgumentParser(prog="demo")
    parser.add_argument("--env-kwargs", type=json_keywords, default={})
    with pytest.raises(SystemExit):
        parser.parse_args(["--env-kwargs", "3"])


def test_counts_become_ints_and_the_policy_expression_cannot_reach_builtins(tmp_path: Path):
    kwargs, _, steps = split_entry({"n_timesteps": 3e4, "buffer_size": 1e6, "policy_kwargs": "dict(n_critics=3)"})
    assert (kwargs["buffer_size"], steps) == (1_000_000, 30_000)
    assert isinstance(kwargs["buffer_size"], int) and kwargs["policy_kwargs"] == {"n_critics": 3}
    with pytest.raises(ValueError, match=r"policy_kwargs: .* is not a Python literal: Call is not allowed"):
        split_entry({"policy_kwargs": "dict(x=__import__('os').getcwd())"})
    with pytest.raises(ValueError, match="Attribute is not allowed"):  # no reaching through an object's attributes
        split_entry({"policy_kwargs": "dict(x=().__class__.__base__)"})
    with pytest.raises(ValueError, match="is not a Python value .*unhashable"):  # a usage error, not a TypeError
        split_entry({"policy_kwargs": "{[1]: 2}"})
    kwargs, _, _ = split_entry({"policy_kwargs": "dict(net_arch=dict(pi=[64], qf=[64]), activation_fn=nn.ReLU)"})
    assert kwargs["policy_kwargs"] == {"net_arch": {"pi": [64], "qf": [64]}, "activation_fn": th.nn.ReLU}
    listed = tmp_path / "list.yml"
    listed.write_text("- a\n- b\n")
    with pytest.raises(ValueError, match="holds no env entries"):
        read_config(listed)


def _entries(config):
    """Each entry of a config as the algorithm gets it: ``(algorithm_kwargs, env_kwargs, n_timesteps)``."""
    return {env_id: split_entry(entry) for env_id, entry in read_config(config).items()}


def _with_policy_keys(kwargs, **keys):
    return {**kwargs, "policy_kwargs": {**kwargs["policy_kwargs"], **keys}}


def _without_symmetry(entries):
    """``crossq.yml``'s entries with the TrackX entries' symmetric actor and mirrored replay taken out: the entries the
    mirror and symmetric configs were derived from."""
    plain = {}
    for env_id, (kwargs, env_kwargs, steps) in entries.items():
        kwargs = {key: value for key, value in kwargs.items() if key != "replay_buffer_class"}
        kwargs["policy_kwargs"] = {k: v for k, v in kwargs["policy_kwargs"].items() if k != "symmetric_actor"}
        plain[env_id] = (kwargs, env_kwargs, steps)
    return plain


def test_the_recommended_trackx_entries_are_the_symmetric_configs_and_no_other_entry_is():
    shipped, symmetric = _entries("crossq"), _entries("crossq_symmetric")
    for env_id, (kwargs, _, _) in shipped.items():
        is_trackx = env_id.startswith("HoneyBadger-TrackX-")
        assert kwargs["policy_kwargs"].get("symmetric_actor", False) is is_trackx, env_id
        if is_trackx:
            assert shipped[env_id] == symmetric[env_id], env_id
    assert shipped["HoneyBadger-TrackX-CPG-v0"][0]["replay_buffer_class"] is MirrorReplayBuffer
    assert "replay_buffer_class" not in shipped["HoneyBadger-TrackX-JTP-v0"][0]


def test_the_mirror_config_is_the_papers_with_mirrored_replay_and_nothing_else():
    """``crossq_mirror.yml`` repeats ``crossq.yml``'s entries (rl_zoo3 reads one file): each must stay the same entry
    with ``replay_buffer_class: MirrorReplayBuffer`` added, so a change to one file that misses the other fails
    here."""
    paper, mirror = _without_symmetry(_entries("crossq")), _entries("crossq_mirror")
    assert {"HoneyBadger-TrackX-CPG-v0", "HoneyBadger-MaxX-CPG-v0", "HoneyBadger-TrackXY-CPG-v0",
            "HoneyBadger-TrackXY-JTP-v0"} <= set(mirror) <= set(paper)
    assert "HoneyBadger-TrackX-JTP-v0" not in mirror  # two of four seeds stood still with it
    for env_id, (kwargs, env_kwargs, steps) in mirror.items():
        assert kwargs == {**paper[env_id][0], "replay_buffer_class": MirrorReplayBuffer}, env_id
        assert (env_kwargs, steps) == paper[env_id][1:], env_id
    kwargs, env_kwargs, steps = load_hyperparams("HoneyBadger-TrackXY-CPG-v0", "crossq_mirror")
    assert kwargs["replay_buffer_class"] is MirrorReplayBuffer and steps == 50_000 and env_kwargs["reward_scale"] == 10


def test_the_symmetric_config_is_the_papers_with_the_symmetric_actor_and_the_mirrors_replay():
    """``crossq_symmetric.yml``: ``crossq.yml``'s entry with ``symmetric_actor=True`` in its policy keywords, and for
    the CPG envs mirrored replay too (``crossq_mirror.yml``'s entry); not for MaxX-JTP, where it did not help."""
    paper, mirror = _without_symmetry(_entries("crossq")), _entries("crossq_mirror")
    symmetric = _entries("crossq_symmetric")
    assert {"HoneyBadger-TrackX-JTP-v0", "HoneyBadger-TrackX-CPG-v0", "HoneyBadger-MaxX-CPG-v0",
            "HoneyBadger-TrackXY-CPG-v0"} <= set(symmetric) <= set(paper)
    assert "HoneyBadger-MaxX-JTP-v0" not in symmetric
    for env_id, (kwargs, env_kwargs, steps) in symmetric.items():
        base = mirror[env_id] if "CPG" in env_id else paper[env_id]
        assert kwargs == _with_policy_keys(base[0], symmetric_actor=True), env_id
        assert (env_kwargs, steps) == base[1:], env_id
    kwargs, env_kwargs, steps = load_hyperparams("HoneyBadger-TrackX-JTP-v0", "crossq_symmetric")
    assert "replay_buffer_class" not in kwargs and steps == 20_000
    model = CrossQ("MlpPolicy", gym.make("HoneyBadger-TrackX-JTP-v0", **env_kwargs), **kwargs)
    assert model.actor.mirror is not None and type(model.replay_buffer) is TensorReplayBuffer


def test_the_relabel_config_is_the_symmetric_one_with_relabelled_commands_and_the_wider_sideways_box():
    """``crossq_relabel.yml``: ``crossq_symmetric.yml``'s TrackXY-CPG entry with command relabelling (a share of 0.5,
    mirrored too) and the CPG's sideways box at +-0.09 m, and nothing else; the model and the env built from it have
    both."""
    env_id = "HoneyBadger-TrackXY-CPG-v0"
    symmetric, relabel = _entries("crossq_symmetric"), _entries("crossq_relabel")
    assert set(relabel) == {env_id}
    (base, base_env, base_steps), (kwargs, env_kwargs, steps) = symmetric[env_id], relabel[env_id]
    assert kwargs == {**base, "replay_buffer_class": CommandRelabelingReplayBuffer,
                      "replay_buffer_kwargs": {"command_relabeling": 0.5, "mirror": True}}
    assert env_kwargs == {**base_env, "cpg_offset_bound": [0.12, 0.09, 0.02]} and steps == base_steps == 50_000
    env = gym.make(env_id, **env_kwargs)
    np.testing.assert_allclose(env.unwrapped.core.controller.bound, [0.12, 0.09, 0.02])
    model = CrossQ("MlpPolicy", env, **{**kwargs, "learning_starts": 10})
    buffer = model.replay_buffer
    assert buffer.relabel_spec is env.unwrapped.command_relabeling and buffer.mirror and model.actor.mirror is not None


@pytest.mark.parametrize(("name", "message"), [("NoSuchBuffer", "no replay buffer class"),
                                               ("collections.OrderedDict", "no replay buffer class")])
def test_a_replay_buffer_class_that_is_none_is_refused_by_name(name, message):
    with pytest.raises(ValueError, match=f"{name!r} is {message}"):
        split_entry({"replay_buffer_class": name})


SCHEDULE = "sb3_crossq_loco.callbacks.TargetEntropySchedule"


def test_an_entrys_callbacks_are_built_in_each_of_rl_zoo3s_forms():
    figures = {"start": -6.0, "end": -24.0, "start_step": 10_000, "end_step": 20_000}
    assert entry_callbacks({"n_timesteps": 100}) == [] and entry_callbacks({"callback": None}) == []
    (bare,) = entry_callbacks({"callback": "sb3_crossq_loco.callbacks.LocomotionMetricsCallback"})
    assert isinstance(bare, LocomotionMetricsCallback)
    entry = {"callback": [{SCHEDULE: figures}, "sb3_crossq_loco.callbacks.LocomotionMetricsCallback"]}
    schedule, metrics = entry_callbacks(entry)
    assert isinstance(schedule, TargetEntropySchedule) and isinstance(metrics, LocomotionMetricsCallback)
    assert (schedule.start, schedule.end, schedule.start_step, schedule.end_step) == (-6.0, -24.0, 10_000, 20_000)
    again, _ = entry_callbacks(entry)
    assert again is not schedule  # new instances for each run (a callback holds its model)


@pytest.mark.parametrize(("callback", "named"), [
    ("sb3_crossq_loco.callbacks.NoSuchCallback", "NoSuchCallback"),
    ("no_such_module.Callback", "no_such_module"),
    ([{SCHEDULE: {"start": -6.0}}], "end_step"),
    ("TargetEntropySchedule", "module path"),
    ("collections.OrderedDict", "OrderedDict, which is no SB3 BaseCallback"),
    ([{SCHEDULE: {"start": -6.0, "end": -24.0, "start_step": 5, "end_step": 5}}], "end_step"),
])
def test_a_callback_that_cannot_be_built_is_named(callback, named):
    with pytest.raises(ValueError, match=named):
        entry_callbacks({"callback": callback})


def test_only_maxx_jtp_lowers_its_target_entropy_late_in_the_shipped_config_and_the_experiments_are_it():
    config = read_config("crossq")
    for env_id in config:
        assert (load_callbacks(env_id) != []) == (env_id == "HoneyBadger-MaxX-JTP-v0"), env_id
    (schedule,) = load_callbacks("HoneyBadger-MaxX-JTP-v0")
    assert (schedule.start, schedule.end, schedule.start_step, schedule.end_step) == (-6.0, -15.0, 10_000, 20_000)
    assert load_hyperparams("HoneyBadger-MaxX-JTP-v0")[0]["target_entropy"] == schedule.start  # no jump at step 0
    # the experiments' files: the shipped entry with their schedule (the table's runs were made from the -15 one)
    experiments = Path(__file__).resolve().parents[1] / "results" / "studies" / "configs"
    for name, end in (("crossq_entropy_late.yml", -24.0), ("crossq_entropy_late-15.yml", -15.0)):
        (theirs,) = load_callbacks("HoneyBadger-MaxX-JTP-v0", experiments / name)
        assert (theirs.start, theirs.end, theirs.start_step, theirs.end_step) == (-6.0, end, 10_000, 20_000)
        # the same entry (the filter's start, which the table's runs took as an env override, is now the registered
        # env's), written out in full
        kwargs, env_kwargs, steps = load_hyperparams("HoneyBadger-MaxX-JTP-v0", experiments / name)
        shipped, shipped_env, shipped_steps = load_hyperparams("HoneyBadger-MaxX-JTP-v0")
        assert (kwargs, steps) == (shipped, shipped_steps)
        assert env_kwargs == {**shipped_env, "action_filter": "one_euro"}  # the env class's default filter
    assert load_callbacks("HoneyBadger-MaxX-JTP-v0", overrides={"callback": None}) == []


def test_only_maxx_jtp_starts_its_action_filter_at_zero_in_the_shipped_config():
    config = read_config("crossq")
    for env_id in config:
        start = load_hyperparams(env_id)[1].get("action_filter_kwargs", {}).get("start", "first")
        assert start == ("zero" if env_id == "HoneyBadger-MaxX-JTP-v0" else "first"), env_id
    # and the env gets it: the first action after a reset reaches half of its offset
    env = gym.make("HoneyBadger-MaxX-JTP-v0", **load_hyperparams("HoneyBadger-MaxX-JTP-v0")[1]).unwrapped
    env.reset(seed=0)
    np.testing.assert_allclose(env.core.joint_targets(np.ones(12)) - C.NOMINAL_JOINT_POS,
                               0.496 * np.tile(C.JTP_ACTION_SCALE, 4), atol=1e-3)
    env.close()


def test_env_overrides_merge_dict_keywords_key_by_key_and_replace_the_others():
    config = {"action_filter": "one_euro", "action_filter_kwargs": {"start": "zero"}, "reward_scale": 10}
    merged = merge_env_kwargs(config, {"action_filter_kwargs": {"beta": 0.05}, "reward_scale": 1, "curriculum": True})
    assert merged == {"action_filter": "one_euro", "action_filter_kwargs": {"start": "zero", "beta": 0.05},
                      "reward_scale": 1, "curriculum": True}
    assert config == {"action_filter": "one_euro", "action_filter_kwargs": {"start": "zero"}, "reward_scale": 10}
    assert merge_env_kwargs(config, {"action_filter_kwargs": None})["action_filter_kwargs"] is None  # replaced
    assert merge_env_kwargs(config, None) == config


@pytest.mark.parametrize(("overrides", "start", "filter_name"), [
    ({"action_filter": "none"}, "zero", "NoFilter"),  # paper_sim's help example: the filter off, its start kept
    ({"action_filter_kwargs": {"beta": 0.05}}, "zero", "OneEuroFilter"),  # a figure changed, the start kept
    ({"action_filter_kwargs": {"start": "first"}}, "first", "OneEuroFilter"),
])
def test_maxx_jtp_takes_filter_overrides_over_its_entry(overrides, start, filter_name):
    env = gym.make("HoneyBadger-MaxX-JTP-v0", **config_evaluation_env_kwargs("HoneyBadger-MaxX-JTP-v0",
                                                                             overrides=overrides)).unwrapped
    filt = env.core.controller.filter
    assert (type(filt).__name__, filt.start) == (filter_name, start)
    if "beta" in overrides.get("action_filter_kwargs", {}):
        assert filt.beta == 0.05
    env.close()
