"""Policies of :class:`sb3_crossq_loco.CrossQ`: the actor, the critic ensemble and the policy that holds both (its
layers are in :mod:`~sb3_crossq_loco.crossq.layers`).
"""

import math
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution, StateDependentNoiseDistribution
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    get_actor_critic_arch,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_crossq_loco.crossq.convert import convert_sb3_contrib_state_dict
from sb3_crossq_loco.crossq.flat import bind_flat_grads, flatten, is_flat, unflatten
from sb3_crossq_loco.crossq.layers import (  # noqa: F401 - the layers' former home: imports from here keep working
    NORMS,
    BatchRenorm,
    EnsembleLinear,
    NormLayers,
    _activate,
    _BatchRenormFunction,
    batch_affine,
    batch_input_grad_coef,
    batch_norm_grads,
    batch_norm_train,
    batch_scale_grad,
)
from sb3_crossq_loco.crossq.mirror import (
    average_with_mirror,
    check_mirror_arrays,
    mirror_arrays,
    mirror_tensors,
    with_mirror_images,
)

__all__ = [
    "ActionSpaceError",
    "NORMS",
    "Actor",
    "BatchRenorm",
    "CrossQCritic",
    "CrossQPolicy",
    "EnsembleLinear",
    "MlpPolicy",
    "MultiInputPolicy",
]

# Bounds of the log standard deviation of the Gaussian (as in SB3's SAC and sb3_contrib's CrossQ)
LOG_STD_MAX = 2
LOG_STD_MIN = -20
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
# Epsilon of SB3's tanh log-det correction ``log(1 - tanh(u)^2 + eps)``
_TANH_EPS = 1e-6
# Where a mirror-equivariant actor keeps its mirror
_MIRROR_BUFFERS = ("_mirror_obs_perm", "_mirror_obs_sign", "_mirror_action_perm", "_mirror_action_sign")



class ActionSpaceError(ValueError, AssertionError):
    """An action space CrossQ cannot act in (not a ``Box``): a ``ValueError`` that names it, and the
    ``AssertionError`` SB3's algorithms raise for an unsupported space, so code written for either catches it.
    """


def _is_flat(features_extractor: nn.Module, observation_space: spaces.Space) -> bool:
    """Whether features are the (float) observation itself: no extractor work is needed."""
    return (
        type(features_extractor) is FlattenExtractor
        and isinstance(observation_space, spaces.Box)
        and len(observation_space.shape) == 1
    )


class Actor(NormLayers, BasePolicy):
    """Squashed-Gaussian actor of CrossQ: an MLP (optionally with a normalisation layer before every linear layer and
    after the last hidden layer, as in sb3_contrib) with a mean head and a log-std head, ``tanh`` squashing.

    :param observation_space: Observation space
    :param action_space: Action space (``Box``)
    :param net_arch: Hidden layer sizes
    :param features_extractor: Network to extract features (``FlattenExtractor`` for vectors)
    :param features_dim: Number of features
    :param activation_fn: Activation function class
    :param use_sde: Whether to use generalized State Dependent Exploration
    :param log_std_init: Initial value of the log standard deviation (gSDE only)
    :param full_std: Whether to use ``(n_features x n_actions)`` parameters for the std with gSDE
    :param use_expln: Use ``expln()`` instead of ``exp()`` for a positive std with gSDE
    :param clip_mean: Clip the mean output to ``[-clip_mean, clip_mean]`` with gSDE (``0`` disables it)
    :param normalize_images: Whether to divide images by 255
    :param batch_norm: Whether the actor has normalisation layers
    :param batch_norm_momentum: Momentum of the running statistics
    :param batch_norm_eps: Epsilon added to the variance
    :param renorm_warmup_steps: Batch-renorm warm-up (training-mode calls with plain batch statistics)
    :param norm: ``"batch_norm"`` or ``"batch_renorm"``
    :param renorm_rmax: Batch-renorm ``r_max``
    :param renorm_dmax: Batch-renorm ``d_max``
    """

    action_space: spaces.Box

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -3,
        full_std: bool = True,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        normalize_images: bool = True,
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
        norm: str = "batch_renorm",
        renorm_rmax: float = 3.0,
        renorm_dmax: float = 5.0,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.use_sde = use_sde
        self.sde_features_extractor = None
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.log_std_init = log_std_init
        self.use_expln = use_expln
        self.full_std = full_std
        self.clip_mean = clip_mean
        self.batch_norm = batch_norm
        self.norm_kwargs = dict(
            eps=batch_norm_eps,
            momentum=batch_norm_momentum,
            warmup_steps=renorm_warmup_steps,
            renorm=norm == "batch_renorm",
            rmax=renorm_rmax,
            dmax=renorm_dmax,
        )
        self._norm_args = dict(
            batch_norm_momentum=batch_norm_momentum,
            batch_norm_eps=batch_norm_eps,
            renorm_warmup_steps=renorm_warmup_steps,
            norm=norm,
            renorm_rmax=renorm_rmax,
            renorm_dmax=renorm_dmax,
        )
        action_dim = get_action_dim(self.action_space)
        dims = [features_dim, *net_arch]
        self.linears = nn.ModuleList(nn.Linear(i, o) for i, o in zip(dims[:-1], dims[1:]))
        # One normalisation before each linear layer and one after the last hidden layer (sb3_contrib's layout)
        self.norms = nn.ModuleList(BatchRenorm(d, **self.norm_kwargs) for d in dims) if batch_norm else None
        self.activation = activation_fn()
        last_layer_dim = dims[-1]
        if self.use_sde:
            self.action_dist = StateDependentNoiseDistribution(
                action_dim, full_std=full_std, use_expln=use_expln, learn_features=True, squash_output=True
            )
            self.mu, self.log_std = self.action_dist.proba_distribution_net(
                latent_dim=last_layer_dim, latent_sde_dim=last_layer_dim, log_std_init=log_std_init
            )
            if clip_mean > 0.0:
                self.mu = nn.Sequential(self.mu, nn.Hardtanh(min_val=-clip_mean, max_val=clip_mean))
        else:
            self.action_dist = SquashedDiagGaussianDistribution(action_dim)  # type: ignore[assignment]
            self.mu = nn.Linear(last_layer_dim, action_dim)
            self.log_std = nn.Linear(last_layer_dim, action_dim)  # type: ignore[assignment]
        self._flat = _is_flat(self.features_extractor, observation_space)
        self.set_mirror(None)

    def set_mirror(self, mirror: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor] | None) -> None:
        """Make the actor mirror-equivariant, ``pi(M o) = M pi(o)``, or plain again (``None``).

        With a mirror, the mean and the log-std of the action distribution are the averages of the network's output
        for ``o`` and the mirror image of its output for ``M o`` (one pass over both, so the normalisation layers'
        batch statistics are those of a mirror-symmetric batch). The mirror of ``x`` is ``sign * x[perm]``; both
        maps must be involutions (mirroring twice gives ``x`` back), as a left-right mirror is.

        :param mirror: ``(observation_perm, observation_sign, action_perm, action_sign)`` as tensors (permutations
            as ``long``, signs as ``float``), or ``None``
        """
        if mirror is not None and self.use_sde:
            raise ValueError("a mirror-equivariant actor does not work with gSDE (its noise is not mirrored)")
        # buffers that are not saved: they follow the actor through .to(), and the state dict stays the plain one
        for name, tensor in zip(_MIRROR_BUFFERS, mirror if mirror is not None else (None,) * 4):
            self.register_buffer(name, tensor, persistent=False)

    @property
    def mirror(self) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor] | None:
        """The mirror of :meth:`set_mirror` (``None``: a plain actor)."""
        if self._mirror_obs_perm is None:
            return None
        return tuple(getattr(self, name) for name in _MIRROR_BUFFERS)  # type: ignore[return-value]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                use_sde=self.use_sde,
                log_std_init=self.log_std_init,
                full_std=self.full_std,
                use_expln=self.use_expln,
                features_extractor=self.features_extractor,
                clip_mean=self.clip_mean,
                batch_norm=self.batch_norm,
                **self._norm_args,
            )
        )
        return data

    def get_std(self) -> th.Tensor:
        """Standard deviation of the gSDE exploration distribution (gSDE only).

        :return: The standard deviation
        """
        msg = "get_std() is only available when using gSDE"
        assert isinstance(self.action_dist, StateDependentNoiseDistribution), msg
        return self.action_dist.get_std(self.log_std)

    def reset_noise(self, batch_size: int = 1) -> None:
        """Sample new weights for the gSDE exploration matrix (gSDE only).

        :param batch_size: Number of exploration matrices (one per env)
        """
        msg = "reset_noise() is only available when using gSDE"
        assert isinstance(self.action_dist, StateDependentNoiseDistribution), msg
        self.action_dist.sample_weights(self.log_std, batch_size=batch_size)

    def latent(self, obs: PyTorchObs, train: bool | None = None) -> th.Tensor:
        """Last hidden activations (after the final normalisation layer).

        :param obs: Observation batch
        :param train: Normalisation with batch statistics (updates the running ones); ``None`` follows the modules'
            own training mode
        :return: Latent of shape ``(batch, net_arch[-1])``
        """
        if self._flat:
            h = obs.float()  # type: ignore[union-attr]
        else:
            h = self.extract_features(obs, self.features_extractor)
        norms = self.norms
        for i, linear in enumerate(self.linears):
            if norms is not None:
                h = norms[i](h, train)
            h = _activate(self.activation, linear(h))
        if norms is not None:
            h = norms[-1](h, train)
        return h

    def get_action_dist_params(
        self, obs: PyTorchObs, train: bool | None = None
    ) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        """Parameters of the action distribution.

        :param obs: Observation batch
        :param train: See :meth:`latent`
        :return: Mean, log standard deviation (clamped to [-20, 2], or the gSDE log-std) and extra keyword arguments;
            mirror-equivariant after :meth:`set_mirror`
        """
        if self.mirror is not None:
            obs_perm, obs_sign, action_perm, action_sign = self.mirror
            n = obs.shape[0]  # type: ignore[union-attr]
            latent_pi = self.latent(with_mirror_images(obs, obs_perm, obs_sign), train)  # type: ignore[arg-type]
            mean_actions, log_std = average_with_mirror(*self.heads(latent_pi), n, action_perm, action_sign)
            return mean_actions, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX), {}
        latent_pi = self.latent(obs, train)
        if self.use_sde:
            return self.mu(latent_pi), self.log_std, dict(latent_sde=latent_pi)
        mean_actions, log_std = self.heads(latent_pi)
        return mean_actions, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX), {}

    def heads(self, latent_pi: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The mean and the log-std heads (not clamped) on the body's output, as one matrix product when both are
        plain linear layers (not with gSDE, whose log-std is a parameter).

        :param latent_pi: The body's output ``(B, d)``
        :return: ``(mean, log_std)``, each ``(B, action_dim)``
        """
        mu, log_std = self.mu, self.log_std
        if type(mu) is not nn.Linear or type(log_std) is not nn.Linear:
            return mu(latent_pi), log_std(latent_pi)  # type: ignore[operator]
        both = th.addmm(th.cat([mu.bias, log_std.bias]), latent_pi, th.cat([mu.weight, log_std.weight]).t())
        return both[:, : mu.out_features], both[:, mu.out_features :]

    def forward(self, obs: PyTorchObs, deterministic: bool = False, generator: th.Generator | None = None
                ) -> th.Tensor:
        """Squashed action in [-1, 1]; normalisation layers follow ``self.training``.

        :param obs: Observation batch
        :param deterministic: Mean action (``tanh(mean)``) instead of a sample
        :param generator: Where the sample's noise comes from (``None``: torch's global generator; not with gSDE,
            whose noise matrices are its own)
        :return: Actions of shape ``(batch, action_dim)``
        """
        mean_actions, log_std, kwargs = self.get_action_dist_params(obs)
        if self.use_sde:
            return self.action_dist.actions_from_params(mean_actions, log_std, deterministic=deterministic, **kwargs)
        if deterministic:
            return th.tanh(mean_actions)
        return th.tanh(mean_actions + th.empty_like(mean_actions).normal_(generator=generator) * log_std.exp())

    def action_log_prob(
        self, obs: PyTorchObs, train: bool | None = None, noise: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """Sample a squashed action and its log-probability (with SB3's tanh correction ``log(1 - a^2 + 1e-6)``).

        :param obs: Observation batch
        :param train: See :meth:`latent`
        :param noise: Standard normal noise ``(batch, action_dim)`` of the sample; ``None`` draws it
            (not used with gSDE)
        :return: Actions ``(batch, action_dim)`` and log-probabilities ``(batch,)``
        """
        mean_actions, log_std, kwargs = self.get_action_dist_params(obs, train)
        if self.use_sde:
            return self.action_dist.log_prob_from_params(mean_actions, log_std, **kwargs)
        # Same arithmetic as SB3's SquashedDiagGaussianDistribution (and the same random draws), without the
        # Python overhead of torch.distributions
        std = log_std.exp()
        if noise is None:
            noise = th.empty_like(mean_actions).normal_()
        gaussian_actions = mean_actions + noise * std
        actions = th.tanh(gaussian_actions)
        log_prob = -((gaussian_actions - mean_actions) ** 2) / (2 * std**2) - th.log(std) - _LOG_SQRT_2PI
        log_prob = log_prob.sum(dim=1) - th.log(1 - actions**2 + _TANH_EPS).sum(dim=1)
        return actions, log_prob

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation, deterministic)


class CrossQCritic(NormLayers, BaseModel):
    """Ensemble of ``n_critics`` Q-networks for CrossQ, evaluated as ONE batched network: every layer is an
    :class:`EnsembleLinear` (weights ``(n_critics, in, out)``) and every normalisation layer keeps one set of
    statistics per critic, computed over that critic's batch. Layout per critic (sb3_contrib's): a normalisation
    layer before every linear layer, including the output layer.

    :param observation_space: Observation space
    :param action_space: Action space
    :param net_arch: Hidden layer sizes
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param activation_fn: Activation function class
    :param normalize_images: Whether to divide images by 255
    :param n_critics: Number of Q-networks
    :param share_features_extractor: Whether the features extractor is the actor's (then the critic loss does not
        train it)
    :param batch_norm: Whether the critic has normalisation layers
    :param batch_norm_momentum: Momentum of the running statistics
    :param batch_norm_eps: Epsilon added to the variance
    :param renorm_warmup_steps: Batch-renorm warm-up (training-mode calls with plain batch statistics)
    :param norm: ``"batch_norm"`` or ``"batch_renorm"``
    :param renorm_rmax: Batch-renorm ``r_max``
    :param renorm_dmax: Batch-renorm ``d_max``
    """

    features_extractor: BaseFeaturesExtractor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
        norm: str = "batch_renorm",
        renorm_rmax: float = 3.0,
        renorm_dmax: float = 5.0,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        action_dim = get_action_dim(self.action_space)
        self.share_features_extractor = share_features_extractor
        self.n_critics = n_critics
        norm_kwargs = dict(
            eps=batch_norm_eps,
            momentum=batch_norm_momentum,
            warmup_steps=renorm_warmup_steps,
            renorm=norm == "batch_renorm",
            rmax=renorm_rmax,
            dmax=renorm_dmax,
            ensemble_size=n_critics,
        )
        dims = [features_dim + action_dim, *net_arch, 1]
        self.linears = nn.ModuleList(EnsembleLinear(n_critics, i, o) for i, o in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(BatchRenorm(d, **norm_kwargs) for d in dims[:-1]) if batch_norm else None
        self.activation = activation_fn()
        self._flat = _is_flat(self.features_extractor, observation_space)

    def features(self, obs: PyTorchObs) -> th.Tensor:
        """Features of an observation batch (no gradient to a shared features extractor).

        :param obs: Observation batch
        :return: Features ``(batch, features_dim)``
        """
        if self._flat:
            return obs.float()  # type: ignore[union-attr]
        with th.set_grad_enabled(not self.share_features_extractor and th.is_grad_enabled()):
            return self.extract_features(obs, self.features_extractor)

    def q_values(self, x: th.Tensor, train: bool | None = None, detach_params: bool = False) -> th.Tensor:
        """All critics on a batch of concatenated ``(features, action)`` inputs, in one pass.

        :param x: Input of shape ``(batch, features_dim + action_dim)``
        :param train: Normalisation with batch statistics (and update of the running ones); ``None`` follows the
            modules' own training mode
        :param detach_params: No gradient to the critic parameters (used for the actor loss)
        :return: Q-values of shape ``(n_critics, batch, 1)``
        """
        h = x.unsqueeze(0)
        norms = self.norms
        last = len(self.linears) - 1
        for i, linear in enumerate(self.linears):
            if norms is not None:
                h = norms[i](h, train, detach_params)
            h = linear(h, detach_params)
            if i < last:
                h = _activate(self.activation, h)
        return h

    def forward(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """Q-values of every critic (SB3's critic interface); normalisation layers follow ``self.training``.

        :param obs: Observation batch
        :param actions: Action batch (scaled to [-1, 1])
        :return: One ``(batch, 1)`` tensor per critic
        """
        q = self.q_values(th.cat([self.features(obs), actions], dim=1))
        return tuple(q.unbind(0))


class CrossQPolicy(BasePolicy):
    """Policy (actor and critic ensemble) of :class:`sb3_crossq_loco.CrossQ`. Accepts every keyword of
    ``sb3_contrib.crossq.policies.CrossQPolicy`` with the same meaning, plus ``norm``, ``actor_batch_norm``,
    ``renorm_rmax`` and ``renorm_dmax``.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule (could be constant)
    :param net_arch: Hidden layer sizes, a list (actor and critic) or ``dict(pi=[...], qf=[...])``;
        default ``[256, 256]`` for both (the paper's on-robot setting; sb3_contrib's default critic is 1024x1024)
    :param activation_fn: Activation function class
    :param batch_norm: Use normalisation layers (critic, and actor unless ``actor_batch_norm`` says otherwise)
    :param batch_norm_momentum: Rate of the running statistics' moving average (torch convention: new =
        (1 - momentum) * old + momentum * batch)
    :param batch_norm_eps: Epsilon added to the variance
    :param renorm_warmup_steps: Number of training-mode calls of a layer with plain batch statistics before batch
        renormalisation starts (only for ``norm="batch_renorm"``)
    :param use_sde: Whether to use generalized State Dependent Exploration
    :param log_std_init: Initial value of the log standard deviation (gSDE)
    :param use_expln: Use ``expln()`` instead of ``exp()`` with gSDE
    :param clip_mean: Clip the mean output with gSDE
    :param features_extractor_class: Features extractor class
    :param features_extractor_kwargs: Keyword arguments of the features extractor
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimizer class of the actor and of the critic
    :param optimizer_kwargs: Keyword arguments of the optimizer, excluding the learning rate. ``None`` means
        ``betas=(0.5, 0.999)`` for Adam/AdamW (as the CrossQ paper). For Adam/AdamW the single-kernel
        implementation (``fused=True``) is added unless ``fused`` or ``foreach`` is given.
    :param n_critics: Number of Q-networks
    :param share_features_extractor: Share the features extractor between actor and critic
    :param norm: ``"batch_renorm"`` (batch renormalisation, default, as sb3_contrib) or ``"batch_norm"``
    :param actor_batch_norm: Normalisation layers in the actor; ``None`` (default) follows ``batch_norm``
    :param renorm_rmax: Batch-renorm clip bound ``r_max`` of the scale correction
    :param renorm_dmax: Batch-renorm clip bound ``d_max`` of the shift correction
    :param symmetric_actor: Make the actor mirror-equivariant, ``pi(M o) = M pi(o)``, by ``mirror_maps`` (not the
        paper's; see :meth:`Actor.set_mirror`)
    :param mirror_maps: The env's left-right mirror (its ``mirror_maps``: ``observation_perm``,
        ``observation_sign``, ``action_perm``, ``action_sign``), for ``symmetric_actor``; ``CrossQ`` reads it from
        the env when not given
    """

    actor: Actor
    critic: CrossQCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        norm: str = "batch_renorm",
        actor_batch_norm: bool | None = None,
        renorm_rmax: float = 3.0,
        renorm_dmax: float = 5.0,
        symmetric_actor: bool = False,
        mirror_maps: Any = None,
    ) -> None:
        if norm not in NORMS:
            raise ValueError(f"Unknown norm {norm!r}: expected one of {NORMS}")
        if not isinstance(symmetric_actor, bool):
            raise ValueError(f"symmetric_actor must be True or False, got {symmetric_actor!r}")
        if symmetric_actor and use_sde:
            raise ValueError("symmetric_actor=True does not work with gSDE (use_sde=True): its noise is not mirrored")
        self.symmetric_actor = symmetric_actor
        self.mirror_maps: tuple | None = None
        if symmetric_actor:
            if mirror_maps is None:
                raise ValueError("symmetric_actor=True needs mirror_maps, the env's left-right mirror (CrossQ reads "
                                 "the env's mirror_maps attribute)")
            self.mirror_maps = mirror_arrays(mirror_maps)
            check_mirror_arrays(self.mirror_maps, observation_space, action_space, "symmetric_actor=True",
                                involution=True)
        if not isinstance(action_space, spaces.Box):
            raise ActionSpaceError(f"CrossQ needs a Box (continuous) action space, got {action_space}")
        if n_critics < 1:
            raise ValueError(f"n_critics must be >= 1, got {n_critics}")
        is_adam = optimizer_class in (th.optim.Adam, th.optim.AdamW)
        if optimizer_kwargs is None:
            # beta1 = 0.5 as in the CrossQ paper
            optimizer_kwargs = {"betas": (0.5, 0.999)} if is_adam else {}
        self._fused_optimizer = is_adam and "fused" not in optimizer_kwargs and "foreach" not in optimizer_kwargs
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
            normalize_images=normalize_images,
        )
        if net_arch is None:
            net_arch = [256, 256]
        actor_arch, critic_arch = get_actor_critic_arch(net_arch)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.batch_norm_params = {
            "batch_norm": batch_norm,
            "batch_norm_momentum": batch_norm_momentum,
            "batch_norm_eps": batch_norm_eps,
            "renorm_warmup_steps": renorm_warmup_steps,
            "norm": norm,
            "renorm_rmax": renorm_rmax,
            "renorm_dmax": renorm_dmax,
        }
        self.actor_batch_norm = batch_norm if actor_batch_norm is None else actor_batch_norm
        self.net_args = {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "activation_fn": self.activation_fn,
            "normalize_images": normalize_images,
            **self.batch_norm_params,
        }
        self.actor_kwargs = {
            **self.net_args,
            "net_arch": actor_arch,
            "batch_norm": self.actor_batch_norm,
            "use_sde": use_sde,
            "log_std_init": log_std_init,
            "use_expln": use_expln,
            "clip_mean": clip_mean,
        }
        self.critic_kwargs = {
            **self.net_args,
            "net_arch": critic_arch,
            "n_critics": n_critics,
            "share_features_extractor": share_features_extractor,
        }
        self.share_features_extractor = share_features_extractor
        self._build(lr_schedule)
        if self.mirror_maps is not None:
            self.actor.set_mirror(mirror_tensors(self.mirror_maps, self.device))  # type: ignore[arg-type]

    def _make_optimizer(self, params: list[nn.Parameter], lr: float) -> th.optim.Optimizer:
        kwargs = dict(self.optimizer_kwargs)
        if self._fused_optimizer:
            kwargs["fused"] = True
            try:
                return self.optimizer_class(params, lr=lr, **kwargs)  # type: ignore[call-arg]
            except (RuntimeError, ValueError, TypeError):
                kwargs["fused"] = False
                kwargs["foreach"] = True
        return self.optimizer_class(params, lr=lr, **kwargs)  # type: ignore[call-arg]

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        self.actor.optimizer = self._make_optimizer(list(self.actor.parameters()), lr_schedule(1))
        # With a shared features extractor, only the actor loss trains it
        features_extractor = self.actor.features_extractor if self.share_features_extractor else None
        self.critic = self.make_critic(features_extractor=features_extractor)
        self.critic.optimizer = self._make_optimizer(self._critic_parameters(), lr_schedule(1))

    def flatten_parameters(self) -> None:
        """Put the parameters (and gradients) of the actor and of the critic each into one contiguous buffer
        (:mod:`sb3_crossq_loco.crossq.flat`) and make their optimizers step that single flat tensor. Only for
        element-wise optimizers (Adam, AdamW); a no-op otherwise. Call it after moving the policy to its device
        (``CrossQ`` does).
        """
        if self.optimizer_class not in (th.optim.Adam, th.optim.AdamW):
            return
        flatten(self.actor, list(self.actor.parameters()), self._make_optimizer)
        flatten(self.critic, self._critic_parameters(), self._make_optimizer)

    bind_flat_grads = staticmethod(bind_flat_grads)

    def _apply(self, fn: Any, recurse: bool = True) -> "CrossQPolicy":
        """Keep the flat buffers of :meth:`flatten_parameters` through ``.to()``, ``.double()`` and the like.

        Converting the module converts each parameter on its own, which would cut them loose from the flat
        buffer the optimizer steps. So the buffers are undone first and rebuilt after, and the optimizers'
        state (Adam's moments, the learning rate) is carried over, converted like the parameters.
        """
        flat_nets = [net for net in (self.actor, self.critic) if is_flat(net)]
        states = {id(net): unflatten(net) for net in flat_nets}
        super()._apply(fn, recurse)
        if flat_nets:
            for net in flat_nets:  # fresh, separate gradients: flatten_parameters makes views of a new buffer
                for param in net.parameters():
                    param.grad = None
            self.flatten_parameters()
            for net in flat_nets:
                net.optimizer.load_state_dict(states[id(net)])  # casts the moments to the new device and dtype
        return self

    def _critic_parameters(self) -> list[nn.Parameter]:
        if self.share_features_extractor:
            return [p for name, p in self.critic.named_parameters() if "features_extractor" not in name]
        return list(self.critic.parameters())

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.net_args["activation_fn"],
                use_sde=self.actor_kwargs["use_sde"],
                log_std_init=self.actor_kwargs["log_std_init"],
                use_expln=self.actor_kwargs["use_expln"],
                clip_mean=self.actor_kwargs["clip_mean"],
                n_critics=self.critic_kwargs["n_critics"],
                lr_schedule=self._dummy_schedule,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
                share_features_extractor=self.share_features_extractor,
                actor_batch_norm=self.actor_batch_norm,
                symmetric_actor=self.symmetric_actor,
                mirror_maps=self.mirror_maps,
                **self.batch_norm_params,
            )
        )
        return data

    def reset_noise(self, batch_size: int = 1) -> None:
        """Sample new weights for the gSDE exploration matrix.

        :param batch_size: Number of exploration matrices
        """
        self.actor.reset_noise(batch_size=batch_size)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        """Create the actor.

        :param features_extractor: Features extractor to use, ``None`` for a new one
        :return: The actor
        """
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return Actor(**actor_kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CrossQCritic:
        """Create the critic ensemble.

        :param features_extractor: Features extractor to use, ``None`` for a new one
        :return: The critic
        """
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return CrossQCritic(**critic_kwargs).to(self.device)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """:param obs: Observation batch
        :param deterministic: Mean action instead of a sample
        :return: Squashed actions in [-1, 1]
        """
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.actor(observation, deterministic)

    def set_training_mode(self, mode: bool) -> None:
        """Put the policy in training or evaluation mode (normalisation layers: batch or running statistics).

        :param mode: Training mode or not
        """
        if self.training == mode and self.actor.training == mode and self.critic.training == mode:
            return  # SB3 calls this every env step; walking all modules costs ~0.1 ms
        self.actor.set_training_mode(mode)
        self.critic.set_training_mode(mode)
        self.training = mode

    def load_sb3_contrib_state_dict(self, state_dict: dict[str, th.Tensor]) -> None:
        """Load the weights and normalisation statistics of an ``sb3_contrib`` CrossQ policy with the same structure
        (e.g. ``sb3_contrib_model.policy.state_dict()``) into this policy.

        :param state_dict: State dict of ``sb3_contrib.crossq.policies.CrossQPolicy``
        """
        self.load_state_dict(convert_sb3_contrib_state_dict(state_dict, self))


MlpPolicy = CrossQPolicy


class MultiInputPolicy(CrossQPolicy):
    """:class:`CrossQPolicy` for ``Dict`` observation spaces (``CombinedExtractor`` by default); all keywords as
    :class:`CrossQPolicy`.

    :param observation_space: Observation space (``Dict``)
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule
    :param kwargs: Keywords of :class:`CrossQPolicy`
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )
