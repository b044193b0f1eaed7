"""Behaviour of sb3_crossq_loco.CrossQ: learning, SB3 integration (save/load, buffers, VecEnv, callbacks, logger)."""

import csv
import inspect
import warnings

import gymnasium as gym
import numpy as np
import pytest
import sb3_contrib
import torch as th
from sb3_contrib.crossq.policies import CrossQPolicy as ContribPolicy
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure

from sb3_crossq_loco import CrossQ, CrossQPolicy, TensorReplayBuffer

FAST = dict(learning_starts=100, batch_size=32, policy_kwargs=dict(net_arch=[32, 32]))


@pytest.fixture(autouse=True)
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


class DictObsEnv(gym.Env):
    """A tiny Dict-observation env: reward for matching the action to a target in the observation."""

    observation_space = gym.spaces.Dict(
        {"target": gym.spaces.Box(-1, 1, (2,), np.float32), "extra": gym.spaces.Box(-1, 1, (3,), np.float32)}
    )
    action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

    def _obs(self):
        self.target = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return {"target": self.target, "extra": self.np_random.uniform(-1, 1, 3).astype(np.float32)}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        reward = -float(np.sum((action - self.target) ** 2))
        self.t += 1
        return self._obs(), reward, False, self.t >= 50, {}


# ------------------------------------------------------------------------------------------------- learning
class StopWhenTwiceAbove(BaseCallback):
    """Stop training once two evaluations in a row reach ``threshold`` (one lucky 5-episode evaluation is not enough:
    with the first one alone, a seed stopped after 1,000 updates at -101 and scored -445 on fresh episodes)."""

    def __init__(self, threshold: float) -> None:
        super().__init__()
        self.threshold = threshold
        self.streak = 0

    def _on_step(self) -> bool:
        self.streak = self.streak + 1 if self.parent.last_mean_reward >= self.threshold else 0
        return self.streak < 2


def test_pendulum_reaches_minus_250_within_6000_steps(seed=0):
    """Defaults except learning_rate=1e-3 (sb3_contrib's CrossQ reached -118 at that setting). One seed: the suite
    keeps its budget; the several-seed figures live in the benchmarks."""
    model = CrossQ("MlpPolicy", "Pendulum-v1", learning_rate=1e-3, seed=seed)
    eval_env = make_vec_env("Pendulum-v1", n_envs=1, seed=100 + seed)
    stop = StopWhenTwiceAbove(-250)
    evaluation = EvalCallback(eval_env, callback_after_eval=stop, eval_freq=500, n_eval_episodes=5, verbose=0)
    model.learn(6_000, callback=evaluation)
    assert model.num_timesteps <= 6_000
    results = [float(np.mean(r)) for r in evaluation.evaluations_results]
    assert stop.streak == 2, results  # two evaluations in a row at -250 or better
    mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=10)
    assert mean_return >= -400  # the stopped policy is good on fresh episodes too, not a lucky evaluation


# ------------------------------------------------------------------------------------------- configuration
def test_defaults_are_the_papers_on_robot_settings():
    model = CrossQ("MlpPolicy", "Pendulum-v1")
    assert model.learning_rate == 5e-3 and model.batch_size == 128 and model.learning_starts == 1000
    assert model.gamma == 0.99 and model.train_freq.frequency == 1 and model.gradient_steps == 1
    assert model.policy_delay == 3 and model.target_entropy == -1.0
    assert th.exp(model.log_ent_coef).item() == pytest.approx(1.0)
    assert [lin.out_features for lin in model.actor.linears] == [256, 256]
    assert [lin.out_features for lin in model.critic.linears] == [256, 256, 1]
    assert model.critic.n_critics == 2 and model.critic.linears[0].weight.shape[0] == 2
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        assert optimizer.param_groups[0]["betas"] == (0.5, 0.999)
    # no target networks
    assert not any("target" in name for name, _ in model.policy.named_parameters())


def test_every_sb3_contrib_argument_is_accepted():
    ours = inspect.signature(CrossQ.__init__).parameters
    for name in inspect.signature(sb3_contrib.CrossQ.__init__).parameters:
        assert name in ours, name
    ours_policy = inspect.signature(CrossQPolicy.__init__).parameters
    for name in inspect.signature(ContribPolicy.__init__).parameters:
        assert name in ours_policy, name
    # sb3_contrib's own defaults, passed explicitly, build a working model
    defaults = {
        k: p.default
        for k, p in inspect.signature(sb3_contrib.CrossQ.__init__).parameters.items()
        if p.default is not inspect.Parameter.empty and not k.startswith("_")
    }
    defaults["learning_starts"] = 50
    policy_kwargs = dict(
        net_arch=dict(pi=[16], qf=[32]),
        batch_norm_momentum=0.02,
        batch_norm_eps=1e-4,
        renorm_warmup_steps=10,
        activation_fn=th.nn.Tanh,
        n_critics=3,
        optimizer_kwargs=dict(betas=(0.6, 0.99)),
    )
    model = CrossQ("MlpPolicy", "Pendulum-v1", **{**defaults, "policy_kwargs": policy_kwargs, "batch_size": 16})
    model.learn(80)
    assert model.critic.n_critics == 3 and model.critic.norms[0].momentum == 0.02
    assert model.critic.optimizer.param_groups[0]["betas"] == (0.6, 0.99)
    assert model.critic.norms[1].n_updates == 30 and model.critic.norms[1]._renorm_active


@pytest.mark.parametrize(
    ("kwargs", "env", "message"),
    [
        (dict(batch_size=1), "Pendulum-v1", "batch_size"),
        (dict(policy_kwargs=dict(norm="layer_norm")), "Pendulum-v1", "norm"),
        (dict(), "CartPole-v1", "Box"),
        (dict(ent_coef="auto_-0.5"), "Pendulum-v1", "ent_coef"),
        (dict(policy_delay=0), "Pendulum-v1", "policy_delay"),
    ],
)
def test_invalid_settings_raise_value_error(kwargs, env, message):
    with pytest.raises(ValueError, match=message):
        CrossQ("MlpPolicy", env, **kwargs)


def test_batch_size_one_is_fine_without_normalisation():
    model = CrossQ("MlpPolicy", "Pendulum-v1", batch_size=1, policy_kwargs=dict(batch_norm=False, net_arch=[8]))
    model.learn(1_010)
    assert model._n_updates == 10


# -------------------------------------------------------------------------------------- normalisation layers
def test_predict_uses_running_statistics():
    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    model.learn(300)
    obs = np.stack([model.observation_space.sample() for _ in range(16)])
    running = [norm.ra_mean.clone() for norm in model.actor.norms]
    first, _ = model.predict(obs, deterministic=True)
    second, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(first, second)
    for before, norm in zip(running, model.actor.norms):
        assert th.equal(before, norm.ra_mean)  # acting does not touch the statistics
    with th.no_grad():
        train_mode, _, _ = model.actor.get_action_dist_params(th.as_tensor(obs), train=True)
    assert not np.allclose(np.tanh(train_mode.numpy()), first, atol=1e-4)  # batch statistics would differ
    # the running statistics moved away from their initial values during training
    assert not th.allclose(model.critic.norms[1].ra_var, th.ones_like(model.critic.norms[1].ra_var))


def test_actor_normalisation_is_optional_and_batch_norm_selectable():
    model = CrossQ(
        "MlpPolicy", "Pendulum-v1", **{**FAST, "policy_kwargs": dict(actor_batch_norm=False, norm="batch_norm")}
    )
    assert model.actor.norms is None and model.critic.norms is not None
    assert not model.critic.norms[0].renorm
    model.learn(150)


# -------------------------------------------------------------------------------------------- SB3 machinery
def test_save_load_round_trip_gives_identical_predictions(tmp_path):
    model = CrossQ(
        "MlpPolicy", "Pendulum-v1", seed=0, **{**FAST, "policy_kwargs": dict(net_arch=[32, 32], renorm_warmup_steps=20)}
    )
    model.learn(300)
    obs = np.stack([model.observation_space.sample() for _ in range(8)])
    expected, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model.zip")
    loaded = CrossQ.load(tmp_path / "model.zip", env=make_vec_env("Pendulum-v1", n_envs=1))
    actual, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(expected, actual)
    for a, b in zip(model.critic.norms, loaded.critic.norms):
        assert a.n_updates == b.n_updates == 200 and a._renorm_active and b._renorm_active
    # optimizer state and the flat parameter buffers survive: training continues identically
    for name in ("actor", "critic"):
        original, restored = getattr(model, name), getattr(loaded, name)
        state, loaded_state = original.optimizer.state_dict(), restored.optimizer.state_dict()
        th.testing.assert_close(state["state"][0]["exp_avg"], loaded_state["state"][0]["exp_avg"])
        assert restored.flat_params.data_ptr() == next(restored.parameters()).data_ptr()
    loaded.learn(50, reset_num_timesteps=False)
    after, _ = loaded.predict(obs, deterministic=True)
    assert not np.allclose(after, expected)


def test_save_and_load_replay_buffer(tmp_path):
    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    model.learn(150)
    assert type(model.replay_buffer) is TensorReplayBuffer
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    buffer = other.replay_buffer
    assert type(buffer) is TensorReplayBuffer and buffer.pos == 150
    np.testing.assert_array_equal(buffer.observations[:150], model.replay_buffer.observations[:150])
    np.testing.assert_array_equal(buffer.next_observations[:150], model.replay_buffer.next_observations[:150])
    # the views still share the storage with the tensor the fast sampler reads
    buffer.rewards[0, 0] = 123.0
    assert buffer._flat[0, buffer._layout["rewards"][0]].item() == 123.0
    other.learn(50, reset_num_timesteps=False)
    assert buffer.pos == 200


def test_tensor_replay_buffer_samples_consistent_transitions():
    space = gym.spaces.Box(-10, 10, (3,), np.float32)
    buffer = TensorReplayBuffer(100, space, gym.spaces.Box(-1, 1, (2,), np.float32), device="cpu", n_envs=2)
    for t in range(30):
        obs = np.array([[t, 0, 0], [t, 1, 0]], np.float32)
        next_obs = obs + np.array([1, 0, 0], np.float32)
        done = np.array([t % 5 == 4, t % 7 == 6])
        infos = [{"TimeLimit.truncated": t % 10 == 9}, {}]
        buffer.add(obs, next_obs, np.full((2, 2), t / 30, np.float32), np.array([t, -t], np.float32), done, infos)
    obs, actions, next_obs, rewards, not_dones = buffer.sample_tensors(512)
    t = obs[:, 0]
    env = obs[:, 1]
    assert th.equal(next_obs[:, 0], t + 1) and set(env.tolist()) == {0.0, 1.0}
    assert th.equal(rewards[:, 0], th.where(env == 0, t, -t))
    th.testing.assert_close(actions[:, 0], t / 30)
    done = th.where(env == 0, (t % 5 == 4).float() * (t % 10 != 9).float(), (t % 7 == 6).float())
    assert th.equal(not_dones[:, 0], 1 - done)  # truncations are not terminal
    assert t.max() <= 29


def test_vec_env_with_two_envs():
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = CrossQ("MlpPolicy", env, **FAST)
    model.learn(400)
    assert model.num_timesteps == 400 and model.replay_buffer.pos == 200
    assert model._n_updates > 0
    observations = model.replay_buffer.observations[:200]
    assert not np.allclose(observations[:, 0], observations[:, 1])  # both envs' transitions are stored


def test_callback_logger_and_evaluate_policy(tmp_path):
    class Count(BaseCallback):
        def __init__(self):
            super().__init__()
            self.calls = 0

        def _on_step(self):
            self.calls += 1
            return True

    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    counter = Count()
    model.learn(600, callback=counter, log_interval=1)
    assert counter.calls == 600
    with open(tmp_path / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 2  # one row per episode (200 steps) after learning started
    for key in ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss", "train/n_updates"):
        values = [float(row[key]) for row in rows if row.get(key)]
        assert values and np.isfinite(values).all(), key
    assert float(rows[-1]["train/ent_coef"]) < 1.0  # the temperature is being tuned
    mean_return, std_return = evaluate_policy(model, model.get_env(), n_eval_episodes=2)
    assert np.isfinite(mean_return) and std_return >= 0


def test_progress_bar():
    pytest.importorskip("tqdm")
    pytest.importorskip("rich")
    model = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    model.learn(120, progress_bar=True)
    assert model.num_timesteps == 120


def test_multi_input_policy():
    model = CrossQ("MultiInputPolicy", DictObsEnv(), **FAST)
    model.learn(200)
    obs, _ = DictObsEnv().reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_compile_failure_falls_back_to_eager(monkeypatch):
    def broken(fn, **kwargs):
        def raise_error(*args, **kw):
            raise RuntimeError("no compiler")

        return raise_error

    monkeypatch.setattr(th, "compile", broken)
    model = CrossQ("MlpPolicy", "Pendulum-v1", use_compile=True, **FAST)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(120)
    assert any("falls back to eager" in str(w.message) for w in caught)
    assert not model.engine.compiled and model._n_updates == 20
    assert model.use_compile is True and model.engine.broken  # what is saved: a loaded model tries again
    assert not model.engine.cache_is_warm()  # nothing compiled: no marker of a warm cache


def test_a_failing_compiled_actor_loss_falls_back_to_eager(monkeypatch):
    """The autograd actor update (here: ``use_fused_actor=False``) falls back to eager mode as the critic's does,
    with every normalisation counter counted once."""
    def compile_all_but_the_actor_loss(fn, **kwargs):
        if getattr(fn, "__name__", "") != "_actor_loss":
            return fn

        def raise_error(*args, **kw):
            raise RuntimeError("no compiler for the actor")

        return raise_error

    monkeypatch.setattr(th, "compile", compile_all_but_the_actor_loss)
    model = CrossQ("MlpPolicy", "Pendulum-v1", use_compile=True, use_fused_actor=False, policy_delay=1, **FAST)
    assert model.engine.compiled and model.engine.fused_critic and not model.engine.fused_actor
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(120)
    assert any("falls back to eager" in str(w.message) for w in caught)
    assert not model.engine.compiled and model._n_updates == 20
    assert model.actor.norm_steps() == [20] * len(model.actor.norms)
    assert not model.engine.cache_is_warm()  # only the critic's update compiled: the cache is not warm for both
    assert model.critic.norm_steps() == [20] * len(model.critic.norms)


def test_auto_compile_only_for_long_learn_runs(monkeypatch):
    """``use_compile="auto"`` compiles at a ``learn()`` call that brings at least ``COMPILE_AUTO_MIN_UPDATES``
    updates (counted after the random phase, per ``train_freq`` and ``gradient_steps``), never for a shorter one."""
    from sb3_crossq_loco.crossq import engine
    from sb3_crossq_loco.crossq.engine import planned_updates

    compiled = []
    monkeypatch.setattr(th, "compile", lambda fn, **kwargs: compiled.append(fn) or fn)
    monkeypatch.setattr(engine, "COMPILE_AUTO_MIN_UPDATES", 150)
    monkeypatch.setattr(engine, "COMPILE_AUTO_MIN_UPDATES_WARM", 150)  # the counting here, warm or not
    short = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)  # 100 random steps
    assert short.use_compile == "auto" and not short.engine.compiled
    short.learn(240)  # 140 updates
    assert not short.engine.compiled and not compiled
    long = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    long.learn(250)  # 150 updates
    assert long.engine.compiled and len(compiled) == 2 and long._n_updates == 150
    assert long.use_compile == "auto"  # what is saved: a loaded model decides again
    sparse = CrossQ("MlpPolicy", "Pendulum-v1", train_freq=4, gradient_steps=2, **FAST)
    assert planned_updates(sparse, 300) == 150
    assert planned_updates(CrossQ("MlpPolicy", "Pendulum-v1", gradient_steps=-1, **FAST), 300) == 300
    per_episode = CrossQ("MlpPolicy", "Pendulum-v1", train_freq=(1, "episode"), **FAST)
    assert planned_updates(per_episode, 10**6) == 0  # unknown: never compiled by "auto"
    short.learn(160, reset_num_timesteps=False)  # the random phase is over: 160 updates
    assert short.engine.compiled and short._n_updates == 300
    never = CrossQ("MlpPolicy", "Pendulum-v1", use_compile=False, **FAST)
    never.learn(300)
    assert not never.engine.compiled and len(compiled) == 4
    with pytest.raises(ValueError, match="use_compile"):
        CrossQ("MlpPolicy", "Pendulum-v1", use_compile="yes")


def test_auto_compile_sooner_once_the_cache_is_warm(monkeypatch):
    """Once this machine has compiled (and run) both updates of a model layout, ``use_compile="auto"`` compiles
    that layout from ``COMPILE_AUTO_MIN_UPDATES_WARM`` updates on, since loading from torch's cache costs a few
    seconds where a first compile costs tens; another layout still counts as cold."""
    from sb3_crossq_loco.crossq import engine

    compiled = []
    monkeypatch.setattr(th, "compile", lambda fn, **kwargs: compiled.append(fn) or fn)
    monkeypatch.setattr(engine, "COMPILE_AUTO_MIN_UPDATES", 150)
    monkeypatch.setattr(engine, "COMPILE_AUTO_MIN_UPDATES_WARM", 60)
    cold = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)  # 100 random steps
    assert not cold.engine.cache_is_warm()
    cold.learn(180)  # 80 updates: under the cold threshold
    assert not cold.engine.compiled and not compiled
    first = CrossQ("MlpPolicy", "Pendulum-v1", use_compile=True, policy_delay=1, **FAST)
    first.learn(101)  # one update: the critic's and the actor's compiled functions have both run
    assert first.engine.compiled and first.engine.cache_is_warm()
    assert cold.engine.cache_is_warm()  # the same layout
    again = CrossQ("MlpPolicy", "Pendulum-v1", **FAST)
    again.learn(180)  # 80 updates: over the warm threshold
    assert again.engine.compiled and again._n_updates == 80
    wider = CrossQ("MlpPolicy", "Pendulum-v1", **{**FAST, "policy_kwargs": dict(net_arch=[48, 48])})
    other_batch = CrossQ("MlpPolicy", "Pendulum-v1", **{**FAST, "batch_size": 16})
    assert not wider.engine.cache_is_warm() and not other_batch.engine.cache_is_warm()
    wider.learn(180)
    assert not wider.engine.compiled
    # a warm cache of one wrapper's code is not the other's (the on-robot learner takes Python's on torch 2.3)
    assert first.engine.cache_is_warm(cpp_wrapper=True) and not first.engine.cache_is_warm(cpp_wrapper=False)
    assert engine.auto_compile_threshold(first.engine) == 60
    assert engine.auto_compile_threshold(first.engine, cpp_wrapper=False) == 150


def test_gsde_runs():
    model = CrossQ("MlpPolicy", "Pendulum-v1", use_sde=True, **FAST)
    model.learn(150)
    assert model._n_updates == 50


def test_moving_the_policy_keeps_the_flat_buffers_and_the_optimizer_state():
    """``policy.to(...)`` converts parameters one by one; the optimizers must still step the module's weights."""
    model = CrossQ("MlpPolicy", "Pendulum-v1", learning_starts=50, seed=0, device="cpu")
    model.learn(80)
    policy = model.policy
    moments = policy.critic.optimizer.state_dict()["state"][0]["exp_avg"].clone()
    policy.double()
    assert policy.critic.optimizer.state_dict()["state"][0]["exp_avg"].dtype == th.float64
    policy.float()
    for net in (policy.actor, policy.critic):
        flat = net.flat_params
        start, end = flat.data_ptr(), flat.data_ptr() + flat.numel() * flat.element_size()
        assert all(start <= p.data_ptr() < end for p in net.parameters() if p.requires_grad
                   and not (net is policy.critic and policy.share_features_extractor))
        assert net.optimizer.param_groups[0]["params"][0] is flat
    th.testing.assert_close(policy.critic.optimizer.state_dict()["state"][0]["exp_avg"], moments)
    before = [p.detach().clone() for p in policy.critic.parameters()]
    model.learn(20, reset_num_timesteps=False)
    assert any(not th.equal(b, p) for b, p in zip(before, policy.critic.parameters(), strict=True))


class _SquareActions(gym.Env):
    """A Box action of shape (2, 2), as SB3's own space tests use: the reward is the action's first entry."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2, 2), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        assert np.shape(action) == (2, 2), np.shape(action)  # the env gets its own shape, while learning too
        self.t += 1
        return self.observation_space.sample(), float(action[0, 0]), False, self.t >= 16, {}


def test_a_multidimensional_box_action_is_acted_in_its_own_shape():
    model = CrossQ("MlpPolicy", _SquareActions(), learning_starts=8, batch_size=8, train_freq=4, seed=0,
                   policy_kwargs=dict(net_arch=[16]))
    model.learn(48)  # the learning phase acts through the actor's fast path, which must give (2, 2)
    action, _ = model.predict(np.zeros(3, dtype=np.float32), deterministic=True)
    assert action.shape == (2, 2)


def test_a_discrete_action_space_is_refused_as_sb3_and_with_its_name():
    from sb3_crossq_loco.crossq.policies import ActionSpaceError

    for caught in (ValueError, AssertionError, ActionSpaceError):  # SB3's algorithms raise AssertionError
        with pytest.raises(caught, match=r"needs a Box \(continuous\) action space, got Discrete\(2\)"):
            CrossQ("MlpPolicy", "CartPole-v1")
