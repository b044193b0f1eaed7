"""The hand-written critic update (``sb3_crossq_loco.crossq.fused``) equals the autograd one."""

import numpy as np
import pytest
import torch as th
from conftest import SpacesOnly, fixed_batches
from stable_baselines3.common.logger import Logger

from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.crossq import fused

OBS_DIM, ACT_DIM, BATCH = 9, 4, 48


def spaces_only():
    return SpacesOnly(OBS_DIM, ACT_DIM)


def make_batches(n, seed=0):
    """Batches ``(obs, actions, next_obs, rewards, not_dones)``, with a constant feature (as a velocity command)."""
    batches = fixed_batches(n, BATCH, OBS_DIM, ACT_DIM, seed, constant_feature=True)
    return [(obs, actions, next_obs, rewards, 1.0 - dones) for obs, actions, next_obs, dones, rewards in batches]


def make_model(policy_kwargs, **kwargs):
    model = CrossQ(
        "MlpPolicy",
        spaces_only(),
        learning_rate=3e-3,
        batch_size=BATCH,
        learning_starts=0,
        policy_delay=2,
        seed=0,
        policy_kwargs=policy_kwargs,
        **kwargs,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def run(model, batches):
    """Feed the batches; return the logged critic loss after each update."""
    losses = []
    for i, batch in enumerate(batches):
        model._sample_batch = lambda batch_size, b=batch: (*b, model.gamma)
        th.manual_seed(100 + i)
        model.train(gradient_steps=1, batch_size=BATCH)
        model._record_train_stats()
        losses.append(model.logger.name_to_value["train/critic_loss"])
    return losses


def max_state_error(a, b):
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    return max((sa[k].double() - sb[k].double()).abs().max().item() for k in sa)


CONFIGS = {
    "batch_norm_phase": dict(net_arch=[32, 32]),
    "batch_renorm_active": dict(net_arch=[32, 32], renorm_warmup_steps=1),
    "norm_batch_norm_three_layers_three_critics": dict(net_arch=[24, 40, 24], n_critics=3, norm="batch_norm"),
    "batch_renorm_tight_clips": dict(net_arch=[32, 32], renorm_warmup_steps=1, renorm_rmax=1.1, renorm_dmax=0.1),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_fused_critic_update_equals_autograd(name):
    """Same losses, parameters, running statistics and step counters after 6 updates (3 of them with the actor)."""
    ours = make_model(CONFIGS[name])
    ref = make_model(CONFIGS[name], use_fused_critic=False)
    assert ours._fused_critic and not ref._fused_critic
    ref.policy.load_state_dict(ours.policy.state_dict())
    batches = make_batches(6)
    for expected, actual in zip(run(ref, batches), run(ours, batches)):
        assert actual == pytest.approx(expected, rel=1e-5)
    assert max_state_error(ref, ours) < 2e-5
    assert (
        [n.n_updates for n in ours.critic.norms]
        == [n.n_updates for n in ref.critic.norms]
        == [6] * len(ours.critic.norms)
    )
    if "renorm_warmup_steps" in CONFIGS[name]:
        assert all(n._renorm_active for n in ours.critic.norms)


def test_fused_gradient_matches_autograd_directly():
    """One call of critic_loss_and_grad: loss and every parameter gradient as autograd's, to float32 round-off."""
    model = make_model(dict(net_arch=[32, 32], renorm_warmup_steps=2))
    critic = model.critic
    obs, actions, next_obs, rewards, not_dones = make_batches(1)[0]
    x = th.cat([th.cat([obs, next_obs]), th.cat([actions, actions.flip(0)])], dim=1)

    def target(next_q):
        return rewards + not_dones * 0.99 * next_q.min(dim=0).values

    for _ in range(3):  # the third call renormalises
        state = {k: v.clone() for k, v in critic.state_dict().items()}
        all_q = critic.q_values(x, train=True)
        loss = 0.5 * ((all_q[:, :BATCH] - target(all_q[:, BATCH:].detach())) ** 2).mean(dim=(1, 2)).sum()
        critic.flat_grad.zero_()
        loss.backward()
        expected_grad = critic.flat_grad.clone()
        expected_state = {k: v.clone() for k, v in critic.state_dict().items()}
        critic.load_state_dict(state)
        with th.no_grad():
            fused_loss = fused.critic_loss_and_grad(critic, x, BATCH, target)
        assert fused_loss.item() == pytest.approx(loss.item(), rel=1e-6)
        scale = expected_grad.abs().max().item()
        assert (critic.flat_grad - expected_grad).abs().max().item() < 1e-5 * scale
        for key, value in critic.state_dict().items():
            assert th.allclose(value.double(), expected_state[key].double(), rtol=1e-5, atol=1e-6), key


def test_equality_test_detects_a_wrong_variance(monkeypatch):
    """The comparison is sensitive: the biased batch variance (divide by M, not M - 1) is caught."""
    original = fused._normalise

    def biased(norm, h, layer):
        m = h.shape[-2]
        original(norm, h * np.sqrt((m - 1) / m) + h.mean(dim=-2, keepdim=True) * (1 - np.sqrt((m - 1) / m)), layer)
        layer.h = h

    ours = make_model(CONFIGS["batch_norm_phase"])
    ref = make_model(CONFIGS["batch_norm_phase"], use_fused_critic=False)
    ref.policy.load_state_dict(ours.policy.state_dict())
    monkeypatch.setattr(fused, "_normalise", biased)
    batches = make_batches(2)
    run(ref, batches)
    run(ours, batches)
    assert max_state_error(ref, ours) > 1e-4


class OwnLossCrossQ(CrossQ):
    """A subclass with its own critic loss: it must get the autograd path, which calls that loss."""

    def _critic_loss(self, *args, **kwargs):
        return 2.0 * super()._critic_loss(*args, **kwargs)


@pytest.mark.parametrize(
    "factory, expected",
    [
        (lambda: make_model(dict(net_arch=[32, 32])), True),
        (lambda: make_model(dict(net_arch=[32, 32], activation_fn=th.nn.Tanh)), False),
        (lambda: make_model(dict(net_arch=[32, 32], batch_norm=False)), False),
        (lambda: make_model(dict(net_arch=[32, 32]), use_fused_critic=False), False),
        (lambda: make_model(dict(net_arch=[32, 32]), use_compile=True), False),
        (
            lambda: OwnLossCrossQ("MlpPolicy", spaces_only(), batch_size=BATCH, policy_kwargs=dict(net_arch=[32, 32])),
            False,
        ),
    ],
    ids=["default", "tanh", "no_norm", "disabled", "compiled", "own_loss"],
)
def test_fused_path_only_where_it_applies(factory, expected):
    assert factory()._fused_critic is expected


def test_fused_path_survives_save_and_load(tmp_path):
    model = make_model(dict(net_arch=[32, 32]))
    run(model, make_batches(2))
    model.save(tmp_path / "model.zip")
    loaded = CrossQ.load(tmp_path / "model.zip", env=spaces_only())
    loaded.set_logger(Logger(folder=None, output_formats=[]))
    assert loaded._fused_critic
    batches = make_batches(2, seed=1)
    assert run(loaded, batches) == pytest.approx(run(model, batches), rel=1e-6)
