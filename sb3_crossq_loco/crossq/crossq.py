"""CrossQ (Bhatt et al., ICLR 2024) for Stable-Baselines3, tuned for on-robot learning on a CPU."""

from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule

from sb3_crossq_loco.crossq import losses, options
from sb3_crossq_loco.crossq.buffers import TensorReplayBuffer
from sb3_crossq_loco.crossq.engine import COMPILE_AUTO_MIN_UPDATES, UpdateEngine, optimizer_step
from sb3_crossq_loco.crossq.guard import FiniteUpdates, UpdateGuard
from sb3_crossq_loco.crossq.logs import TrainStats
from sb3_crossq_loco.crossq.onednn import largest_product, onednn_matmuls, resolve_use_onednn
from sb3_crossq_loco.crossq.policies import (
    ActionSpaceError,
    Actor,
    CrossQCritic,
    CrossQPolicy,
    MlpPolicy,
    MultiInputPolicy,
)
from sb3_crossq_loco.crossq.recommended import DEFAULTS_FROM, takes_config_defaults, with_config_callbacks

SelfCrossQ = TypeVar("SelfCrossQ", bound="CrossQ")

__all__ = ["COMPILE_AUTO_MIN_UPDATES", "CrossQ"]


class CrossQ(FiniteUpdates, OffPolicyAlgorithm):
    """CrossQ: Batch Normalization in Deep Reinforcement Learning for Greater Sample Efficiency and Simplicity
    (Bhatt et al., ICLR 2024), https://openreview.net/forum?id=PczQtTsTIX.

    SAC-style maximum-entropy actor-critic without target networks: the critics carry batch (re)normalisation
    layers whose statistics are taken over one joint forward pass of the current ``(o, a)`` and next
    ``(o', a' ~ pi(o'))`` pairs; the TD target uses the (detached) second half of that pass. Adam with
    beta1 = 0.5, automatic entropy tuning, the actor and the temperature updated every ``policy_delay`` critic
    updates. Acting and the actor loss use the running statistics; the critic update the batch's.

    A drop-in replacement of ``sb3_contrib.CrossQ`` (the same keywords; one update equal to float32 round-off),
    with the on-robot defaults of "Gait in Eight": learning rate 5e-3, batch 128, 1,000 random steps, 256 x 256
    actor and critics. :meth:`train` reads as the paper's update; how its gradients are computed (written out by
    hand, compiled) is :mod:`~sb3_crossq_loco.crossq.engine`'s business (the docs' speed page). After each
    :meth:`train` the logger holds ``train/critic_loss``, ``train/actor_loss``, ``train/ent_coef`` and
    ``train/ent_coef_loss``, means since the last dump (on an accelerator: written at :meth:`dump_logs` only).

    :param policy: The policy model to use (``"MlpPolicy"``, ``"MultiInputPolicy"`` or a :class:`CrossQPolicy`
        subclass)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Adam learning rate (a float, or a function of the remaining progress)
    :param buffer_size: Size of the replay buffer, in transitions
    :param learning_starts: Number of env steps with uniformly random actions before learning starts
    :param batch_size: Minibatch size of each gradient update (at least 2 with normalisation layers)
    :param gamma: Discount factor
    :param train_freq: Update the model every ``train_freq`` steps, or a tuple like ``(2, "episode")``
    :param gradient_steps: Gradient steps after each rollout (``-1``: as many as env steps in the rollout)
    :param action_noise: Additional action noise
    :param replay_buffer_class: Replay buffer class (``None``: :class:`TensorReplayBuffer` for flat ``Box``
        observations; :class:`MirrorReplayBuffer` and :class:`CommandRelabelingReplayBuffer` augment the samples,
        with the env's ``mirror_maps`` and ``command_relabeling``, which CrossQ reads and saves with the model)
    :param replay_buffer_kwargs: Keyword arguments of the replay buffer
    :param optimize_memory_usage: SB3's memory-efficient replay buffer variant
    :param n_steps: n-step returns (SB3's ``NStepReplayBuffer`` when above 1)
    :param ent_coef: Entropy coefficient; ``"auto"`` learns it from 1.0, ``"auto_0.1"`` from 0.1, a float fixes it
    :param target_entropy: Target entropy of the automatic tuning, ``"auto"`` = ``-dim(A)``
    :param policy_delay: Update the actor (and entropy coefficient) every ``policy_delay`` critic updates
    :param use_sde: Use generalized State Dependent Exploration
    :param sde_sample_freq: Sample a new gSDE noise matrix every n steps (-1: only at rollout start)
    :param use_sde_at_warmup: Use gSDE instead of uniform sampling before learning starts
    :param stats_window_size: Window size (episodes) of the rollout statistics
    :param tensorboard_log: Log location for tensorboard (if None, no logging)
    :param policy_kwargs: Keywords of the policy (:class:`CrossQPolicy`: ``net_arch``, ``n_critics``, ``norm``,
        ``batch_norm_momentum``, ``renorm_warmup_steps``, ``symmetric_actor`` with the env's ``mirror_maps``, ...)
    :param verbose: Verbosity level: 0 none, 1 info, 2 debug
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...); ``"auto"`` uses the GPU if available
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    :param n_threads: If given, ``torch.set_num_threads(n_threads)`` at construction (process-wide)
    :param use_compile: Compile the updates: ``"auto"`` from a :meth:`learn` call of ``COMPILE_AUTO_MIN_UPDATES``
        updates or more (``COMPILE_AUTO_MIN_UPDATES_WARM`` once this machine has compiled a model of the same layout),
        ``True`` always, ``False`` never (without a C++ compiler: a warning, then eager)
    :param use_fused_critic: Update the critic by hand-written gradients where it allows (``False``: autograd)
    :param use_fused_actor: The same for the actor
    :param use_onednn: Multiply the updates' float32 matrices with oneDNN instead of MKL (:mod:`.onednn`):
        ``"auto"`` on AMD CPUs, where it is about twice as fast for the paper's networks (not for small ones:
        ``onednn.AUTO_MIN_PRODUCT``), ``True`` on any CPU; either only where a check finds oneDNN's products
        float32-exact; ``False`` never
    :param mirror_augmentation: Deprecated: ``replay_buffer_class=MirrorReplayBuffer``
    :param symmetric_actor: Deprecated: ``policy_kwargs=dict(symmetric_actor=True)``
    :param command_relabeling: Deprecated: ``replay_buffer_class=CommandRelabelingReplayBuffer`` with
        ``replay_buffer_kwargs=dict(command_relabeling=p)``
    :param defaults_from: The config (a shipped one's name, or a YAML file) whose entry for ``env`` gives every
        keyword this call leaves out, and whose ``callback`` joins :meth:`learn`
        (:mod:`~sb3_crossq_loco.crossq.recommended`): so ``CrossQ("MlpPolicy", gym.make(env_id))`` is the
        shipped ``zoo_configs/crossq.yml`` on a HoneyBadger env. ``"crossq_paper"``: the paper's released setting.
        An env without an entry, or ``None``: the defaults above
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: CrossQPolicy
    actor: Actor
    critic: CrossQCritic

    @takes_config_defaults
    def __init__(
        self,
        policy: str | type[CrossQPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 5e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1_000,
        batch_size: int = 128,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        policy_delay: int = 3,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
        n_threads: int | None = None,
        use_compile: bool | str = "auto",
        use_fused_critic: bool = True,
        use_fused_actor: bool = True,
        use_onednn: bool | str = "auto",
        mirror_augmentation: bool | None = None,
        symmetric_actor: bool | None = None,
        command_relabeling: float | None = None,
        defaults_from: str | Path | None = DEFAULTS_FROM,
    ) -> None:
        options.check_keywords(policy_kwargs, batch_size, policy_delay, use_compile)
        legacy = options.legacy_options(mirror_augmentation, symmetric_actor, command_relabeling, use_sde)
        if n_threads is not None:
            th.set_num_threads(n_threads)
        self.n_threads = n_threads
        self.use_compile = use_compile
        self.use_fused_critic = use_fused_critic
        self.use_fused_actor = use_fused_actor
        self.use_onednn = use_onednn
        self._skipped_updates = 0
        super().__init__(
            policy, env, learning_rate, buffer_size, learning_starts, batch_size,
            1.0,  # tau: there are no target networks
            gamma, train_freq, gradient_steps, action_noise,
            replay_buffer_class=replay_buffer_class, replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage, n_steps=n_steps, policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size, tensorboard_log=tensorboard_log, verbose=verbose, device=device,
            seed=seed, use_sde=use_sde, sde_sample_freq=sde_sample_freq, use_sde_at_warmup=use_sde_at_warmup,
            supported_action_spaces=None,  # checked below, with an error that names the space
            support_multi_env=True,
        )
        # load() builds the model without an env first; its spaces arrive with the saved data
        action_space = getattr(self, "action_space", None)
        if action_space is not None and not isinstance(action_space, spaces.Box):
            raise ActionSpaceError(f"CrossQ needs a Box (continuous) action space, got {action_space}")
        self.__dict__.update(legacy)  # taken over by _setup_model, as the same keys of an older saved model
        self.target_entropy = target_entropy
        self.log_ent_coef: th.Tensor | None = None
        self.ent_coef = ent_coef
        self.ent_coef_optimizer: th.optim.Adam | None = None
        self.policy_delay = policy_delay
        self.defaults_from = defaults_from
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        options.adopt_legacy_options(self)
        if (
            self.replay_buffer_class is None
            and self.n_steps == 1
            and TensorReplayBuffer.supports(self.observation_space, self.action_space, self.optimize_memory_usage)
        ):
            self.replay_buffer_class = TensorReplayBuffer
        options.read_env_figures(self)
        super()._setup_model()
        self.policy.flatten_parameters()
        self.actor, self.critic = self.policy.actor, self.policy.critic
        if self.target_entropy == "auto":
            self.target_entropy = float(-np.prod(self.action_space.shape).astype(np.float32))  # type: ignore[attr-defined]
        else:
            self.target_entropy = float(self.target_entropy)
        if isinstance(self.ent_coef, str) and self.ent_coef.startswith("auto"):
            # The log of the coefficient is optimised (as SB3's SAC)
            init_value = options.initial_ent_coef(self.ent_coef)
            self.log_ent_coef = th.log(th.ones(1, device=self.device) * init_value).requires_grad_(True)
            # Adam with its default betas, as sb3_contrib (fused: same arithmetic, one kernel)
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1), fused=True)
        else:
            self.ent_coef_tensor = th.tensor(float(self.ent_coef), device=self.device)
        self._stats = TrainStats()
        # decided on the machine that runs the updates (a loaded model decides anew); older models had no keyword.
        # The critic's pass over (o, a) and (o', a') has 2 * batch_size rows
        largest = largest_product(getattr(self.critic, "linears", ()), 2 * self.batch_size)
        self._onednn = resolve_use_onednn(getattr(self, "use_onednn", "auto"), self.device, largest)
        self.engine = UpdateEngine(
            self, self.use_fused_critic, self.use_fused_actor,
            custom_critic_loss=type(self)._critic_loss is not CrossQ._critic_loss,
            custom_actor_loss=type(self)._actor_loss is not CrossQ._actor_loss,
        )
        if self.use_compile is True:
            self.engine.configure(compile_now=True)
        # Every optimiser step needs a finite loss and finite gradients; a refused step puts the running statistics
        # back (guard.py) and is counted in skipped_updates (saved with the model)
        self._guard = UpdateGuard({name: getattr(net, "norms", None) or () for name, net in (("actor", self.actor),
                                                                                         ("critic", self.critic))})
        self._skipped_updates = int(getattr(self, "_skipped_updates", 0))

    # ------------------------------------------------------------------------------------------------ the update
    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        """Do ``gradient_steps`` CrossQ updates: the critic at every one, the actor and the entropy coefficient
        every ``policy_delay``.

        :param gradient_steps: Number of updates
        :param batch_size: Minibatch size
        """
        if self._stats.critic is not None and "train/critic_loss" not in self.logger.name_to_value:
            self._stats.reset()  # someone else dumped the logger (an EvalCallback, a user): new means from here
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        with onednn_matmuls(self._onednn):
            self._updates(gradient_steps, batch_size)
        # SB3's logging contract: after each train() the logger holds the current losses, so every dump writes them,
        # whoever calls it. The means since the last dump cost one sync, which is free on the CPU; on an
        # accelerator the sync waits for the queued updates, so there they are written only at CrossQ's own dump.
        if self.device.type == "cpu":
            self._record_train_stats(reset=False)

    def _updates(self, gradient_steps: int, batch_size: int) -> None:
        """The body of :meth:`train`: ``gradient_steps`` updates."""
        for _ in range(gradient_steps):
            self._n_updates += 1
            obs, actions, next_obs, rewards, not_dones, discounts = self._sample_batch(batch_size)
            if self.use_sde:
                self.actor.reset_noise()
            ent_coef = self._ent_coef()
            # The critic: ONE forward pass of (o, a) and (o', a' ~ pi(o')) in training mode, so the normalisation
            # layers see both halves; the TD target from its detached second half, no target network
            noise = None if self.use_sde else th.randn(actions.shape, device=actions.device)
            critic_loss = self.engine.critic_grad(obs, actions, next_obs, rewards, not_dones, discounts, ent_coef,
                                                  noise)
            if self._step_if_finite("critic", self.critic.optimizer, (critic_loss,), self.critic):
                self._stats.add_critic(critic_loss, ent_coef)
            # The actor and the temperature, every policy_delay critic updates: the critics with their running
            # statistics, their own weights frozen
            if self._n_updates % self.policy_delay == 0:
                noise = None if self.use_sde else th.randn(actions.shape, device=self.device)
                actor_loss, log_prob = self.engine.actor_grad(obs, ent_coef, noise)
                ent_coef_loss = self._ent_coef_grad(log_prob)
                # both step or neither: the temperature's gradient is the actor's log-probabilities
                if self._step_if_finite("actor", self.actor.optimizer, (actor_loss, ent_coef_loss, self._ent_grad()),
                                        self.actor):
                    if self.ent_coef_optimizer is not None:
                        optimizer_step(self.ent_coef_optimizer)
                    self._stats.add_actor(actor_loss, ent_coef_loss)
            self._guard.update_done()

    def _critic_loss(
        self,
        obs: Any,
        actions: th.Tensor,
        next_obs: Any,
        rewards: th.Tensor,
        not_dones: th.Tensor,
        discounts: float | th.Tensor,
        ent_coef: th.Tensor,
        noise: th.Tensor | None,
    ) -> th.Tensor:
        """CrossQ's critic loss, :func:`.losses.critic_loss`, with its arguments (a subclass may override it: its
        gradient is then taken by autograd).
        """
        return losses.critic_loss(self.actor, self.critic, obs, actions, next_obs, rewards, not_dones, discounts,
                                  ent_coef, noise)

    def _actor_loss(self, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """CrossQ's actor loss, :func:`.losses.actor_loss` (overridable as :meth:`_critic_loss`)."""
        return losses.actor_loss(self.actor, self.critic, obs, ent_coef, noise)

    def _ent_coef(self) -> th.Tensor:
        """:return: the entropy coefficient alpha, detached."""
        if self.log_ent_coef is not None:
            return th.exp(self.log_ent_coef.detach())
        return self.ent_coef_tensor

    def _ent_coef_grad(self, log_prob: th.Tensor) -> th.Tensor:
        """Set the gradient of the temperature's loss ``-mean(log(alpha) (log pi + target entropy))``.

        :param log_prob: ``log pi(a|o)`` of the actor's update, detached
        :return: the loss (0 with a fixed coefficient)
        """
        if self.log_ent_coef is None:
            return th.zeros((), device=self.device)
        with th.no_grad():
            self.log_ent_coef.grad = -(log_prob + self.target_entropy).mean().reshape(1)
            return -(self.log_ent_coef * (log_prob + self.target_entropy)).mean()

    def _ent_grad(self) -> th.Tensor | None:
        return None if self.log_ent_coef is None else self.log_ent_coef.grad

    def _sample_batch(self, batch_size: int) -> tuple[Any, th.Tensor, Any, th.Tensor, th.Tensor, Any]:
        """One replay batch (augmented by the replay buffer, if it is an :class:`AugmentedReplayBuffer`).

        :param batch_size: Batch size
        :return: ``(obs, actions, next_obs, rewards, not_dones, discounts)``; ``discounts`` is a float or a
            ``(B, 1)`` tensor (n-step returns)
        """
        buffer = self.replay_buffer
        if isinstance(buffer, TensorReplayBuffer) and self._vec_normalize_env is None:
            obs, actions, next_obs, rewards, not_dones = buffer.sample_tensors(batch_size)
            return obs, actions, next_obs, rewards, not_dones, self.gamma
        data = buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
        discounts = data.discounts if data.discounts is not None else self.gamma
        return data.observations, data.actions, data.next_observations, data.rewards, 1.0 - data.dones, discounts

    # ------------------------------------------------------------------------------------------------ logging
    def _record_train_stats(self, reset: bool = True) -> None:
        """Write the means of the losses since the last dump to the logger (one device sync), and the counters.

        :param reset: Start new sums afterwards (at a dump); ``False`` after a ``train()`` call
        """
        self._stats.record(self.logger, tuned=self.ent_coef_optimizer is not None)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/skipped_updates", self.skipped_updates)
        if reset:
            self._stats.reset()

    def dump_logs(self) -> None:
        """Write the training statistics (means since the last dump), then SB3's rollout statistics."""
        self._record_train_stats()
        super().dump_logs()

    # ------------------------------------------------------------------------------------------------ acting
    def _sample_action(
        self,
        learning_starts: int,
        action_noise: ActionNoise | None = None,
        n_envs: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Action of the exploration policy: uniform before ``learning_starts``, else a sample of the actor (running
        normalisation statistics), computed without ``predict``'s overhead.

        :param learning_starts: Number of steps before learning for the warm-up phase
        :param action_noise: Optional additional action noise
        :param n_envs: Number of envs
        :return: The action for the env (in its bounds) and the scaled action in [-1, 1] for the replay buffer
        """
        warmup = self.num_timesteps < learning_starts and not (self.use_sde and self.use_sde_at_warmup)
        if warmup or not self.actor._flat or self._last_obs is None:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        with th.inference_mode():
            obs = th.as_tensor(self._last_obs, device=self.device).reshape(n_envs, -1)
            # the actor's flat output in the action space's own shape (a (2, 2) Box acts as such)
            scaled_action = self.actor(obs).cpu().numpy().reshape(n_envs, *self.action_space.shape)
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled_action), scaled_action

    # ------------------------------------------------------------------------------------------------ learning
    def learn(
        self: SelfCrossQ,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "CrossQ",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfCrossQ:
        """Learn for ``total_timesteps`` env steps (same as SB3's ``learn``).

        :param total_timesteps: Number of env steps (over all envs)
        :param callback: Callback(s) called at every step; the config entry's (``config_callback``, from
            ``defaults_from``) come first, except those of a class among these
        :param log_interval: Log every ``log_interval`` episodes
        :param tb_log_name: Name of the tensorboard run
        :param reset_num_timesteps: Whether to reset the step counter
        :param progress_bar: Display a progress bar (needs tqdm and rich)
        :return: The trained model
        """
        if self.use_compile == "auto":
            self.engine.compile_if_worth(total_timesteps, reset_num_timesteps)
        callback = with_config_callbacks(callback, getattr(self, "config_callback", None))
        return super().learn(total_timesteps=total_timesteps, callback=callback, log_interval=log_interval,
                             tb_log_name=tb_log_name, reset_num_timesteps=reset_num_timesteps,
                             progress_bar=progress_bar)

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """SB3's ``load_replay_buffer``; a buffer saved as another of this package's buffer classes (an older
        version's, or before the config changed) is taken over by the model's class in place, its transitions kept.

        :param path: the saved buffer
        :param truncate_last_traj: as SB3's
        """
        super().load_replay_buffer(path, truncate_last_traj)
        options.adopt_replay_buffer(self)

    # ------------------------------------------------------------------------------------------------ saving
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor", "critic", "_stats", "engine",
                "_guard", "_onednn"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "actor.optimizer", "critic.optimizer"]
        if self.ent_coef_optimizer is not None:
            saved_pytorch_variables = ["log_ent_coef"]
            state_dicts.append("ent_coef_optimizer")
        else:
            saved_pytorch_variables = ["ent_coef_tensor"]
        return state_dicts, saved_pytorch_variables

