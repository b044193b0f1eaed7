"""Mirrored replay (``replay_buffer_class=MirrorReplayBuffer``): batches mirrored with the env's mirror maps, and
what that teaches."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from test_crossq import FAST as SMALL  # the small CrossQ of the other CrossQ tests
from test_crossq import one_thread  # noqa: F401  (autouse: one torch thread, as there)

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ, MirrorReplayBuffer


def _maps(obs_perm, obs_sign, action_perm, action_sign):
    return SimpleNamespace(observation_perm=np.array(obs_perm), observation_sign=np.array(obs_sign, float),
                           action_perm=np.array(action_perm), action_sign=np.array(action_sign, float))


class RightOnlyBandit(gym.Env):
    """One-step episodes: observe (x, 0.5) with x > 0 only, get -(a - 0.8 sign x)^2. Its mirror (x -> -x, a -> -a)
    leaves the reward as it is, but training never visits x < 0."""

    observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    mirror_maps = _maps([0, 1], [-1, 1], [0], [-1])

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(0.2, 1.0)
        return np.array([self.x, 0.5], np.float32), {}

    def step(self, action):
        reward = -float((action[0] - 0.8 * np.sign(self.x)) ** 2)
        return np.array([self.x, 0.5], np.float32), reward, True, False, {}


def test_mirrored_replay_teaches_the_side_training_never_visits():
    """Trained on x > 0 only, the plain policy acts on x < 0 as on x > 0; with the mirror it acts as the mirror says.
    The bounds hold with a margin over seeds 0 to 4 (plain means +0.33 to +0.94, nearing 0 far from the data on
    some seeds; mirrored -0.47 to -0.62, every action below -0.3), so round-off, which sends a seed's run another
    way, does not decide them."""
    left = np.stack([-np.linspace(0.2, 1.0, 5), np.full(5, 0.5)], axis=1).astype(np.float32)
    actions = {}
    for mirror in (False, True):
        model = CrossQ("MlpPolicy", RightOnlyBandit(), seed=0,
                       replay_buffer_class=MirrorReplayBuffer if mirror else None, **SMALL)
        model.learn(1000)
        actions[mirror] = model.predict(left, deterministic=True)[0][:, 0]
    plain, mirrored = actions[False], actions[True]
    assert plain.mean() > 0.2, plain
    assert np.all(mirrored < 0.0) and mirrored.mean() < -0.3, mirrored
    assert np.all(mirrored < plain - 0.3), (plain, mirrored)


def _fill(model, steps=300, seed=0):
    """Random transitions of the model's env straight into its replay buffer."""
    env = model.get_env()
    rng = np.random.default_rng(seed)
    env.seed(seed)
    obs = env.reset()
    for _ in range(steps):
        action = rng.uniform(-1, 1, (1, 12)).astype(np.float32)
        next_obs, reward, done, infos = env.step(action)
        stored_next = next_obs.copy()
        if done[0]:  # as SB3 stores it: the episode's last observation, not the next one's first
            stored_next[0] = infos[0]["terminal_observation"]
        model.replay_buffer.add(obs, stored_next, action, reward, done, infos)
        obs = next_obs


def _sampled(model, batch_size, sampler):
    """A batch as CrossQ's update draws it, or through SB3's ``ReplayBuffer.sample``."""
    if sampler == "sample":
        data = model.replay_buffer.sample(batch_size)
        batch = (data.observations, data.actions, data.next_observations, data.rewards)
    else:
        batch = model._sample_batch(batch_size)[:4]
    return (x.numpy().astype(np.float64) for x in batch)


def _check_batch(model, maps, batch_size=400, sampler="update"):
    """Each sampled row is a stored transition or, for obs, action and next obs together, its mirror image."""
    buffer = model.replay_buffer
    n = buffer.pos
    stored = {name: np.asarray(getattr(buffer, name)[:n, 0], np.float64)
              for name in ("observations", "actions", "next_observations", "rewards")}
    obs, actions, next_obs, rewards = _sampled(model, batch_size, sampler)
    flipped = 0
    for o, a, o2, r in zip(obs, actions, next_obs, rewards):
        plain = np.flatnonzero(np.all(np.isclose(stored["observations"], o, atol=1e-6), axis=1))
        mirrored = np.flatnonzero(np.all(np.isclose(maps.observation(stored["observations"]), o, atol=1e-6), axis=1))
        assert len(plain) + len(mirrored) == 1  # random states: no state is its own mirror
        if len(mirrored):
            i = mirrored[0]
            flipped += 1
            np.testing.assert_allclose(a, maps.action(stored["actions"][i]), atol=1e-6)
            np.testing.assert_allclose(o2, maps.observation(stored["next_observations"][i]), atol=1e-6)
        else:
            i = plain[0]
            np.testing.assert_allclose(a, stored["actions"][i], atol=1e-6)
            np.testing.assert_allclose(o2, stored["next_observations"][i], atol=1e-6)
        assert r[0] == pytest.approx(stored["rewards"][i], abs=1e-6)  # the reward stays
    return flipped


@pytest.mark.parametrize("sampler", ["update", "sample"])  # CrossQ's fast path, and SB3's ReplayBuffer.sample
@pytest.mark.parametrize("env_id", ["HoneyBadger-TrackXY-JTP-v0", "HoneyBadger-TrackX-CPG-v0"])
def test_a_batch_mirrors_about_half_its_transitions_whole(env_id, sampler):
    model = CrossQ("MlpPolicy", env_id, replay_buffer_class=MirrorReplayBuffer, seed=0, **SMALL)
    maps = model.get_env().get_attr("mirror_maps")[0]
    np.testing.assert_array_equal(model.replay_buffer_kwargs["mirror_maps"][0], maps.observation_perm)
    _fill(model)
    th.manual_seed(0)
    flipped = _check_batch(model, maps, sampler=sampler)
    assert 160 <= flipped <= 240  # Binomial(400, 1/2): 200 +- 20 is 4 standard deviations

    plain = CrossQ("MlpPolicy", env_id, seed=0, defaults_from=None, **SMALL)
    _fill(plain)
    assert _check_batch(plain, maps, sampler=sampler) == 0  # off in the library: the paper's CrossQ


def test_the_maps_are_saved_with_the_model(tmp_path):
    model = CrossQ("MlpPolicy", "HoneyBadger-TrackX-JTP-v0", replay_buffer_class=MirrorReplayBuffer, seed=0, **SMALL)
    model.save(tmp_path / "model.zip")
    loaded = CrossQ.load(tmp_path / "model.zip")  # no env: the maps come from the file
    assert isinstance(loaded.replay_buffer, MirrorReplayBuffer) and loaded.replay_buffer.mirror
    for saved, kept in zip(model.replay_buffer.mirror_maps, loaded.replay_buffer.mirror_maps):
        np.testing.assert_array_equal(saved, kept)
    assert th.equal(loaded.replay_buffer._mirror[0], th.as_tensor(model.replay_buffer.mirror_maps[0]))


def test_the_former_keyword_still_mirrors_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="replay_buffer_class=MirrorReplayBuffer"):
        model = CrossQ("MlpPolicy", "HoneyBadger-TrackX-CPG-v0", mirror_augmentation=True, seed=0, **SMALL)
    assert model.replay_buffer.mirror and not hasattr(model, "mirror_augmentation")
    maps = model.get_env().get_attr("mirror_maps")[0]
    _fill(model)
    th.manual_seed(0)
    assert 160 <= _check_batch(model, maps) <= 240


class BadPermutationEnv(RightOnlyBandit):
    mirror_maps = _maps([0, 0], [-1, 1], [0], [-1])


class BadSignEnv(RightOnlyBandit):
    mirror_maps = _maps([0, 1], [-1, 0.5], [0], [-1])


class OffCentreActionEnv(RightOnlyBandit):
    action_space = gym.spaces.Box(0, 1, (1,), np.float32)


@pytest.mark.parametrize(("env", "kwargs", "message"), [
    (lambda: gym.make("Pendulum-v1"), {}, "mirror_maps attribute"),
    (BadPermutationEnv, {}, "observation permutation"),
    (BadSignEnv, {}, "observation signs"),
    (OffCentreActionEnv, {}, "centred on 0"),
    (lambda: VecNormalize(DummyVecEnv([RightOnlyBandit])), {}, "VecNormalize"),
    (RightOnlyBandit, {"replay_buffer_kwargs": {"mirror": "yes"}}, "True or False"),
])
def test_what_cannot_be_mirrored_is_refused(env, kwargs, message):
    with pytest.raises(ValueError, match=message):
        CrossQ("MlpPolicy", env(), **{"replay_buffer_class": MirrorReplayBuffer, **kwargs})


def test_the_former_keyword_refuses_a_buffer_that_cannot_mirror():
    from stable_baselines3.common.buffers import ReplayBuffer

    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="AugmentedReplayBuffer"):
        CrossQ("MlpPolicy", RightOnlyBandit(), mirror_augmentation=True, replay_buffer_class=ReplayBuffer)
