"""One CrossQ update of ``sb3_crossq_loco.CrossQ`` equals one of ``sb3_contrib.CrossQ`` (same weights, same batch)."""

import pytest
import sb3_contrib
import torch as th
from helpers import SpacesOnly, fixed_batches
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.crossq.policies import convert_sb3_contrib_state_dict

OBS_DIM, ACT_DIM, BATCH = 7, 3, 32
N_UPDATES = 4  # > 1: Adam's first step does not depend on beta1 or on the gradient scale


def spaces_only():
    return SpacesOnly(OBS_DIM, ACT_DIM)


def make_batches(n, seed=0):
    return fixed_batches(n, BATCH, OBS_DIM, ACT_DIM, seed)


def make_pair(policy_kwargs, ours_policy_kwargs=None, **kwargs):
    common = dict(learning_rate=3e-3, batch_size=BATCH, learning_starts=0, policy_delay=1, seed=0, **kwargs)
    ref = sb3_contrib.CrossQ("MlpPolicy", spaces_only(), policy_kwargs=policy_kwargs, **common)
    ours = CrossQ("MlpPolicy", spaces_only(), policy_kwargs=ours_policy_kwargs or policy_kwargs, **common)
    ours.policy.load_sb3_contrib_state_dict(ref.policy.state_dict())
    for model in (ref, ours):
        model.set_logger(Logger(folder=None, output_formats=[]))
    return ref, ours


def run_updates(ref, ours, batches):
    """Feed the same batches to both; return the logged values of each update."""
    logs = []
    for i, (obs, actions, next_obs, dones, rewards) in enumerate(batches):
        samples = ReplayBufferSamples(obs, actions, next_obs, dones, rewards)
        ref.replay_buffer.sample = lambda *args, samples=samples, **kwargs: samples
        th.manual_seed(100 + i)
        ref.train(gradient_steps=1, batch_size=BATCH)
        ours._sample_batch = lambda batch_size, b=(obs, actions, next_obs, rewards, 1 - dones, ours.gamma): b
        th.manual_seed(100 + i)
        ours.train(gradient_steps=1, batch_size=BATCH)
        ours._record_train_stats()
        keys = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss")
        logs.append({k: (ref.logger.name_to_value[k], ours.logger.name_to_value[k]) for k in keys})
    return logs


def max_param_error(ref, ours):
    expected = convert_sb3_contrib_state_dict(ref.policy.state_dict(), ours.policy)
    actual = ours.policy.state_dict()
    assert set(expected) == set(actual)
    errors = {k: (expected[k].double() - actual[k].double()).abs().max().item() for k in expected}
    errors["log_ent_coef"] = (ref.log_ent_coef - ours.log_ent_coef).abs().max().item()
    return errors


CONFIGS = {
    # sb3_contrib's normalisation is BatchRenorm: plain batch norm during its warm-up...
    "batch_norm_phase": dict(net_arch=dict(pi=[32, 32], qf=[48, 48])),
    # ... and renormalisation after it (active from the 3rd training-mode call of each layer on)
    "batch_renorm_active": dict(net_arch=[32, 32], renorm_warmup_steps=1),
    "no_normalisation": dict(net_arch=[32, 32], batch_norm=False),
    "three_critics_tanh": dict(net_arch=[24, 24, 24], n_critics=3, activation_fn=th.nn.Tanh),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_same_update_as_sb3_contrib(name):
    policy_kwargs = CONFIGS[name]
    ref, ours = make_pair(policy_kwargs)
    normalised = policy_kwargs.get("batch_norm", True) and policy_kwargs.get("activation_fn") is None
    # the hand-written updates are what is compared
    assert ours.engine.fused_critic == ours.engine.fused_actor == normalised
    logs = run_updates(ref, ours, make_batches(N_UPDATES))
    for log in logs:
        for key, (expected, actual) in log.items():
            assert actual == pytest.approx(expected, rel=1e-5, abs=1e-6), key
    errors = max_param_error(ref, ours)
    worst = max(errors, key=errors.get)
    assert errors[worst] < 1e-5, (worst, errors[worst])
    if "renorm_warmup_steps" in policy_kwargs:
        assert ours.critic.norms[0].n_updates == N_UPDATES
        assert ours.critic.norms[0]._renorm_active


def test_named_sb3_contrib_norm_matches_ours():
    """norm="batch_norm" (ours) is sb3_contrib's BatchRenorm kept in its warm-up phase."""
    ref, ours = make_pair(
        dict(net_arch=[32, 32], renorm_warmup_steps=10**9), dict(net_arch=[32, 32], norm="batch_norm")
    )
    run_updates(ref, ours, make_batches(N_UPDATES))
    assert max(max_param_error(ref, ours).values()) < 1e-5


def test_parity_test_detects_wrong_beta1():
    """The comparison is sensitive: Adam with beta1 = 0.9 instead of 0.5 gives different parameters."""
    kwargs = dict(net_arch=[32, 32])
    ref, ours = make_pair(kwargs, dict(kwargs, optimizer_kwargs=dict(betas=(0.9, 0.999))))
    run_updates(ref, ours, make_batches(N_UPDATES))
    assert max(max_param_error(ref, ours).values()) > 1e-4


class SeparatePassesCrossQ(CrossQ):
    """A wrong CrossQ: the critic sees (o, a) and (o', a') in two passes, with separate batch statistics."""

    def _critic_loss(self, obs, actions, next_obs, rewards, not_dones, discounts, ent_coef, noise):
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(next_obs, train=False, noise=noise)
        current_q = self.critic.q_values(th.cat([obs, actions], dim=1), train=True)
        with th.no_grad():
            next_q = self.critic.q_values(th.cat([next_obs, next_actions], dim=1), train=True)
            target = rewards + not_dones * discounts * (next_q.min(dim=0).values - ent_coef * next_log_prob[:, None])
        return 0.5 * ((current_q - target) ** 2).mean(dim=(1, 2)).sum()


def test_parity_test_detects_missing_joint_pass():
    kwargs = dict(net_arch=[32, 32])
    ref, _ = make_pair(kwargs)
    wrong = SeparatePassesCrossQ(
        "MlpPolicy",
        spaces_only(),
        learning_rate=3e-3,
        batch_size=BATCH,
        learning_starts=0,
        policy_delay=1,
        policy_kwargs=kwargs,
        seed=0,
    )
    wrong.policy.load_sb3_contrib_state_dict(ref.policy.state_dict())
    wrong.set_logger(Logger(folder=None, output_formats=[]))
    logs = run_updates(ref, wrong, make_batches(1))
    expected, actual = logs[0]["train/critic_loss"]
    assert abs(actual - expected) > 1e-4 * abs(expected)
