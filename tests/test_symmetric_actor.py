"""The symmetric actor (``policy_kwargs=dict(symmetric_actor=True)``): mirror-equivariant by construction,
pi(M o) = M pi(o)."""

import numpy as np
import pytest
import torch as th
from test_crossq import FAST, one_thread  # noqa: F401  (the small CrossQ of the other tests; autouse: one thread)
from test_crossq_mirror import RightOnlyBandit, _maps

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ, MirrorReplayBuffer

#: The symmetric actor, in the small model of the other tests
#: the library's defaults, so that the actor is symmetric only where a test asks (crossq.yml's TrackX entries ask)
SMALL = {**FAST, "defaults_from": None}
SYMMETRIC = {"policy_kwargs": {**SMALL.get("policy_kwargs", {}), "symmetric_actor": True}}


def _obs_batch(model, n=64, seed=0):
    """Random observations of the model's size (well off any mirror-symmetric state)."""
    dim = model.observation_space.shape[0]
    return np.random.default_rng(seed).normal(size=(n, dim)).astype(np.float32)


def _trained(env_id, **kwargs):
    """A small model past its random phase, so the actor's weights and running statistics are not the initial ones."""
    model = CrossQ("MlpPolicy", env_id, seed=0, **{**SMALL, "learning_starts": 50, **kwargs})
    model.learn(150)
    return model


@pytest.mark.parametrize("env_id", ["HoneyBadger-TrackX-JTP-v0", "HoneyBadger-TrackXY-CPG-v0"])
def test_the_mirrored_observation_gets_the_mirrored_action(env_id):
    model = _trained(env_id, **SYMMETRIC)
    maps = model.get_env().get_attr("mirror_maps")[0]
    obs = _obs_batch(model)
    actions = model.predict(obs, deterministic=True)[0]
    mirrored = model.predict(maps.observation(obs).astype(np.float32), deterministic=True)[0]
    np.testing.assert_allclose(mirrored, maps.action(actions), atol=1e-5)
    assert np.abs(actions).max() > 0.05  # not the trivial symmetric answer, an action of 0

    plain = _trained(env_id)  # the paper's actor has no such symmetry: the check above can fail
    actions = plain.predict(obs, deterministic=True)[0]
    mirrored = plain.predict(maps.observation(obs).astype(np.float32), deterministic=True)[0]
    assert np.abs(mirrored - maps.action(actions)).max() > 0.05


def test_the_distribution_is_mirrored_too_in_training_mode():
    """The exploration distribution (training-mode normalisation, batch statistics) mirrors as well: the mirrored
    noise gives the mirrored sample with the same log-probability, so exploration has no side either."""
    model = _trained("HoneyBadger-TrackX-CPG-v0", **SYMMETRIC)
    obs_perm, obs_sign, action_perm, action_sign = (th.as_tensor(a) for a in model.policy_kwargs["mirror_maps"])
    obs = th.as_tensor(_obs_batch(model))
    noise = th.randn(obs.shape[0], model.action_space.shape[0])
    actor = model.actor
    actions, log_prob = actor.action_log_prob(obs, train=True, noise=noise)
    mirrored, mirrored_log_prob = actor.action_log_prob(obs[:, obs_perm] * obs_sign.float(), train=True,
                                                        noise=noise[:, action_perm] * action_sign.float())
    th.testing.assert_close(mirrored, actions[:, action_perm] * action_sign.float(), atol=1e-5, rtol=0)
    th.testing.assert_close(mirrored_log_prob, log_prob, atol=1e-4, rtol=1e-5)


def test_it_learns_and_acts_by_the_mirror_where_training_never_went():
    """The one-sided bandit of the mirrored-replay tests: trained on x > 0 only, the equivariant actor learns the
    rewarded action there (0.8) and, by construction, its mirror (-0.8) for x < 0."""
    model = CrossQ("MlpPolicy", RightOnlyBandit(), seed=0, **{**SMALL, **SYMMETRIC})
    model.learn(1000)
    right = np.stack([np.linspace(0.2, 1.0, 5), np.full(5, 0.5)], axis=1).astype(np.float32)
    left = right * np.array([-1, 1], np.float32)
    a_right = model.predict(right, deterministic=True)[0][:, 0]
    a_left = model.predict(left, deterministic=True)[0][:, 0]
    assert np.all(a_right > 0.4), a_right
    np.testing.assert_allclose(a_left, -a_right, atol=1e-6)


def test_it_uses_the_hand_written_updates():
    model = _trained("HoneyBadger-TrackX-JTP-v0", **SYMMETRIC)
    assert model.engine.fused_actor and model.engine.fused_critic  # the actor's pass over both images, by hand
    assert type(model.replay_buffer).__name__ == "TensorReplayBuffer"  # the symmetric actor alone mirrors no batch
    both = CrossQ("MlpPolicy", "HoneyBadger-TrackX-JTP-v0", replay_buffer_class=MirrorReplayBuffer,
                  **{**SMALL, **SYMMETRIC})
    assert both.replay_buffer.mirror and both.actor.mirror is not None
    assert CrossQ("MlpPolicy", "HoneyBadger-TrackX-JTP-v0", **SMALL).actor.mirror is None  # off in the library
    # on in the recommended setting of TrackX (crossq.yml), off in MaxX-JTP's
    fast = {key: value for key, value in SMALL.items() if key != "defaults_from"}
    assert CrossQ("MlpPolicy", "HoneyBadger-TrackX-JTP-v0", **fast).actor.mirror is not None
    assert CrossQ("MlpPolicy", "HoneyBadger-MaxX-JTP-v0", **fast).actor.mirror is None


def test_a_saved_symmetric_model_loads_symmetric_and_acts_the_same(tmp_path):
    model = _trained("HoneyBadger-TrackX-JTP-v0", **SYMMETRIC)
    model.save(tmp_path / "model.zip")
    loaded = CrossQ.load(tmp_path / "model.zip")  # no env: the maps come from the file
    assert loaded.policy_kwargs["symmetric_actor"] and loaded.actor.mirror is not None
    obs = _obs_batch(model)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


class NotAnInvolutionEnv(RightOnlyBandit):
    """A signed permutation that is no mirror: applied twice it negates the observation."""

    mirror_maps = _maps([1, 0], [1, -1], [0], [-1])


@pytest.mark.parametrize(("env", "kwargs", "message"), [
    (NotAnInvolutionEnv, {}, "involution"),
    (RightOnlyBandit, {"policy_kwargs": {"symmetric_actor": "yes"}}, "True or False"),
    (RightOnlyBandit, {"use_sde": True}, "gSDE"),
])
def test_what_cannot_be_made_symmetric_is_refused(env, kwargs, message):
    with pytest.raises(ValueError, match=message):
        CrossQ("MlpPolicy", env(), **{**SYMMETRIC, **kwargs})


def test_an_involution_check_does_not_refuse_mirrored_replay_alone():
    """Mirrored replay asks only for a signed permutation, as it did before the symmetric actor existed."""
    model = CrossQ("MlpPolicy", NotAnInvolutionEnv(), replay_buffer_class=MirrorReplayBuffer, **SMALL)
    assert model.replay_buffer.mirror and model.actor.mirror is None


def test_the_former_keyword_still_makes_the_actor_symmetric_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="symmetric_actor=True"):
        model = CrossQ("MlpPolicy", "HoneyBadger-TrackX-JTP-v0", symmetric_actor=True, **SMALL)
    assert model.actor.mirror is not None and model.policy_kwargs["symmetric_actor"]
    with pytest.raises(ValueError, match="True or False"):
        CrossQ("MlpPolicy", RightOnlyBandit(), symmetric_actor="yes")
