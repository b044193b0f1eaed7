"""Command relabelling (``replay_buffer_class=CommandRelabelingReplayBuffer``): replay rows read under a new velocity
command, and what that teaches."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from test_crossq import FAST as SMALL  # the small CrossQ of the other CrossQ tests
from test_crossq import one_thread  # noqa: F401  (autouse: one torch thread, as there)
from test_crossq_mirror import _fill  # random transitions straight into a model's replay buffer

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import rewards
from honeybadger_gym.locomotion import CommandRelabeling
from sb3_crossq_loco import CommandRelabelingReplayBuffer, CrossQ
from sb3_crossq_loco.crossq.buffers import TensorReplayBuffer


class BanditRelabeling:
    """The bandit's command: observation 0, drawn from (-1, 1) for relabelling; the reward -(a - 0.8 sign c)^2."""

    INFO_KEY = "bandit"
    STORED_SIZE = 1
    command_index = np.array([0])
    command_obs_scale = np.array([1.0])

    @staticmethod
    def commands(uniform):
        return -1.0 + 2.0 * uniform

    @staticmethod
    def rewards(stored, commands):
        return -((stored[:, 0] - 0.8 * np.sign(commands[:, 0])) ** 2)


class PositiveCommandBandit(gym.Env):
    """One-step episodes: observe a command c from (0.2, 1) only, act a, get -(a - 0.8 sign c)^2: nothing but the
    command decides the reward, and training never commands c < 0."""

    observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    command_relabeling = BanditRelabeling()

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.command = self.np_random.uniform(0.2, 1.0)
        return np.array([self.command, 0.5], np.float32), {}

    def step(self, action):
        a = float(action[0])
        return (np.array([self.command, 0.5], np.float32), -(a - 0.8 * np.sign(self.command)) ** 2, True, False,
                {"bandit": np.array([a])})


def test_relabelled_replay_teaches_the_commands_training_never_gives():
    """Trained on positive commands only, the plain policy answers a negative command as a positive one; relabelled,
    it answers with the sign the reward asks (towards -0.8; 1,000 steps bring it to about -0.5, and less close to
    c = 0, where the reward's sign flips). The bounds hold with a margin over seeds 0 to 4 (plain means +0.37 to
    +0.93; relabelled -0.41 to -0.52, every action below -0.2), so round-off, which sends a seed's run another way,
    does not decide them."""
    negative = np.stack([-np.linspace(0.2, 0.9, 5), np.full(5, 0.5)], axis=1).astype(np.float32)
    actions = {}
    for share in (0.0, 0.8):
        model = CrossQ("MlpPolicy", PositiveCommandBandit(), seed=0, replay_buffer_class=CommandRelabelingReplayBuffer,
                       replay_buffer_kwargs=dict(command_relabeling=share), **SMALL)
        model.learn(1000)
        actions[share] = model.predict(negative, deterministic=True)[0][:, 0]
    plain, relabelled = actions[0.0], actions[0.8]
    assert plain.mean() > 0.2, plain
    assert np.all(relabelled < 0.0) and relabelled.mean() < -0.3, relabelled
    assert np.all(relabelled < plain - 0.3), (plain, relabelled)


def test_the_vectorised_task_terms_are_the_scalar_ones():
    rng = np.random.default_rng(0)
    v = rng.uniform(-1.5, 1.5, (400, 2))
    commands = rng.uniform(-0.5, 0.5, (400, 2))
    commands[:20] = 0.0  # standing still is the task
    commands[20:40] = [0.5, 0.0]  # the piecewise term's breakpoints, along x
    v[20:40, 0] = np.repeat([-0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, -1.0], 2)
    paper = rewards.track_xy_velocity_array(v[:, 0], v[:, 1], commands)
    release = rewards.track_xy_error_array(v[:, 0], v[:, 1], commands)
    for i in range(400):
        assert paper[i] == pytest.approx(rewards.track_xy_velocity(v[i, 0], v[i, 1], commands[i]), abs=1e-12)
        assert release[i] == pytest.approx(rewards.track_xy_error(v[i, 0], v[i, 1], commands[i]), abs=1e-12)


@pytest.mark.parametrize("track_xy_reward", ["paper", "release"])
@pytest.mark.parametrize("env_id", ["HoneyBadger-TrackXY-JTP-v0", "HoneyBadger-TrackXY-CPG-v0"])
def test_a_step_relabelled_is_the_step_the_env_gives_under_that_command(env_id, track_xy_reward, make_env):
    """Two episodes from the same seed and actions under two commands move the robot the same, and the first's
    stored figures give the second's rewards: the motion does not depend on the command."""
    env = make_env(env_id, reward_scale=10.0, track_xy_reward=track_xy_reward)
    spec = env.command_relabeling
    assert isinstance(spec, CommandRelabeling)
    np.testing.assert_array_equal(spec.command_index, [48, 49])
    actions = np.random.default_rng(1).uniform(-1, 1, (120, 12))
    runs = {}
    for command in ((0.3, -0.2), (-0.5, 0.0), (0.0, 0.0)):
        obs, _ = env.reset(seed=3, options={"command": command})
        observations, stored, got = [obs], [], []
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs)
            stored.append(info[spec.INFO_KEY])
            got.append(reward)
            if terminated or truncated:
                break
        runs[command] = (np.array(observations), np.array(stored), np.array(got))
    first_obs, first_stored, first_rewards = runs[(0.3, -0.2)]
    assert len(first_rewards) > 50 and np.ptp(first_rewards) > 0
    for command, (observations, _, got) in runs.items():
        np.testing.assert_array_equal(np.delete(observations, [48, 49], axis=1),
                                      np.delete(first_obs, [48, 49], axis=1))
        np.testing.assert_allclose(observations[:, [48, 49]], np.broadcast_to(command, (len(observations), 2)))
        relabelled = spec.rewards(first_stored, np.broadcast_to(command, (len(got), 2)))
        np.testing.assert_allclose(relabelled, got, atol=1e-9)


def test_the_forward_tasks_have_no_command_to_relabel(make_env):
    for env_id in ("HoneyBadger-TrackX-CPG-v0", "HoneyBadger-MaxX-JTP-v0"):
        env = make_env(env_id)
        assert env.command_relabeling is None
        env.reset(seed=0)
        assert CommandRelabeling.INFO_KEY not in env.step(np.zeros(12))[4]


@pytest.mark.parametrize("mirror", [False, True])
def test_a_batch_relabels_its_share_of_rows_and_their_rewards_follow(mirror):
    """A quarter of the rows get a new command from the task's square, in the observation and the next one, and
    the reward the env would have paid under it; the others are as stored. With the mirror on top, a mirrored row
    is the mirror image of a stored (or relabelled) row, with the same reward."""
    env = gym.make("HoneyBadger-TrackXY-CPG-v0", reward_scale=10.0)
    model = CrossQ("MlpPolicy", env, replay_buffer_class=CommandRelabelingReplayBuffer,
                   replay_buffer_kwargs=dict(command_relabeling=0.25, mirror=mirror), seed=0, **SMALL)
    spec, maps = model.replay_buffer.relabel_spec, env.unwrapped.mirror_maps
    _fill(model)
    buffer = model.replay_buffer
    n = buffer.pos
    stored_obs = buffer.observations[:n, 0].astype(np.float64)
    np.testing.assert_allclose(spec.rewards(buffer.extras[:n, 0], stored_obs[:, [48, 49]]),
                               buffer.rewards[:n, 0], atol=1e-5)  # what the buffer stores gives the env's reward back
    th.manual_seed(0)
    obs, _, next_obs, batch_rewards, _, _ = (x if isinstance(x, float) else x.numpy().astype(np.float64)
                                             for x in model._sample_batch(800))
    np.testing.assert_array_equal(next_obs[:, [48, 49]], obs[:, [48, 49]])
    assert np.all(np.abs(obs[:, [48, 49]]) <= 0.5)
    relabelled = mirrored = 0
    for o, r in zip(obs, batch_rewards):
        i = np.flatnonzero(np.all(np.isclose(stored_obs[:, :12], o[:12], atol=1e-6), axis=1))
        if len(i) == 0:  # not as stored: its mirror image is
            o = maps.observation(o)
            i = np.flatnonzero(np.all(np.isclose(stored_obs[:, :12], o[:12], atol=1e-6), axis=1))
            mirrored += 1
        assert len(i) == 1
        i = i[0]
        np.testing.assert_allclose(np.delete(o, [48, 49]), np.delete(stored_obs[i], [48, 49]), atol=1e-6)
        if not np.allclose(o[[48, 49]], stored_obs[i, [48, 49]], atol=1e-6):
            relabelled += 1
        expected = spec.rewards(buffer.extras[i, 0][None].astype(np.float64), o[None, [48, 49]])[0]
        assert r[0] == pytest.approx(expected, abs=1e-4)
    assert 160 <= relabelled <= 240  # Binomial(800, 1/4): 200 +- 12; over 3 standard deviations either way
    assert (320 <= mirrored <= 480) if mirror else mirrored == 0


def test_the_buffer_stores_the_info_block_and_refuses_a_step_without_it():
    space = gym.spaces.Box(-1, 1, (3,), np.float32)
    buffer = TensorReplayBuffer(10, space, gym.spaces.Box(-1, 1, (1,), np.float32), device="cpu",
                                extra_info_key="k", extra_dim=2)
    obs, act = np.zeros((1, 3), np.float32), np.zeros((1, 1), np.float32)
    buffer.add(obs, obs + 1, act, np.array([2.0]), np.array([0.0]), [{"k": (0.5, -1.5)}])
    with pytest.raises(KeyError, match="'k'"):
        buffer.add(obs, obs, act, np.array([1.0]), np.array([0.0]), [{}])
    with pytest.raises(ValueError, match="2 values"):
        buffer.add(obs, obs, act, np.array([1.0]), np.array([0.0]), [{"k": (1.0, 2.0, 3.0)}])
    assert buffer.pos == 1  # the refused steps stored nothing
    np.testing.assert_array_equal(buffer.extras[0, 0], [0.5, -1.5])
    restored = pickle.loads(pickle.dumps(buffer))
    np.testing.assert_array_equal(restored.extras[0, 0], [0.5, -1.5])
    *_, extras = restored.sample_tensors(4, with_extras=True)
    np.testing.assert_array_equal(extras.numpy(), np.tile([0.5, -1.5], (4, 1)))
    with pytest.raises(ValueError, match="together"):
        TensorReplayBuffer(10, space, space, device="cpu", extra_info_key="k")
    with pytest.raises(ValueError, match="with_extras"):
        TensorReplayBuffer(10, space, space, device="cpu").sample_tensors(1, with_extras=True)


def test_the_relabelling_is_saved_with_the_model_and_its_buffer(tmp_path):
    model = CrossQ("MlpPolicy", "HoneyBadger-TrackXY-JTP-v0", replay_buffer_class=CommandRelabelingReplayBuffer, seed=0,
                   **SMALL)
    _fill(model, steps=50)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = CrossQ.load(tmp_path / "model.zip")  # no env: the relabelling comes from the file
    assert loaded.replay_buffer.command_relabeling == 0.5  # the class's default share
    assert isinstance(loaded.replay_buffer_kwargs["relabel_spec"], CommandRelabeling)
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    np.testing.assert_array_equal(loaded.replay_buffer.extras[:50], model.replay_buffer.extras[:50])
    batch = loaded._sample_batch(16)
    assert batch[0].shape == (16, 53)


@pytest.mark.parametrize(("env", "kwargs", "message"), [
    (lambda: gym.make("HoneyBadger-TrackX-JTP-v0"), {}, "HoneyBadger-TrackX-JTP-v0 has none"),
    (lambda: gym.make("Pendulum-v1"), {}, "command_relabeling attribute"),
    (lambda: VecNormalize(DummyVecEnv([PositiveCommandBandit])), {}, "VecNormalize"),
    (PositiveCommandBandit, {"command_relabeling": 1.5}, r"fraction in \[0, 1\]"),
    (PositiveCommandBandit, {"command_relabeling": True}, r"fraction in \[0, 1\]"),
    (PositiveCommandBandit, {"command_relabeling": "half"}, r"fraction in \[0, 1\]"),
])
def test_what_cannot_be_relabelled_is_refused(env, kwargs, message):
    with pytest.raises(ValueError, match=message):
        CrossQ("MlpPolicy", env(), replay_buffer_class=CommandRelabelingReplayBuffer, replay_buffer_kwargs=kwargs)


def test_the_former_keyword_still_relabels_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="CommandRelabelingReplayBuffer"):
        model = CrossQ("MlpPolicy", PositiveCommandBandit(), command_relabeling=0.5, seed=0, **SMALL)
    assert model.replay_buffer.command_relabeling == 0.5 and not hasattr(model, "command_relabeling")
    with pytest.raises(ValueError, match=r"fraction in \[0, 1\]"):  # refused before the warning
        CrossQ("MlpPolicy", PositiveCommandBandit(), command_relabeling=1.5)
