"""The bare call is the recommended setting: ``CrossQ("MlpPolicy", gym.make(env_id))`` takes what it is not given from
``zoo_configs/crossq.yml``'s entry for the env, and ``gym.make(env_id)`` the entry's env figures."""

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.callbacks import CallbackList

import honeybadger_gym
from honeybadger_gym import constants as C
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.callbacks import TargetEntropySchedule
from sb3_crossq_loco.configs import load_callbacks, load_hyperparams, merge_env_kwargs, read_config
from sb3_crossq_loco.crossq.recommended import env_id_of, recommended_keywords, with_config_callbacks
from sb3_crossq_loco.zoo import with_defaults

SIM_IDS = honeybadger_gym.SIM_ENV_IDS


def _settings(model: CrossQ) -> dict:
    """What a model was built with, of the keys a config entry sets."""
    return {
        "learning_rate": model.learning_rate, "batch_size": model.batch_size, "buffer_size": model.buffer_size,
        "learning_starts": model.learning_starts, "gamma": model.gamma, "policy_delay": model.policy_delay,
        "target_entropy": float(model.target_entropy), "ent_coef": model.ent_coef,
        "policy_kwargs": {k: v for k, v in model.policy_kwargs.items() if k not in ("use_sde", "mirror_maps")},
        "replay_buffer_class": type(model.replay_buffer), "train_freq": model.train_freq.frequency,
        "gradient_steps": model.gradient_steps,
    }


def _env_figures(env: gym.Env) -> tuple:
    core = env.unwrapped.core
    filt = core.controller.filter
    return (core.reward_scale, type(filt).__name__, getattr(filt, "start", None),
            core.task.curriculum is not None, env.spec.max_episode_steps)


@pytest.mark.parametrize("env_id", SIM_IDS)
def test_the_bare_call_builds_what_the_shipped_config_builds(env_id):
    kwargs, env_kwargs, _ = load_hyperparams(env_id)
    bare_env, config_env = gym.make(env_id), gym.make(env_id, **env_kwargs)
    assert _env_figures(bare_env) == _env_figures(config_env)
    bare = CrossQ("MlpPolicy", bare_env)
    config = CrossQ("MlpPolicy", config_env, defaults_from=None, **kwargs)
    assert _settings(bare) == _settings(config)
    assert bare.config_entry == env_id and "policy_delay" in bare.config_defaults
    assert bare.policy_delay == 1  # the release's, not the library's 3
    assert bare.config_callback == read_config("crossq")[env_id].get("callback")
    assert (bare.actor.mirror is None) == (config.actor.mirror is None)
    bare_env.close()
    config_env.close()


def test_the_registered_envs_carry_the_releases_reward_scale_and_their_own_figures():
    expected = {"HoneyBadger-MaxX-JTP-v0": ("zero", False), "HoneyBadger-TrackXY-JTP-v0": ("first", True)}
    for env_id in SIM_IDS:
        env = gym.make(env_id)
        reward_scale, filter_name, start, curriculum, _ = _env_figures(env)
        assert reward_scale == C.REGISTERED_REWARD_SCALE == 10.0
        assert filter_name == "OneEuroFilter"
        assert (start, curriculum) == expected.get(env_id, ("first", False)), env_id
        env.close()
        real = gym.spec(env_id.replace("HoneyBadger-", "HoneyBadger-Real-"))
        assert real.kwargs == gym.spec(env_id).kwargs  # the robot's env is made with the same figures
    # a keyword given to gym.make replaces the registered one
    assert gym.make("HoneyBadger-TrackX-JTP-v0", reward_scale=1.0).unwrapped.core.reward_scale == 1.0
    # and a config's override of one filter figure keeps the registered start (merged key by key)
    env_kwargs = merge_env_kwargs(load_hyperparams("HoneyBadger-MaxX-JTP-v0")[1],
                                  {"action_filter_kwargs": {"beta": 0.2}})
    assert env_kwargs["action_filter_kwargs"] == {"start": "zero", "beta": 0.2}


def test_the_bare_call_trains_exactly_as_the_config_does():
    """The same seed, the same updates: the bare model's parameters after 150 updates are the config-built one's."""
    env_id = "HoneyBadger-TrackX-JTP-v0"
    kwargs, env_kwargs, _ = load_hyperparams(env_id)
    models = []
    for model_kwargs, make_kwargs in (({}, {}), ({**kwargs, "defaults_from": None}, env_kwargs)):
        model = CrossQ("MlpPolicy", gym.make(env_id, **make_kwargs), seed=3, use_compile=False,
                       **{**model_kwargs, "learning_starts": 50})
        model.learn(200)
        models.append(model)
    for a, b in zip(models[0].policy.parameters(), models[1].policy.parameters(), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)
    assert models[0].num_timesteps == models[1].num_timesteps == 200
    # the library's defaults (policy delay 3) train otherwise: the comparison can tell
    other = CrossQ("MlpPolicy", gym.make(env_id), seed=3, use_compile=False, learning_starts=50, defaults_from=None)
    other.learn(200)
    assert other.policy_delay == 3
    assert not all(th.equal(a, b) for a, b in zip(other.actor.parameters(), models[0].actor.parameters(), strict=True))


def test_given_keywords_win_and_policy_kwargs_merge_key_by_key():
    env = gym.make("HoneyBadger-MaxX-JTP-v0")
    model = CrossQ("MlpPolicy", env, policy_delay=3, target_entropy=-12.0,
                   policy_kwargs=dict(net_arch=dict(pi=[64, 64], qf=[64, 64])))
    assert model.policy_delay == 3 and model.target_entropy == -12.0  # given, though the entry says 1 and -6
    assert model.policy_kwargs["net_arch"] == {"pi": [64, 64], "qf": [64, 64]}
    assert model.policy_kwargs["renorm_warmup_steps"] == 1000  # the entry's key the call did not give
    assert set(model.config_defaults) >= {"learning_rate", "policy_kwargs"}
    assert not {"policy_delay", "target_entropy"} & set(model.config_defaults)


def test_an_env_without_an_entry_and_defaults_from_none_get_the_librarys_defaults():
    for model in (CrossQ("MlpPolicy", "Pendulum-v1"),
                  CrossQ("MlpPolicy", gym.make("HoneyBadger-MaxX-JTP-v0"), defaults_from=None)):
        assert (model.policy_delay, float(model.target_entropy)) == (3, -float(model.action_space.shape[0]))
        assert model.config_defaults == () and model.config_callback is None
        assert "renorm_warmup_steps" not in model.policy_kwargs


def test_the_papers_setting_is_reachable_by_name():
    env_id = "HoneyBadger-TrackX-JTP-v0"
    _, env_kwargs, _ = load_hyperparams(env_id, "crossq_paper")
    model = CrossQ("MlpPolicy", gym.make(env_id, **env_kwargs), defaults_from="crossq_paper")
    assert (model.policy_delay, model.target_entropy, model.policy_kwargs["renorm_warmup_steps"]) == (1, -6.0, 1000)
    assert model.actor.mirror is None and model.config_callback is None
    # the paper's MaxX-JTP: its filter passes the first action, as the release's did; no schedule
    maxx_env = gym.make("HoneyBadger-MaxX-JTP-v0", **load_hyperparams("HoneyBadger-MaxX-JTP-v0", "crossq_paper")[1])
    assert maxx_env.unwrapped.core.controller.filter.start == "first"
    assert load_callbacks("HoneyBadger-MaxX-JTP-v0", "crossq_paper") == []
    # every entry's keys are sb3-contrib CrossQ's too (plain rl_zoo3 runs the file)
    import inspect

    import sb3_contrib

    contrib = set(inspect.signature(sb3_contrib.CrossQ.__init__).parameters)
    for entry_id in honeybadger_gym.SIM_ENV_IDS:
        keywords, _, _ = recommended_keywords(entry_id, "crossq_paper")
        assert set(keywords) <= contrib, entry_id


def test_the_entrys_callbacks_join_learn_once():
    spec = read_config("crossq")["HoneyBadger-MaxX-JTP-v0"]["callback"]
    (added,) = with_config_callbacks(None, spec)
    assert isinstance(added, TargetEntropySchedule) and (added.start, added.end) == (-6.0, -15.0)
    mine = TargetEntropySchedule(-6.0, -24.0, 100, 200)
    assert with_config_callbacks([mine], spec) == [mine]  # a schedule given replaces the entry's
    assert with_config_callbacks(CallbackList([mine]), spec).__class__ is CallbackList
    assert with_config_callbacks(mine, None) is mine
    # and learn runs it: the target entropy follows the schedule from the first step
    model = CrossQ("MlpPolicy", gym.make("HoneyBadger-MaxX-JTP-v0"), learning_starts=5, batch_size=4,
                   use_compile=False, seed=0)
    model.target_entropy = -1.0
    model.learn(10)
    assert model.target_entropy == pytest.approx(-6.0)


def test_a_saved_model_keeps_its_settings_when_loaded_with_the_env(tmp_path):
    env = gym.make("HoneyBadger-TrackX-JTP-v0")
    model = CrossQ("MlpPolicy", env, policy_delay=4, learning_starts=10, seed=0)
    model.save(tmp_path / "model")
    loaded = CrossQ.load(tmp_path / "model", env=env)
    assert loaded.policy_delay == 4 and loaded.config_entry == "HoneyBadger-TrackX-JTP-v0"


def test_an_entry_keyword_crossq_does_not_take_is_refused_by_name(tmp_path):
    config = tmp_path / "mine.yml"
    config.write_text("HoneyBadger-TrackX-JTP-v0:\n  policy_dealy: 1\n")
    with pytest.raises(ValueError, match=r"policy_dealy.*did you mean 'policy_delay'"):
        CrossQ("MlpPolicy", gym.make("HoneyBadger-TrackX-JTP-v0"), defaults_from=config)
    with pytest.raises(FileNotFoundError, match="crossq_nowhere"):
        CrossQ("MlpPolicy", gym.make("HoneyBadger-TrackX-JTP-v0"), defaults_from="crossq_nowhere")


def test_the_env_id_is_found_through_wrappers_and_vec_envs():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    assert env_id_of("HoneyBadger-TrackX-CPG-v0") == "HoneyBadger-TrackX-CPG-v0"
    vec = VecNormalize(make_vec_env("HoneyBadger-MaxX-CPG-v0", n_envs=2))
    assert env_id_of(vec) == "HoneyBadger-MaxX-CPG-v0"
    assert CrossQ("MlpPolicy", vec).config_entry == "HoneyBadger-MaxX-CPG-v0"
    # a default the env cannot take is refused with where it came from and the way out
    with pytest.raises(ValueError, match=r"VecNormalize.*came from crossq.yml's HoneyBadger-TrackX-CPG-v0 entry.*"
                                         r"defaults_from=None"):
        CrossQ("MlpPolicy", VecNormalize(make_vec_env("HoneyBadger-TrackX-CPG-v0", n_envs=2)))
    assert env_id_of(None) is None
    # a real-robot id takes its simulated env's entry
    assert recommended_keywords("HoneyBadger-Real-MaxX-JTP-v0")[2] == "HoneyBadger-MaxX-JTP-v0"


def test_the_zoo_tells_crossq_to_fill_from_the_runs_own_config():
    argv = with_defaults("train", ["--env", "HoneyBadger-TrackX-JTP-v0", "-conf", "crossq_paper"])
    params = argv[argv.index("-params") + 1:]
    assert any(token.startswith("defaults_from:") and "crossq_paper.yml" in token for token in params)
    mine = with_defaults("train", ["--env", "HoneyBadger-TrackX-JTP-v0", "-params", "defaults_from:None"])
    assert [t for t in mine if t.startswith("defaults_from:")] == ["defaults_from:None"]
    other = with_defaults("train", ["--algo", "sac", "--env", "HoneyBadger-TrackX-JTP-v0"])
    assert not any(t.startswith("defaults_from:") for t in other)


def test_the_recommended_setting_walks_where_the_former_defaults_do_not():
    """The regression guard of the bare call, at a quarter of the config's budget: 5,000 steps of
    ``CrossQ("MlpPolicy", gym.make("HoneyBadger-TrackX-JTP-v0"))`` on seeds 0 and 1 walk in the 0.45 to 1.0 m/s band
    and straight, with at most one fall in their four evaluation episodes, while the library's defaults on the paper's
    unscaled reward (the bare call before the recommended setting was the default) have not found the gait by then
    (seed 0). At this budget a seed's run is a draw: one of seeds 0 to 4 ends below the band (0.43 m/s) and one falls
    once, and round-off changes which (benchmarks/paper_sim.py holds the 10-seed figures at the full budget), so
    one seed alone cannot guard. With MKL's matrix products (``use_onednn=False``), on which the budget was chosen
    (tests/test_crossq_onednn.py holds the two to the same update)."""
    from sb3_crossq_loco.evaluation import evaluate_locomotion

    env_id, threads = "HoneyBadger-TrackX-JTP-v0", th.get_num_threads()
    th.set_num_threads(1)
    try:
        figures = []
        # each model made just before it learns: its seed, not another model's training, sets the random state
        for make in (lambda: CrossQ("MlpPolicy", gym.make(env_id), seed=0, use_onednn=False),
                     lambda: CrossQ("MlpPolicy", gym.make(env_id), seed=1, use_onednn=False),
                     lambda: CrossQ("MlpPolicy", gym.make(env_id, reward_scale=1.0), seed=0, defaults_from=None,
                                    use_onednn=False)):
            model = make()
            model.learn(5_000)
            figures.append(evaluate_locomotion(model, env_id, episodes=2, seed=1000))
    finally:
        th.set_num_threads(threads)
    *ours, theirs = figures
    for run in ours:
        assert 0.45 <= run["mean_vx"] <= 1.0, run
        assert run["yaw_drift_deg"] <= 30.0, run  # the symmetric actor walks straight
    assert sum(run["falls"] for run in ours) <= 1, ours
    assert theirs["mean_vx"] < min(run["mean_vx"] for run in ours) - 0.25, (theirs, ours)


def test_the_bare_call_benchmark_finds_the_configs_run_in_a_run_file_or_the_packed_runs(tmp_path, load_benchmark):
    import gzip
    import json

    bare_call = load_benchmark("bare_call")
    (tmp_path / "a" / "runs").mkdir(parents=True)
    jtp = {"env": "HoneyBadger-TrackX-JTP-v0", "seed": 100, "mean_vx": 0.61}
    cpg = {"env": "HoneyBadger-TrackX-CPG-v0", "seed": 101, "mean_vx": 0.52}
    (tmp_path / "a" / "runs" / "HoneyBadger-TrackX-JTP-v0_s100.json").write_text(json.dumps(jtp))
    (tmp_path / "b").mkdir()
    with gzip.open(tmp_path / "b" / "runs.jsonl.gz", "wt") as f:
        f.write(json.dumps({"file": "HoneyBadger-TrackX-CPG-v0_s101.json", "run": cpg}) + "\n")
    assert bare_call.config_run(tmp_path / "a", "HoneyBadger-TrackX-JTP-v0", 100) == jtp
    assert bare_call.config_run(tmp_path / "b", "HoneyBadger-TrackX-CPG-v0", 101) == cpg
    assert bare_call.config_run(tmp_path / "b", "HoneyBadger-TrackX-CPG-v0", 100) is None
