"""CrossQ (Bhatt et al., ICLR 2024) for Stable-Baselines3, tuned for on-robot learning on a CPU."""

import types
import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TrainFrequencyUnit

from sb3_crossq_loco.crossq.buffers import TensorReplayBuffer
from sb3_crossq_loco.crossq.fused import (
    actor_loss_and_grad,
    critic_loss_and_grad,
    supports_fused_actor,
    supports_fused_critic,
)
from sb3_crossq_loco.crossq.guard import UpdateGuard, non_finite_tensors
from sb3_crossq_loco.crossq.policies import (
    NORMS,
    ActionSpaceError,
    Actor,
    CrossQCritic,
    CrossQPolicy,
    MlpPolicy,
    MultiInputPolicy,
)

COMPILE_AUTO_MIN_UPDATES = 10_000
"""With ``use_compile="auto"``, a :meth:`CrossQ.learn` call that will do at least this many updates compiles them."""

SelfCrossQ = TypeVar("SelfCrossQ", bound="CrossQ")

__all__ = ["CrossQ"]


class CrossQ(OffPolicyAlgorithm):
    """CrossQ: Batch Normalization in Deep Reinforcement Learning for Greater Sample Efficiency and Simplicity
    (Bhatt et al., ICLR 2024), https://openreview.net/forum?id=PczQtTsTIX.

    SAC-style maximum-entropy actor-critic without target networks: the critics carry batch (re)normalisation
    layers whose statistics are taken over one joint forward pass of the current ``(o, a)`` and next
    ``(o', a' ~ pi(o'))`` pairs; the TD target uses the (detached) second half of that pass. Adam with
    beta1 = 0.5, automatic entropy tuning, the actor and the temperature updated every ``policy_delay`` critic
    updates. Acting and the actor loss use the running statistics; the critic update the batch's.

    A drop-in replacement of ``sb3_contrib.CrossQ`` (the same keywords; one update equal to float32 round-off),
    with the on-robot defaults of "Gait in Eight": learning rate 5e-3, batch 128, 1,000 random steps, 256 x 256
    actor and critics. The updates are written out by hand and compiled for long runs (the docs' speed page). After
    each :meth:`train` the logger holds ``train/critic_loss``, ``train/actor_loss``, ``train/ent_coef`` and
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
        observations)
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
        ``batch_norm_momentum``, ``renorm_warmup_steps``, ...)
    :param verbose: Verbosity level: 0 none, 1 info, 2 debug
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...); ``"auto"`` uses the GPU if available
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    :param n_threads: If given, ``torch.set_num_threads(n_threads)`` at construction (process-wide)
    :param use_compile: Compile the updates: ``"auto"`` from a :meth:`learn` call of ``COMPILE_AUTO_MIN_UPDATES``
        updates or more, ``True`` always, ``False`` never (without a C++ compiler: a warning, then eager)
    :param use_fused_critic: Update the critic by hand-written gradients where it allows (``False``: autograd)
    :param use_fused_actor: The same for the actor
    :param mirror_augmentation: Mirror each replayed transition with probability 1/2 by the env's ``mirror_maps``
        (off in the paper's CrossQ)
    :param symmetric_actor: Make the actor mirror-equivariant, ``pi(M o) = M pi(o)``, by the same maps (off)
    :param command_relabeling: Share of each replay batch given a new velocity command and its reward, by the env's
        ``command_relabeling`` (0 in the paper's CrossQ)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: CrossQPolicy
    actor: Actor
    critic: CrossQCritic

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
        mirror_augmentation: bool = False,
        symmetric_actor: bool = False,
        command_relabeling: float = 0.0,
    ) -> None:
        kwargs = policy_kwargs or {}
        norm = kwargs.get("norm", "batch_renorm")
        if norm not in NORMS:
            raise ValueError(f"Unknown norm {norm!r} in policy_kwargs: expected one of {NORMS}")
        if kwargs.get("batch_norm", True) and batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 with batch normalisation (batch statistics), got {batch_size}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {policy_delay}")
        if use_compile not in (True, False, "auto"):
            raise ValueError(f"use_compile must be True, False or 'auto', got {use_compile!r}")
        if n_threads is not None:
            th.set_num_threads(n_threads)
        self.n_threads = n_threads
        self.use_compile = use_compile
        self._compile_broken = False
        self._own_code = False  # compile copies of the update functions that no other model shares
        self._gamma_tensor: tuple[float, th.Tensor] | None = None
        self.use_fused_critic = use_fused_critic
        self.use_fused_actor = use_fused_actor
        if not isinstance(mirror_augmentation, bool):
            raise ValueError(f"mirror_augmentation must be True or False, got {mirror_augmentation!r}")
        self.mirror_augmentation = mirror_augmentation
        if not isinstance(symmetric_actor, bool):
            raise ValueError(f"symmetric_actor must be True or False, got {symmetric_actor!r}")
        if symmetric_actor and use_sde:
            raise ValueError("symmetric_actor=True does not work with gSDE (use_sde=True): its noise is not mirrored")
        self.symmetric_actor = symmetric_actor
        self.mirror_arrays: tuple[np.ndarray, ...] | None = None  # (obs perm, obs sign, action perm, action sign)
        self._skipped_updates = 0
        if isinstance(command_relabeling, bool) or not (
            isinstance(command_relabeling, (int, float)) and 0.0 <= command_relabeling <= 1.0
        ):
            raise ValueError(f"command_relabeling must be a fraction in [0, 1], got {command_relabeling!r}")
        self.command_relabeling = float(command_relabeling)
        self.relabel_spec: Any = None  # the env's command_relabeling, saved with the model
        self._relabel_index: th.Tensor | None = None
        self._relabel_scale: th.Tensor | None = None
        self._mirror: tuple[th.Tensor, ...] | None = None
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            1.0,  # tau: there are no target networks
            gamma,
            train_freq,
            gradient_steps,
            action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            supported_action_spaces=None,  # checked below, with an error that names the space
            support_multi_env=True,
        )
        # load() builds the model without an env first; its spaces arrive with the saved data
        action_space = getattr(self, "action_space", None)
        if action_space is not None and not isinstance(action_space, spaces.Box):
            raise ActionSpaceError(f"CrossQ needs a Box (continuous) action space, got {action_space}")
        self.target_entropy = target_entropy
        self.log_ent_coef: th.Tensor | None = None
        self.ent_coef = ent_coef
        self.ent_coef_optimizer: th.optim.Adam | None = None
        self.policy_delay = policy_delay
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if (
            self.replay_buffer_class is None
            and self.n_steps == 1
            and TensorReplayBuffer.supports(self.observation_space, self.action_space, self.optimize_memory_usage)
        ):
            self.replay_buffer_class = TensorReplayBuffer
        self._setup_relabeling()
        super()._setup_model()
        self._setup_mirror()
        self.policy.flatten_parameters()
        self._create_aliases()
        if self.target_entropy == "auto":
            self.target_entropy = float(-np.prod(self.action_space.shape).astype(np.float32))  # type: ignore[attr-defined]
        else:
            self.target_entropy = float(self.target_entropy)
        if isinstance(self.ent_coef, str) and self.ent_coef.startswith("auto"):
            init_value = 1.0
            if "_" in self.ent_coef:
                init_value = float(self.ent_coef.split("_")[1])
                if init_value <= 0.0:
                    raise ValueError(f"The initial value of ent_coef must be > 0, got {init_value}")
            # The log of the coefficient is optimised (as SB3's SAC)
            self.log_ent_coef = th.log(th.ones(1, device=self.device) * init_value).requires_grad_(True)
            # Adam with its default betas, as sb3_contrib (fused: same arithmetic, one kernel)
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1), fused=True)
        else:
            self.ent_coef_tensor = th.tensor(float(self.ent_coef), device=self.device)
        self._reset_stats()
        self._setup_compile()
        self._setup_guard()

    def _setup_guard(self) -> None:
        """The update guard (:class:`~sb3_crossq_loco.crossq.guard.UpdateGuard`): every optimiser step of an update
        needs a finite loss and finite gradients, and running statistics that are not finite after an update are put
        back; refused steps are counted in :attr:`skipped_updates` (saved with the model).
        """
        self._guard = UpdateGuard({name: getattr(net, "norms", None) or () for name, net in (("actor", self.actor),
                                                                                         ("critic", self.critic))})
        self._skipped_updates = int(getattr(self, "_skipped_updates", 0))  # a loaded model keeps its count

    def set_parameters(
        self, load_path_or_dict: Any, exact_match: bool = True, device: th.device | str = "auto"
    ) -> None:
        """SB3's ``set_parameters`` (what ``load`` and fine-tuning call), then the update guard's snapshot of the
        running statistics is taken anew: a refused update must put back the loaded ones, not the initial ones.

        :param load_path_or_dict: a saved model's path, or the parameters (``get_parameters()``)
        :param exact_match: every parameter of the model must be given
        :param device: where to load them
        """
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        guard = self.__dict__.get("_guard")
        if guard is not None:
            guard.snapshot()

    @property
    def skipped_updates(self) -> int:
        """Optimiser steps refused so far because their loss or gradient was not finite (each of the critic's and
        the actor's steps counts; the weights kept their last finite values). Logged as ``train/skipped_updates``.
        """
        return self._skipped_updates

    def _step_if_finite(self, name: str, optimizer: th.optim.Optimizer, losses: tuple[Any, ...],
                        net: th.nn.Module) -> bool:
        """Take an optimiser step only if its losses and ``net``'s gradients are finite; else count it refused (and
        the guard puts the network's running statistics back).

        :return: whether the step was taken
        """
        if not self._guard.accept(name, losses, net):
            self._skipped_updates += 1
            return False
        _optimizer_step(optimizer)
        return True

    def non_finite_parameters(self) -> list[str]:
        """The model's tensors that hold a NaN or an infinity: the policy's parameters and running statistics, and
        the entropy coefficient. A model with any must not be saved over a good one (an on-robot session refuses to
        checkpoint it).

        :return: their names (empty for a sound model)
        """
        found = non_finite_tensors(self.policy.state_dict())
        if self.log_ent_coef is not None and not bool(th.isfinite(self.log_ent_coef).all()):
            found.append("log_ent_coef")
        return found

    def _setup_relabeling(self) -> None:
        """Read the env's ``command_relabeling`` (or the saved one) and have the replay buffer store what it needs."""
        self._relabel_index = None
        if self.command_relabeling == 0.0:
            return
        what = f"command_relabeling={self.command_relabeling}"
        if self._vec_normalize_env is not None:
            raise ValueError(f"{what} does not work with VecNormalize: the relabelled command and reward would "
                             "have to be normalised as the stored ones were")
        buffer_class = self.replay_buffer_class
        if not (isinstance(buffer_class, type) and issubclass(buffer_class, TensorReplayBuffer)):
            raise ValueError(f"{what} needs the default replay buffer (TensorReplayBuffer: flat Box observations, "
                             f"n_steps=1, optimize_memory_usage=False), got {self.replay_buffer_class}")
        if self.relabel_spec is None:
            if self.env is None:
                raise ValueError(f"{what} needs the env (for its command_relabeling) or a saved model's")
            try:
                spec = self.env.get_attr("command_relabeling", indices=0)[0]
            except AttributeError:
                spec = None
            if spec is None:
                raise ValueError(f"{what} needs an env whose command_relabeling attribute describes its command "
                                 f"(the HoneyBadger TrackXY envs have one); {self._env_id()} has none")
            self.relabel_spec = spec
        spec = self.relabel_spec
        index = np.asarray(spec.command_index)
        obs_dim = int(np.prod(self.observation_space.shape))  # type: ignore[arg-type]
        if index.ndim != 1 or index.size == 0 or index.min() < 0 or index.max() >= obs_dim:
            raise ValueError(f"{what}: the command's observation indices must lie in range({obs_dim}), got {index}")
        self._relabel_index = th.as_tensor(index, dtype=th.long)
        self._relabel_scale = th.as_tensor(np.asarray(spec.command_obs_scale), dtype=th.float32)
        stored_size = int(spec.STORED_SIZE)
        probe = np.asarray(spec.rewards(np.zeros((1, stored_size)), np.zeros((1, index.size))))
        if probe.shape != (1,):
            raise ValueError(f"{what}: command_relabeling.rewards must return one reward per row, got {probe.shape}")
        self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "extra_info_key": spec.INFO_KEY,
                                     "extra_dim": stored_size}

    def _env_id(self) -> str:
        """:return: the env's Gymnasium id, for error messages ("this env" if it has none)."""
        assert self.env is not None
        return getattr(self.env.get_attr("spec", indices=0)[0], "id", "this env")

    def _relabel_batch(
        self, obs: th.Tensor, next_obs: th.Tensor, rewards: th.Tensor, stored: th.Tensor
    ) -> None:
        """Give a ``command_relabeling`` share of the batch's rows a new command (torch's generator), in place.

        :param obs: Observations ``(B, obs_dim)``, of a freshly gathered batch
        :param next_obs: Next observations ``(B, obs_dim)``
        :param rewards: Rewards ``(B, 1)``
        :param stored: The rows' stored info figures ``(B, STORED_SIZE)``
        """
        assert self._relabel_index is not None and self._relabel_scale is not None
        rows = th.nonzero(th.rand(rewards.shape[0]) < self.command_relabeling).squeeze(1)
        n = int(rows.numel())
        if n == 0:
            return
        uniform = th.rand(n, int(self._relabel_index.numel()), dtype=th.float64)
        commands = np.asarray(self.relabel_spec.commands(uniform.numpy()), dtype=np.float64)
        new_rewards = self.relabel_spec.rewards(stored[rows].double().cpu().numpy(), commands)
        observed = (th.as_tensor(commands, dtype=th.float32) * self._relabel_scale).to(obs.device)
        rows = rows.to(obs.device)
        where = (rows.unsqueeze(1), self._relabel_index.to(obs.device).unsqueeze(0))  # the rows' command block
        obs[where] = observed
        next_obs[where] = observed
        rewards[rows, 0] = th.as_tensor(np.asarray(new_rewards), dtype=th.float32, device=rewards.device)

    def _setup_mirror(self) -> None:
        """Read the env's ``mirror_maps`` (or the saved ones) and check them, for ``mirror_augmentation`` and
        ``symmetric_actor``; give the actor its mirror if ``symmetric_actor``.
        """
        self._mirror = None
        self.policy.actor.set_mirror(None)
        options = [name for name, on in (("mirror_augmentation", self.mirror_augmentation),
                                         ("symmetric_actor", self.symmetric_actor)) if on]
        if not options:
            return
        what = " and ".join(f"{name}=True" for name in options)
        if self._vec_normalize_env is not None:
            raise ValueError(f"{what} does not work with VecNormalize: its running mean and "
                             "variance are not mirror-symmetric, so a normalised observation has no mirror image")
        obs_space, action_space = self.observation_space, self.action_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(f"{what} needs a flat Box observation space, got {obs_space}")
        if self.mirror_arrays is None:
            if self.env is None:
                raise ValueError(f"{what} needs the env (for its mirror_maps) or a saved model's maps")
            try:
                maps = self.env.get_attr("mirror_maps", indices=0)[0]
            except AttributeError as error:
                env_id = self._env_id()
                raise ValueError(
                    f"{what} needs an env with a mirror_maps attribute (observation_perm, "
                    f"observation_sign, action_perm, action_sign); {env_id} has none"
                ) from error
            names = ("observation_perm", "observation_sign", "action_perm", "action_sign")
            self.mirror_arrays = tuple(np.asarray(getattr(maps, name)) for name in names)
        obs_perm, obs_sign, action_perm, action_sign = self.mirror_arrays
        for what, perm, sign, size in (("observation", obs_perm, obs_sign, obs_space.shape[0]),
                                       ("action", action_perm, action_sign, int(np.prod(action_space.shape)))):
            if perm.shape != (size,) or sorted(perm.tolist()) != list(range(size)):
                raise ValueError(f"mirror_maps: the {what} permutation must reorder range({size}), got {perm}")
            if sign.shape != (size,) or not np.all(np.abs(sign) == 1):
                raise ValueError(f"mirror_maps: the {what} signs must be {size} values of +1 or -1, got {sign}")
        low, high = action_space.low.reshape(-1), action_space.high.reshape(-1)  # type: ignore[attr-defined]
        if not (np.allclose(low, -high) and np.allclose(high[action_perm], high)):
            # the buffer holds actions scaled to [-1, 1]: the mirror commutes with that scaling only then
            raise ValueError(f"{what} needs an action box centred on 0 that the mirror maps onto "
                             f"itself, got low {low}, high {high}")
        if self.symmetric_actor:
            for what_map, perm, sign in (("observation", obs_perm, obs_sign), ("action", action_perm, action_sign)):
                if not (np.array_equal(perm[perm], np.arange(perm.size)) and np.all(sign[perm] * sign == 1)):
                    raise ValueError(f"symmetric_actor=True needs the {what_map} mirror to be an involution "
                                     "(mirroring twice gives the input back): perm[perm] must be the identity and "
                                     f"sign[perm] * sign all +1, got perm {perm}, sign {sign}")
        mirror = tuple(
            th.as_tensor(a, dtype=th.long if i % 2 == 0 else th.float32, device=self.device)
            for i, a in enumerate(self.mirror_arrays)
        )
        if self.mirror_augmentation:
            self._mirror = mirror
        if self.symmetric_actor:
            self.policy.actor.set_mirror(mirror)  # type: ignore[arg-type]

    def _mirror_batch(
        self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Mirror each transition with probability 1/2 (torch's generator).

        :param obs: Observations ``(B, obs_dim)``
        :param actions: Actions ``(B, action_dim)``, in [-1, 1]
        :param next_obs: Next observations ``(B, obs_dim)``
        :return: the three, each row either as given or mirrored (the same rows for all three)
        """
        assert self._mirror is not None
        obs_perm, obs_sign, action_perm, action_sign = self._mirror
        flip = th.rand(actions.shape[0], 1, device=actions.device) < 0.5
        return (
            th.where(flip, obs[:, obs_perm] * obs_sign, obs),
            th.where(flip, actions[:, action_perm] * action_sign, actions),
            th.where(flip, next_obs[:, obs_perm] * obs_sign, next_obs),
        )

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.critic = self.policy.critic

    # ------------------------------------------------------------------------------------------------ logging
    def _reset_stats(self) -> None:
        # Sums of (critic_loss, ent_coef) and of (actor_loss, ent_coef_loss) since the last dump, as tensors
        self._critic_stats: th.Tensor | None = None
        self._actor_stats: th.Tensor | None = None
        self._n_critic_stats = 0
        self._n_actor_stats = 0

    def _record_train_stats(self, reset: bool = True) -> None:
        """Write the means of the losses accumulated since the last dump to the logger (one device sync).

        :param reset: Start new sums afterwards (at a dump); ``False`` after a ``train()`` call
        """
        if self._critic_stats is not None:
            critic_loss, ent_coef = (self._critic_stats / self._n_critic_stats).tolist()
            self.logger.record("train/ent_coef", ent_coef)
            self.logger.record("train/critic_loss", critic_loss)
        if self._actor_stats is not None:
            actor_loss, ent_coef_loss = (self._actor_stats / self._n_actor_stats).tolist()
            self.logger.record("train/actor_loss", actor_loss)
            if self.ent_coef_optimizer is not None:
                self.logger.record("train/ent_coef_loss", ent_coef_loss)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/skipped_updates", self.skipped_updates)
        if reset:
            self._reset_stats()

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
    def _sample_batch(self, batch_size: int) -> tuple[Any, th.Tensor, Any, th.Tensor, th.Tensor, Any]:
        """One replay batch.

        :param batch_size: Batch size
        :return: ``(obs, actions, next_obs, rewards, not_dones, discounts)``; ``discounts`` is a float or a
            ``(B, 1)`` tensor (n-step returns)
        """
        buffer = self.replay_buffer
        if isinstance(buffer, TensorReplayBuffer) and self._vec_normalize_env is None:
            if self._relabel_index is None:
                obs, actions, next_obs, rewards, not_dones = buffer.sample_tensors(batch_size)
            else:  # (command_relabeling refuses VecNormalize and other buffers at set-up)
                obs, actions, next_obs, rewards, not_dones, stored = buffer.sample_tensors(batch_size, with_extras=True)
                self._relabel_batch(obs, next_obs, rewards, stored)
            discounts: Any = self.gamma
        else:
            data = buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            obs, actions, next_obs = data.observations, data.actions, data.next_observations
            rewards, not_dones = data.rewards, 1.0 - data.dones
        if self._mirror is not None:
            obs, actions, next_obs = self._mirror_batch(obs, actions, next_obs)
        return obs, actions, next_obs, rewards, not_dones, discounts

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        """Do ``gradient_steps`` CrossQ updates (critic every step, actor and entropy coefficient every
        ``policy_delay`` steps).

        :param gradient_steps: Number of updates
        :param batch_size: Minibatch size
        """
        if self._critic_stats is not None and "train/critic_loss" not in self.logger.name_to_value:
            self._reset_stats()  # someone else dumped the logger (an EvalCallback, a user): new means from here
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self._sample_batch(batch_size)
            self._update(*batch, update_actor=self._n_updates % self.policy_delay == 0)
        # SB3's logging contract: after each train() the logger holds the current losses, so every dump writes them,
        # whoever calls it. The means since the last dump cost one sync, which is free on the CPU; on an
        # accelerator the sync waits for the queued updates, so there they are written only at CrossQ's own dump.
        if self.device.type == "cpu":
            self._record_train_stats(reset=False)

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
        """Critic loss of CrossQ (training-mode statistics of the critic; updates its running statistics).

        :param obs: Observations
        :param actions: Actions in [-1, 1]
        :param next_obs: Next observations
        :param rewards: Rewards ``(B, 1)``
        :param not_dones: ``1 - done * (1 - timeout)``, ``(B, 1)``
        :param discounts: Discount factor(s)
        :param ent_coef: Entropy coefficient alpha (detached)
        :param noise: Standard normal noise of a' ~ pi(o') (``None``: drawn inside)
        :return: ``0.5 * sum_i mean((Q_i(o, a) - y)^2)`` with ``y = r + gamma (1 - d) (min_i Q_i(o', a') -
            alpha log pi(a'|o'))``
        """
        batch_size = actions.shape[0]
        x, next_log_prob = self._joint_critic_input(obs, actions, next_obs, noise)
        all_q = self.critic.q_values(x, train=True)
        current_q, next_q = all_q[:, :batch_size], all_q[:, batch_size:]
        with th.no_grad():
            target_q = _td_target(next_q, next_log_prob, rewards, not_dones, discounts, ent_coef)
        return 0.5 * ((current_q - target_q) ** 2).mean(dim=(1, 2)).sum()

    def _joint_critic_input(
        self, obs: Any, actions: th.Tensor, next_obs: Any, noise: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """The critic's input for ONE joint pass of (o, a) and (o', a' ~ pi(o')): :func:`_joint_critic_input`."""
        return _joint_critic_input(self.actor, self.critic, obs, actions, next_obs, noise)

    def _actor_loss(self, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """Actor loss (training-mode statistics of the actor; critic with running statistics, no critic gradient).

        :param obs: Observations
        :param ent_coef: Entropy coefficient alpha (detached)
        :param noise: Standard normal noise of a ~ pi(o) (``None``: drawn inside)
        :return: ``mean(alpha log pi(a|o) - min_i Q_i(o, a))`` and ``log pi(a|o)``, ``(B, 1)``
        """
        actor, critic = self.actor, self.critic
        actions_pi, log_prob = actor.action_log_prob(obs, train=True, noise=noise)
        log_prob = log_prob.unsqueeze(1)
        q_pi = critic.q_values(th.cat([critic.features(obs), actions_pi], dim=1), train=False, detach_params=True)
        return (ent_coef * log_prob - q_pi.min(dim=0).values).mean(), log_prob

    def _setup_compile(self, compile_now: bool | None = None) -> None:
        """Choose the update paths (hand-written or autograd) and wrap them with ``torch.compile`` if asked.

        :param compile_now: Compile; ``None``: if ``use_compile is True``
        """
        if compile_now is None:
            compile_now = self.use_compile is True
        compile_now = compile_now and not self._compile_broken
        self._critic_loss_fn = self._critic_loss
        self._actor_loss_fn = self._actor_loss
        self._fused_critic_fn = _fused_critic_pass
        self._fused_actor_fn = actor_loss_and_grad
        self._compiled = False
        self._fused_critic = (
            self.use_fused_critic
            and type(self)._critic_loss is CrossQ._critic_loss
            and supports_fused_critic(self.critic)
        )
        self._fused_actor = (
            self.use_fused_actor
            and type(self)._actor_loss is CrossQ._actor_loss
            and self.actor.mirror is None
            and supports_fused_actor(self.actor, self.critic)
        )
        if compile_now and not self.use_sde:
            own = _own_copy if self._own_code else (lambda fn: fn)
            if self._fused_critic:
                # fullgraph: a graph break or dynamo's recompile limit raises (and falls back to eager with a warning)
                # instead of running parts eagerly without a word
                self._fused_critic_fn = th.compile(own(_fused_critic_pass), dynamic=False, fullgraph=True)
            else:
                # The autograd losses are methods: dynamo guards on ``self``, so each model compiles them anew, and
                # without fullgraph the recompile limit would run later models eagerly without a word. Each model
                # compiles copies of its own, whose caches start empty (a subclass's graph breaks stay allowed).
                self._critic_loss_fn = th.compile(_own_copy(self._critic_loss), dynamic=False)  # type: ignore[assignment]
            if self._fused_actor:
                self._fused_actor_fn = th.compile(own(actor_loss_and_grad), dynamic=False, fullgraph=True)
            else:
                self._actor_loss_fn = th.compile(_own_copy(self._actor_loss), dynamic=False)  # type: ignore[assignment]
            self._compiled = True

    def _call_update(self, name: str, *args: Any) -> Any:
        """Call the update function held in attribute ``name``; if compiled and it fails (``torch.compile`` can fail
        at the first call), fall back to eager mode and call it again.
        """
        try:
            return getattr(self, name)(*args)
        except Exception as error:  # never lose the run to the compiler
            if not self._compiled:
                raise
            if _is_recompile_limit(error) and not self._own_code:
                # Dynamo keeps its compiled graphs per code object, shared by every model of the process, and stops
                # at ``recompile_limit`` (8) shapes: models of many sizes (a hyperparameter search) get there. This
                # model compiles its own copies of the update functions instead, whose caches start empty.
                self._own_code = True
                self._setup_compile(compile_now=True)
                return self._call_update(name, *args)
            self._compile_failed(error)
            return getattr(self, name)(*args)

    def _compile_failed(self, error: Exception) -> None:
        warnings.warn(
            f"torch.compile failed ({type(error).__name__}: {error}); CrossQ falls back to eager mode", stacklevel=2
        )
        self._compile_broken = True  # on this machine, for this model; not saved (a loaded model tries again)
        self._setup_compile()

    def _update(
        self,
        obs: Any,
        actions: th.Tensor,
        next_obs: Any,
        rewards: th.Tensor,
        not_dones: th.Tensor,
        discounts: float | th.Tensor,
        update_actor: bool,
    ) -> None:
        """One CrossQ update on a batch: critic, then (if ``update_actor``) entropy coefficient and actor.

        :param obs: Observations ``(B, ...)`` (tensor or dict of tensors)
        :param actions: Actions, scaled to [-1, 1], ``(B, A)``
        :param next_obs: Next observations
        :param rewards: Rewards ``(B, 1)``
        :param not_dones: ``1 - done * (1 - timeout)``, ``(B, 1)``
        :param discounts: Discount factor(s) of the bootstrap
        :param update_actor: Also update the actor and the entropy coefficient
        """
        actor, critic = self.actor, self.critic
        if self.use_sde:
            actor.reset_noise()
        if self.log_ent_coef is not None:
            ent_coef = th.exp(self.log_ent_coef.detach())
        else:
            ent_coef = self.ent_coef_tensor
        # Noise drawn eagerly, in the same order as the reference: same random stream with or without compile
        noise = None if self.use_sde else th.randn(actions.shape, device=actions.device)
        # Each part (the critic's, the actor's) steps only with a finite loss and finite gradients; a refused part's
        # running statistics are put back (before the actor reads the critic's)
        critic_update = self._fused_critic_update if self._fused_critic else self._autograd_critic_update
        critic_loss = critic_update(obs, actions, next_obs, rewards, not_dones, discounts, ent_coef, noise)
        if self._step_if_finite("critic", critic.optimizer, (critic_loss,), critic):
            stats = th.stack([critic_loss.detach(), ent_coef.reshape(())])
            self._critic_stats = stats if self._critic_stats is None else self._critic_stats + stats
            self._n_critic_stats += 1
        if update_actor:
            self._actor_update(obs, ent_coef, actions.shape)
        self._guard.update_done()

    def _fused_critic_update(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        next_obs: th.Tensor,
        rewards: th.Tensor,
        not_dones: th.Tensor,
        discounts: float | th.Tensor,
        ent_coef: th.Tensor,
        noise: th.Tensor | None,
    ) -> th.Tensor:
        """The critic loss and its gradient by :func:`sb3_crossq_loco.crossq.fused.critic_loss_and_grad` (same
        maths as :meth:`_critic_loss` and its backward), eager or compiled.

        :return: The critic loss (the gradients are in the critic's parameters)
        """
        with th.no_grad():
            # Every gradient of the critic is overwritten: no zeroing needed (rebind as _zero_grad does)
            CrossQPolicy.bind_flat_grads(self.critic)
            if not isinstance(discounts, th.Tensor):
                discounts = self._discount_tensor(discounts)
            loss = self._call_update(
                "_fused_critic_fn", self.actor, self.critic, obs, actions, next_obs, rewards, not_dones, discounts,
                ent_coef, noise,
            )
            self.critic.advance_norms()  # the hand-written update leaves the step counters to its caller
        return loss

    def _discount_tensor(self, gamma: float) -> th.Tensor:
        """``gamma`` as a 0-dim tensor, made once: a compiled update then takes it as an input instead of baking in
        (and guarding on) its value, so models that differ only in gamma share the compiled code.
        """
        cached = self._gamma_tensor
        if cached is None or cached[0] != gamma:
            self._gamma_tensor = cached = (gamma, th.tensor(gamma, dtype=th.float32, device=self.device))
        return cached[1]

    def _autograd_critic_update(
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
        """The critic loss of :meth:`_critic_loss` (eager or compiled) and its backward.

        :return: The critic loss (the gradients are in the critic's parameters)
        """
        # a compiled loss (or its backward, compiled at its first call) that fails falls back to eager mode
        return self._call_update(
            "_autograd_critic_pass", obs, actions, next_obs, rewards, not_dones, discounts, ent_coef, noise
        )

    def _autograd_critic_pass(self, *batch: Any) -> th.Tensor:
        """What :meth:`_autograd_critic_update` does, once (eager or compiled), on its arguments ``batch``."""
        critic = self.critic
        steps = critic.norm_steps()
        critic_loss = self._critic_loss_fn(*batch)
        _zero_grad(critic)
        critic_loss.backward()
        if self._compiled:  # a compiled forward does not count itself (unless dynamo ran it eagerly)
            critic.advance_norms(since=steps)
        return critic_loss

    def _actor_update(self, obs: Any, ent_coef: th.Tensor, noise_shape: th.Size) -> None:
        """One update of the actor and of the entropy coefficient.

        :param obs: Observations
        :param ent_coef: Entropy coefficient alpha (detached)
        :param noise_shape: Shape of the actions (of the noise of a ~ pi(o))
        """
        actor = self.actor
        noise = None if self.use_sde else th.randn(noise_shape, device=self.device)
        if self._fused_actor:
            assert noise is not None
            with th.no_grad():  # the hand-written actor loss and its gradient, then the entropy coefficient's
                CrossQPolicy.bind_flat_grads(actor)  # every gradient is overwritten: no zeroing needed
                actor_loss, log_prob = self._call_update("_fused_actor_fn", actor, self.critic, obs, ent_coef, noise)
                actor.advance_norms()  # the hand-written update leaves the step counters to its caller
                if self.ent_coef_optimizer is not None:
                    assert self.log_ent_coef is not None
                    # d/d log(alpha) of -mean(log(alpha) * (log pi + target entropy))
                    ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy)).mean()
                    self.log_ent_coef.grad = -(log_prob + self.target_entropy).mean().reshape(1)
                else:
                    ent_coef_loss = th.zeros((), device=self.device)
        else:
            actor_loss, ent_coef_loss = self._autograd_actor_backward(obs, ent_coef, noise)
        # the actor and the temperature step together or not at all (the temperature's gradient is the actor's
        # log-probabilities): a non-finite loss or gradient in either refuses both
        losses = (actor_loss,)
        if self.ent_coef_optimizer is not None:
            assert self.log_ent_coef is not None
            losses = (actor_loss, ent_coef_loss, self.log_ent_coef.grad)
        if not self._step_if_finite("actor", actor.optimizer, losses, actor):
            return
        if self.ent_coef_optimizer is not None:
            _optimizer_step(self.ent_coef_optimizer)
        stats = th.stack([actor_loss.detach(), ent_coef_loss.detach()])
        self._actor_stats = stats if self._actor_stats is None else self._actor_stats + stats
        self._n_actor_stats += 1

    def _autograd_actor_backward(
        self, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """The actor loss of :meth:`_actor_loss` (eager or compiled) and the entropy coefficient's loss, and
        their gradients (the optimisers step in :meth:`_actor_update`).

        :return: The actor loss and the entropy coefficient's loss
        """
        # a compiled loss (or its backward, compiled at its first call) that fails falls back to eager mode
        return self._call_update("_autograd_actor_pass", obs, ent_coef, noise)

    def _autograd_actor_pass(
        self, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None
    ) -> tuple[th.Tensor, th.Tensor]:
        """What :meth:`_autograd_actor_backward` does, once (eager or compiled)."""
        actor = self.actor
        steps = actor.norm_steps()
        actor_loss, log_prob = self._actor_loss_fn(obs, ent_coef, noise)
        if self._compiled:  # a compiled forward does not count itself (unless dynamo ran it eagerly)
            actor.advance_norms(since=steps)
        _zero_grad(actor)
        if self.ent_coef_optimizer is not None:
            ent_coef_loss = -(self.log_ent_coef * (log_prob.detach() + self.target_entropy)).mean()  # type: ignore[operator]
            self.ent_coef_optimizer.zero_grad(set_to_none=True)
            # Disjoint graphs (log_prob is detached in the entropy loss): one backward call for both
            (actor_loss + ent_coef_loss).backward()
        else:
            ent_coef_loss = th.zeros((), device=self.device)
            actor_loss.backward()
        return actor_loss, ent_coef_loss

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
        :param callback: Callback(s) called at every step
        :param log_interval: Log every ``log_interval`` episodes
        :param tb_log_name: Name of the tensorboard run
        :param reset_num_timesteps: Whether to reset the step counter
        :param progress_bar: Display a progress bar (needs tqdm and rich)
        :return: The trained model
        """
        if self.use_compile == "auto" and not self._compiled and not self._compile_broken and not self.use_sde:
            random_steps = max(self.learning_starts - (0 if reset_num_timesteps else self.num_timesteps), 0)
            if self._planned_updates(total_timesteps - random_steps) >= COMPILE_AUTO_MIN_UPDATES:
                if self.verbose >= 1:
                    print("CrossQ: compiling the updates with torch.compile (use_compile='auto'; about 20 s the first "
                          "time on a 2-core CPU, a few seconds from torch's cache after; use_compile=False to skip)")
                self._setup_compile(compile_now=True)
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _planned_updates(self, learning_steps: int) -> float:
        """About how many updates ``learning_steps`` env steps (over all envs) after the random phase will bring
        (with ``train_freq`` in episodes, unknown unless ``gradient_steps=-1``: counted as none).

        :param learning_steps: Env steps of the learning phase
        :return: The number of updates
        """
        if self.gradient_steps < 0:
            return float(max(learning_steps, 0))
        if self.train_freq.unit != TrainFrequencyUnit.STEP:
            return 0.0
        collected = (self.n_envs or 1) * self.train_freq.frequency  # env steps per collection
        return max(learning_steps, 0) / collected * self.gradient_steps

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "actor",
            "critic",
            "_critic_stats",
            "_actor_stats",
            "_critic_loss_fn",
            "_actor_loss_fn",
            "_fused_critic_fn",
            "_fused_actor_fn",
            "_compile_broken",
            "_own_code",
            "_gamma_tensor",
            "_mirror",
            "_relabel_index",
            "_relabel_scale",
            "_guard",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "actor.optimizer", "critic.optimizer"]
        if self.ent_coef_optimizer is not None:
            saved_pytorch_variables = ["log_ent_coef"]
            state_dicts.append("ent_coef_optimizer")
        else:
            saved_pytorch_variables = ["ent_coef_tensor"]
        return state_dicts, saved_pytorch_variables


def _joint_critic_input(
    actor: Actor, critic: CrossQCritic, obs: Any, actions: th.Tensor, next_obs: Any, noise: th.Tensor | None
) -> tuple[th.Tensor, th.Tensor]:
    """The critic's input for ONE joint pass of (o, a) and (o', a' ~ pi(o')) (the batch statistics are those of the
    mixture), with a' drawn from the actor with running statistics.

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


def _own_copy(fn: Any) -> Any:
    """The same function (or bound method) with a code object of its own: dynamo's cache of compiled graphs, which
    is kept per code object, starts empty for it.

    :param fn: a plain function or a bound method
    :return: the copy, bound to the same object for a method
    """
    if isinstance(fn, types.MethodType):
        return types.MethodType(_own_copy(fn.__func__), fn.__self__)
    copy = types.FunctionType(fn.__code__.replace(), fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__kwdefaults__, copy.__qualname__ = fn.__kwdefaults__, fn.__qualname__
    copy.__dict__.update(fn.__dict__)
    return copy


def _is_recompile_limit(error: BaseException) -> bool:
    """Whether ``error`` (or what it was raised from) is dynamo's recompile limit, hit under ``fullgraph=True``."""
    limit_error = getattr(getattr(th, "_dynamo", None), "exc", None)
    limit_error = getattr(limit_error, "FailOnRecompileLimitHit", None)
    while error is not None:
        if (limit_error is not None and isinstance(error, limit_error)) or "recompile_limit" in str(error):
            return True
        error = error.__cause__ or error.__context__
    return False


def _fused_critic_pass(
    actor: Actor,
    critic: CrossQCritic,
    obs: th.Tensor,
    actions: th.Tensor,
    next_obs: th.Tensor,
    rewards: th.Tensor,
    not_dones: th.Tensor,
    discounts: float | th.Tensor,
    ent_coef: th.Tensor,
    noise: th.Tensor | None,
) -> th.Tensor:
    """The joint input and :func:`sb3_crossq_loco.crossq.fused.critic_loss_and_grad`: what ``use_compile`` compiles
    (a function of the networks, not of the model, so that models of the same shapes share the compiled code). Call
    under ``torch.no_grad()`` with the critic's flat gradients bound.

    :return: The critic loss (the gradients are in the critic's parameters)
    """
    x, next_log_prob = _joint_critic_input(actor, critic, obs, actions, next_obs, noise)

    def target(next_q: th.Tensor) -> th.Tensor:
        return _td_target(next_q, next_log_prob, rewards, not_dones, discounts, ent_coef)

    return critic_loss_and_grad(critic, x, actions.shape[0], target)


def _td_target(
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


def _zero_grad(net: th.nn.Module) -> None:
    """Zero the gradients of ``net``: one ``zero_()`` on the flat gradient buffer if there is one."""
    flat = getattr(net, "flat_params", None)
    if flat is None:
        net.optimizer.zero_grad(set_to_none=True)  # type: ignore[operator, union-attr]
    else:
        # Rebind in case someone set gradients to None (optimizer.zero_grad(), Module.zero_grad())
        CrossQPolicy.bind_flat_grads(net)
        net.flat_grad.zero_()  # type: ignore[operator, union-attr]


def _optimizer_step(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.step()``; for a fused Adam/AdamW over ONE tensor (the flat parameter buffer) the fused kernel is
    called directly, which skips ~0.1 ms of Python bookkeeping per step (same arithmetic as ``Adam.step``;
    optimizer step hooks are not called on this path).

    :param optimizer: The optimizer
    """
    groups = optimizer.param_groups
    if len(groups) == 1 and isinstance(optimizer, th.optim.Adam):
        group = groups[0]
        params = group["params"]
        if len(params) == 1 and group.get("fused") and not group["amsgrad"] and not group["maximize"]:
            param = params[0]
            state = optimizer.state.get(param)
            fused = th._fused_adamw_ if group.get("decoupled_weight_decay") else th._fused_adam_
            if state and param.grad is not None and not group.get("differentiable"):
                state["step"].add_(1)
                beta1, beta2 = group["betas"]
                fused(
                    [param],
                    [param.grad],
                    [state["exp_avg"]],
                    [state["exp_avg_sq"]],
                    [],
                    [state["step"]],
                    amsgrad=False,
                    lr=group["lr"],
                    beta1=beta1,
                    beta2=beta2,
                    weight_decay=group["weight_decay"],
                    eps=group["eps"],
                    maximize=False,
                    grad_scale=None,
                    found_inf=None,
                )
                return
    optimizer.step()
