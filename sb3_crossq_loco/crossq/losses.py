"""CrossQ's losses (Bhatt et al., ICLR 2024), as functions of the networks: what :class:`~sb3_crossq_loco.CrossQ`'s
update and the update engines (:mod:`sb3_crossq_loco.crossq.engine`) share.
"""

from typing import Any

import torch as th

from sb3_crossq_loco.crossq.policies import Actor, CrossQCritic

__all__ = ["actor_loss", "critic_loss", "joint_critic_input", "td_target"]


def joint_critic_input(
    actor: Actor, critic: CrossQCritic, obs: Any, actions: th.Tensor, next_obs: Any, noise: th.Tensor | None
) -> tuple[th.Tensor, th.Tensor]:
    """The critic's input for ONE joint pass of (o, a) and (o', a' ~ pi(o')), so that the batch statistics are those of
    the mixture; a' is drawn from the actor with its running statistics.

    :param actor: The actor
    :param critic: The critic ensemble
    :param obs: Observations (tensor or dict of tensors)
    :param actions: Actions in [-1, 1]
    :param next_obs: Next observations
    :param noise: Standard normal noise of a' ~ pi(o') (``None``: drawn inside)
    :return: ``cat(features, actions)`` of the current rows then the next rows, ``(2B, features + A)``, and
        ``log pi(a'|o')``, ``(B, 1)``
    """
    with th.no_grad():
        next_actions, next_log_prob = actor.action_log_prob(next_obs, train=False, noise=noise)
    if isinstance(obs, dict):
        all_obs = {key: th.cat([obs[key], next_obs[key]]) for key in obs}
    else:
        all_obs = th.cat([obs, next_obs])
    features = critic.features(all_obs)
    return th.cat([features, th.cat([actions, next_actions])], dim=1), next_log_prob.unsqueeze(1)


def td_target(
    next_q: th.Tensor,
    next_log_prob: th.Tensor,
    rewards: th.Tensor,
    not_dones: th.Tensor,
    discounts: float | th.Tensor,
    ent_coef: th.Tensor,
) -> th.Tensor:
    """CrossQ's TD target ``y = r + gamma (1 - d) (min_i Q_i(o', a') - alpha log pi(a'|o'))``.

    :param next_q: Q-values of the next rows, ``(n_critics, B, 1)``
    :param next_log_prob: ``log pi(a'|o')``, ``(B, 1)``
    :param rewards: Rewards ``(B, 1)``
    :param not_dones: ``1 - done * (1 - timeout)``, ``(B, 1)``
    :param discounts: Discount factor(s)
    :param ent_coef: Entropy coefficient alpha
    :return: The target, ``(B, 1)``
    """
    next_v = next_q.min(dim=0).values - ent_coef * next_log_prob
    return rewards + not_dones * discounts * next_v


def critic_loss(
    actor: Actor,
    critic: CrossQCritic,
    obs: Any,
    actions: th.Tensor,
    next_obs: Any,
    rewards: th.Tensor,
    not_dones: th.Tensor,
    discounts: float | th.Tensor,
    ent_coef: th.Tensor,
    noise: th.Tensor | None,
) -> th.Tensor:
    """The critic loss: one joint pass in training mode (it updates the critic's running statistics), the target from
    its detached second half, no target network.

    :param actor: The actor
    :param critic: The critic ensemble
    :param obs: Observations
    :param actions: Actions in [-1, 1]
    :param next_obs: Next observations
    :param rewards: Rewards ``(B, 1)``
    :param not_dones: ``1 - done * (1 - timeout)``, ``(B, 1)``
    :param discounts: Discount factor(s)
    :param ent_coef: Entropy coefficient alpha (detached)
    :param noise: Standard normal noise of a' ~ pi(o') (``None``: drawn inside)
    :return: ``0.5 * sum_i mean((Q_i(o, a) - y)^2)``
    """
    batch_size = actions.shape[0]
    x, next_log_prob = joint_critic_input(actor, critic, obs, actions, next_obs, noise)
    all_q = critic.q_values(x, train=True)
    current_q, next_q = all_q[:, :batch_size], all_q[:, batch_size:]
    with th.no_grad():
        target_q = td_target(next_q, next_log_prob, rewards, not_dones, discounts, ent_coef)
    return 0.5 * ((current_q - target_q) ** 2).mean(dim=(1, 2)).sum()


def actor_loss(
    actor: Actor, critic: CrossQCritic, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None
) -> tuple[th.Tensor, th.Tensor]:
    """The actor loss: the actor in training mode, the critics with their running statistics and no gradient of
    their own.

    :param actor: The actor
    :param critic: The critic ensemble
    :param obs: Observations
    :param ent_coef: Entropy coefficient alpha (detached)
    :param noise: Standard normal noise of a ~ pi(o) (``None``: drawn inside)
    :return: ``mean(alpha log pi(a|o) - min_i Q_i(o, a))`` and ``log pi(a|o)``, ``(B, 1)``
    """
    actions_pi, log_prob = actor.action_log_prob(obs, train=True, noise=noise)
    log_prob = log_prob.unsqueeze(1)
    q_pi = critic.q_values(th.cat([critic.features(obs), actions_pi], dim=1), train=False, detach_params=True)
    return (ent_coef * log_prob - q_pi.min(dim=0).values).mean(), log_prob
