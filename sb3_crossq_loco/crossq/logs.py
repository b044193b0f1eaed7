"""What CrossQ writes to SB3's logger about its updates: the means of the losses since the last dump."""

import torch as th
from stable_baselines3.common.logger import Logger

__all__ = ["TrainStats"]


class TrainStats:
    """Sums of ``(critic_loss, ent_coef)`` and of ``(actor_loss, ent_coef_loss)`` over the updates since the last
    dump, kept as tensors: adding an update's costs no device sync, reading the means (:meth:`record`) one.
    """

    def __init__(self) -> None:
        self.critic: th.Tensor | None = None
        self.actor: th.Tensor | None = None
        self.n_critic = self.n_actor = 0

    def reset(self) -> None:
        """Start new sums (after a dump)."""
        self.critic = self.actor = None
        self.n_critic = self.n_actor = 0

    def add_critic(self, critic_loss: th.Tensor, ent_coef: th.Tensor) -> None:
        """Add a critic step's loss and the entropy coefficient it used."""
        self.critic = _add(self.critic, critic_loss, ent_coef)
        self.n_critic += 1

    def add_actor(self, actor_loss: th.Tensor, ent_coef_loss: th.Tensor) -> None:
        """Add an actor step's loss and the temperature's."""
        self.actor = _add(self.actor, actor_loss, ent_coef_loss)
        self.n_actor += 1

    def record(self, logger: Logger, tuned: bool) -> None:
        """Write the means to ``logger``: ``train/critic_loss``, ``train/ent_coef``, ``train/actor_loss`` and, if the
        coefficient is tuned, ``train/ent_coef_loss`` (those with no update since the last dump are left out).

        :param logger: SB3's logger
        :param tuned: the entropy coefficient is learnt (``ent_coef="auto..."``)
        """
        if self.critic is not None:
            critic_loss, ent_coef = (self.critic / self.n_critic).tolist()
            logger.record("train/ent_coef", ent_coef)
            logger.record("train/critic_loss", critic_loss)
        if self.actor is not None:
            actor_loss, ent_coef_loss = (self.actor / self.n_actor).tolist()
            logger.record("train/actor_loss", actor_loss)
            if tuned:
                logger.record("train/ent_coef_loss", ent_coef_loss)


def _add(total: th.Tensor | None, first: th.Tensor, second: th.Tensor) -> th.Tensor:
    pair = th.stack([first.detach().reshape(()), second.detach().reshape(())])
    return pair if total is None else total + pair
