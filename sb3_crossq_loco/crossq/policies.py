"""Policies (actor, critic ensemble, normalisation layers) of :class:`sb3_crossq_loco.CrossQ`."""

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

#: Accepted values of the ``norm`` policy keyword
NORMS = ("batch_norm", "batch_renorm")


class ActionSpaceError(ValueError, AssertionError):
    """An action space CrossQ cannot act in (not a ``Box``): a ``ValueError`` that names it, and the
    ``AssertionError`` SB3's algorithms raise for an unsupported space, so code written for either catches it.
    """


class BatchRenorm(nn.Module):
    """Batch normalisation (Ioffe & Szegedy, 2015) or batch renormalisation (Ioffe, 2017, https://arxiv.org/abs/1702.03275)
    over the batch dimension (``-2``) of a ``(batch, features)`` or ``(members, batch, features)`` input.

    In training mode the batch mean and the *unbiased* batch variance normalise the input and update the running
    statistics with an exponential moving average (rate ``momentum``). With ``renorm=True``, after ``warmup_steps``
    training-mode calls the batch statistics are corrected towards the running statistics with the clipped factors
    ``r = clip(std_B / std_run, 1/r_max, r_max)`` and ``d = clip((mean_B - mean_run) / std_run, -d_max, d_max)``
    (no gradient through ``r``, ``d``). Before that, and always with ``renorm=False``, it is plain batch norm.
    In evaluation mode the running statistics are used and not updated. The arithmetic follows
    ``sb3_contrib.common.torch_layers.BatchRenorm`` (same statistics, same state), so weights can be exchanged.

    :param num_features: Number of features (last dimension of the input)
    :param eps: Added to the variance before the square root
    :param momentum: Rate of the running statistics' moving average, in (0, 1]
        (``0.01`` here equals flax/JAX ``momentum=0.99``)
    :param warmup_steps: Number of training-mode calls with plain batch statistics before renormalisation starts
        (only with ``renorm=True``)
    :param renorm: Batch renormalisation (``True``) or batch normalisation (``False``)
    :param rmax: Clip bound ``r_max`` of the scale correction (>= 1)
    :param dmax: Clip bound ``d_max`` of the shift correction (>= 0)
    :param ensemble_size: ``0`` for a single network (input ``(batch, features)``), else the number of ensemble
        members (input ``(members or 1, batch, features)``, one set of statistics and affine parameters per member)
    """

    def __init__(
        self,
        num_features: int,
        eps: float = 0.001,
        momentum: float = 0.01,
        warmup_steps: int = 100_000,
        renorm: bool = True,
        rmax: float = 3.0,
        dmax: float = 5.0,
        ensemble_size: int = 0,
    ) -> None:
        super().__init__()
        shape = (ensemble_size, 1, num_features) if ensemble_size else (num_features,)
        self.register_buffer("ra_mean", th.zeros(shape))
        self.register_buffer("ra_var", th.ones(shape))
        self.register_buffer("steps", th.tensor(0, dtype=th.long))
        self.scale = nn.Parameter(th.ones(shape))
        self.bias = nn.Parameter(th.zeros(shape))
        self.num_features = num_features
        self.eps = eps
        self.momentum = momentum
        self.warmup_steps = warmup_steps
        self.renorm = renorm
        self.rmax = rmax
        self.dmax = dmax
        self.ensemble_size = ensemble_size
        # Python mirror of the ``steps`` buffer: avoids a tensor op and a device sync per call
        self._steps = 0
        self._renorm_active = self.renorm and self._steps > self.warmup_steps

    def _save_to_state_dict(self, destination: dict[str, Any], prefix: str, keep_vars: bool) -> None:
        self.steps.fill_(self._steps)
        super()._save_to_state_dict(destination, prefix, keep_vars)

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any) -> None:
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._steps = int(self.steps)
        self._renorm_active = self.renorm and self._steps > self.warmup_steps

    @property
    def n_updates(self) -> int:
        """Number of training-mode calls so far (the ``steps`` buffer)."""
        return self._steps

    def forward(self, x: th.Tensor, train: bool | None = None, detach_params: bool = False) -> th.Tensor:
        """Normalise ``x``.

        :param x: Input of shape ``(batch, features)`` or ``(members or 1, batch, features)``
        :param train: Use (and update) batch statistics; ``None`` follows ``self.training``
        :param detach_params: Use detached affine parameters (no gradient to them)
        :return: The normalised input, broadcast to ``(members, batch, features)`` for an ensemble
        """
        scale, bias = (self.scale.detach(), self.bias.detach()) if detach_params else (self.scale, self.bias)
        if train is None:
            train = self.training
        if not train:
            # (x - mean) * a + bias as ONE pass over x: x * a + (bias - mean * a), the per-feature part is small
            a = scale * th.rsqrt(self.ra_var + self.eps)
            return th.addcmul(bias - self.ra_mean * a, x, a)
        if th.compiler.is_compiling():
            # Traced by torch.compile: plain autograd formula (inductor fuses it); the step counter is advanced
            # by the caller (``advance()``) so that no Python int changes inside the compiled graph
            return self._forward_autograd(x, scale, bias, self._renorm_active)
        renorm_active = self._renorm_active
        self.advance()
        return _BatchRenormFunction.apply(
            x, scale, bias, self.ra_mean, self.ra_var, self.momentum, self.eps, renorm_active, self.rmax, self.dmax
        )

    def advance(self) -> None:
        """Count one training-mode call (done by :meth:`forward` itself except inside ``torch.compile``)."""
        self._steps += 1
        # A plain bool attribute: torch.compile guards on it (one recompilation when renormalisation starts)
        self._renorm_active = self.renorm and self._steps > self.warmup_steps

    def _forward_autograd(self, x: th.Tensor, scale: th.Tensor, bias: th.Tensor, renorm_active: bool) -> th.Tensor:
        m = x.shape[-2]
        batch_mean = x.mean(dim=-2, keepdim=True)
        xc = x - batch_mean
        batch_var = (xc * xc).sum(dim=-2, keepdim=True) / (m - 1)
        if renorm_active:
            with th.no_grad():
                running_std = th.sqrt(self.ra_var + self.eps)
                r = (th.sqrt(batch_var + self.eps) / running_std).clamp(1 / self.rmax, self.rmax)
                d = ((batch_mean - self.ra_mean) / running_std).clamp(-self.dmax, self.dmax)
            xc = xc + d / r * batch_var.sqrt()
            inv_sigma = th.rsqrt(batch_var / r**2 + self.eps)
        else:
            inv_sigma = th.rsqrt(batch_var + self.eps)
        with th.no_grad():
            if batch_mean.dim() != self.ra_mean.dim():
                self.ra_mean.lerp_(batch_mean.squeeze(-2), self.momentum)
                self.ra_var.lerp_(batch_var.squeeze(-2), self.momentum)
            else:
                self.ra_mean.lerp_(batch_mean, self.momentum)
                self.ra_var.lerp_(batch_var, self.momentum)
        return th.addcmul(bias, xc, scale * inv_sigma)

    def extra_repr(self) -> str:
        """:return: The layer's settings, for ``print(module)``"""
        kind = "renorm" if self.renorm else "norm"
        return (
            f"{self.num_features}, {kind}, eps={self.eps}, momentum={self.momentum}, warmup_steps={self.warmup_steps}, "
            f"rmax={self.rmax}, dmax={self.dmax}, ensemble_size={self.ensemble_size}"
        )


class _NormLayers:
    """What the actor and the critic ensemble do with their normalisation layers ``self.norms`` (None without)."""

    norms: nn.ModuleList | None

    def set_bn_training_mode(self, mode: bool) -> None:
        """Set the mode of the normalisation layers only (training: batch statistics, updated running statistics).

        :param mode: Training mode or not
        """
        if self.norms is not None:
            for module in self.norms:
                module.train(mode)

    def norm_steps(self) -> list[int]:
        """The step counters of the normalisation layers (see :meth:`advance_norms`)."""
        return [] if self.norms is None else [module.n_updates for module in self.norms]

    def advance_norms(self, since: list[int] | None = None) -> None:
        """Count one training-mode pass in the normalisation layers, after a pass that does not count itself.

        :param since: Counters read before the pass (:meth:`norm_steps`). If given, only layers whose counter has
            not moved since are advanced (a ``torch.compile``-d forward run eagerly by dynamo counts itself)
        """
        if self.norms is None:
            return
        for i, module in enumerate(self.norms):
            if since is None or module.n_updates == since[i]:
                module.advance()


def batch_affine(
    mean: th.Tensor,
    var: th.Tensor,
    ra_mean: th.Tensor,
    ra_var: th.Tensor,
    scale: th.Tensor,
    bias: th.Tensor,
    eps: float,
    renorm_active: bool,
    rmax: float,
    dmax: float,
) -> tuple[th.Tensor, th.Tensor, th.Tensor, tuple[th.Tensor, th.Tensor, th.Tensor] | None]:
    """The per-feature affine map of training-mode batch (re)normalisation: ``y = a * (x - mean) + b``.

    With renormalisation, ``r = clip(std_B / std_run, 1/r_max, r_max)`` and ``d = clip((mean_B - mean_run) /
    std_run, -d_max, d_max)`` (from the running statistics *before* this batch's update), ``sigma = sqrt(v / r^2 +
    eps)`` and ``b = bias + a * k sqrt(v)`` with ``k = d / r``; without it ``sigma = sqrt(v + eps)``, ``b = bias``.

    :param mean: Batch mean
    :param var: Unbiased batch variance ``v``
    :param ra_mean: Running mean
    :param ra_var: Running variance
    :param scale: Affine scale
    :param bias: Affine bias
    :param eps: Added to the variance
    :param renorm_active: Renormalise (after the warm-up)
    :param rmax: Clip bound of ``r``
    :param dmax: Clip bound of ``d``
    :return: ``a = scale / sigma``, ``b``, ``1 / sigma`` and, when renormalising, ``(r, sqrt(v), k sqrt(v))``
    """
    if renorm_active:
        running_std = th.sqrt(ra_var + eps)
        r = (th.sqrt(var + eps) / running_std).clamp_(1 / rmax, rmax)
        d = ((mean - ra_mean) / running_std).clamp_(-dmax, dmax)
        std = var.sqrt()
        ks = d / r * std
        inv_sigma = th.rsqrt(var / r**2 + eps)
        a = scale * inv_sigma
        return a, bias + a * ks, inv_sigma, (r, std, ks)
    inv_sigma = th.rsqrt(var + eps)
    return scale * inv_sigma, bias, inv_sigma, None


def batch_scale_grad(
    s_gxc: th.Tensor,
    dbias: th.Tensor,
    inv_sigma: th.Tensor,
    renorm: tuple[th.Tensor, th.Tensor, th.Tensor] | None,
) -> th.Tensor:
    """Gradient of the normalisation's scale (see :func:`batch_affine`).

    :param s_gxc: ``sum_m g * (x - mean)``, ``g`` the gradient of the output
    :param dbias: ``sum_m g`` (the bias gradient)
    :param inv_sigma: ``1 / sigma``
    :param renorm: ``(r, sqrt(v), k sqrt(v))`` when renormalising, else None
    :return: ``dscale``
    """
    if renorm is not None:
        return (s_gxc + renorm[2] * dbias) * inv_sigma
    return s_gxc * inv_sigma


def batch_input_grad_coef(
    dscale: th.Tensor,
    dbias: th.Tensor,
    scale: th.Tensor,
    inv_sigma: th.Tensor,
    renorm: tuple[th.Tensor, th.Tensor, th.Tensor] | None,
    m: int,
) -> th.Tensor:
    """The per-feature ``coef`` of the normalisation's input gradient ``dx = a (g - dbias / M) + (x - mean) coef``
    (see :func:`batch_affine`; ``M`` the batch size).

    :param dscale: Gradient of the scale (:func:`batch_scale_grad`)
    :param dbias: Gradient of the bias
    :param scale: Affine scale
    :param inv_sigma: ``1 / sigma``
    :param renorm: ``(r, sqrt(v), k sqrt(v))`` when renormalising, else None
    :param m: Batch size
    :return: ``coef``
    """
    s2 = scale * dscale
    if renorm is not None:
        r, std, ks = renorm
        return (ks / std**2 * (scale * dbias) * inv_sigma - s2 * inv_sigma**2 / r**2) / (m - 1)
    return -s2 * inv_sigma**2 / (m - 1)


def batch_norm_train(
    x: th.Tensor,
    scale: th.Tensor,
    bias: th.Tensor,
    ra_mean: th.Tensor,
    ra_var: th.Tensor,
    momentum: float,
    eps: float,
    renorm_active: bool,
    rmax: float,
    dmax: float,
) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, tuple[th.Tensor, th.Tensor, th.Tensor] | None]:
    """Training-mode batch (re)normalisation over dimension -2 (unbiased batch variance), updating the running
    statistics in place; no autograd of its own (see :class:`_BatchRenormFunction`).

    :param x: Input ``(batch, features)`` or ``(members or 1, batch, features)``
    :param scale: Affine scale
    :param bias: Affine bias
    :param ra_mean: Running mean (updated)
    :param ra_var: Running variance (updated)
    :param momentum: Rate of the running statistics' moving average
    :param eps: Added to the variance
    :param renorm_active: Renormalise (after the warm-up)
    :param rmax: Clip bound of ``r``
    :param dmax: Clip bound of ``d``
    :return: The output ``y = a * xc + b``, the centred input ``xc``, ``a``, ``1 / sigma`` and the renorm factors
        of :func:`batch_affine` (what :func:`batch_norm_grads` needs)
    """
    m = x.shape[-2]
    mean = x.mean(dim=-2, keepdim=True)
    xc = x - mean
    var = (xc * xc).sum(dim=-2, keepdim=True) / (m - 1)
    a, b, inv_sigma, renorm = batch_affine(mean, var, ra_mean, ra_var, scale, bias, eps, renorm_active, rmax, dmax)
    y = th.addcmul(b, xc, a)
    # Running statistics (torch convention: new = old + momentum * (batch - old)), from the raw batch stats
    if mean.dim() != ra_mean.dim():
        mean, var = mean.squeeze(-2), var.squeeze(-2)
    ra_mean.lerp_(mean, momentum)
    ra_var.lerp_(var, momentum)
    return y, xc, a, inv_sigma, renorm


def batch_norm_grads(
    grad: th.Tensor,
    xc: th.Tensor,
    scale: th.Tensor,
    a: th.Tensor,
    inv_sigma: th.Tensor,
    renorm: tuple[th.Tensor, th.Tensor, th.Tensor] | None,
    input_grad: bool = True,
) -> tuple[th.Tensor | None, th.Tensor, th.Tensor]:
    """Backward of :func:`batch_norm_train`.

    :param grad: Gradient of the output
    :param xc: Centred input (from :func:`batch_norm_train`)
    :param scale: Affine scale
    :param a: ``scale / sigma``
    :param inv_sigma: ``1 / sigma``
    :param renorm: Renorm factors, or None
    :param input_grad: Also compute the input gradient
    :return: ``dx`` (None unless ``input_grad``; the shape of ``grad``), ``dscale`` and ``dbias`` (kept dimensions)
    """
    m = xc.shape[-2]
    dbias = grad.sum(dim=-2, keepdim=True)
    s_gxc = (grad * xc).sum(dim=-2, keepdim=True)
    dscale = batch_scale_grad(s_gxc, dbias, inv_sigma, renorm)
    dx = None
    if input_grad:
        coef = batch_input_grad_coef(dscale, dbias, scale, inv_sigma, renorm, m)
        dx = th.addcmul(th.addcmul(-a * dbias / m, xc, coef), grad, a)
    return dx, dscale, dbias


class _BatchRenormFunction(th.autograd.Function):
    """Training-mode batch (re)normalisation with a hand-written backward: 5 large tensor ops forward and at most
    5 backward, instead of the ~20 nodes autograd records for the same formula. Same arithmetic as
    sb3_contrib's ``BatchRenorm`` (unbiased batch variance, statistics over dimension -2), exact gradient.

    With ``xc = x - mean_B``, ``v`` the unbiased batch variance, the output is ``y = a * xc + b`` per feature with
    ``a = scale / sigma``, ``b = bias + a * k * sqrt(v)``, ``sigma = sqrt(v / r^2 + eps)``, ``k = d / r``
    (``r = 1, d = 0`` for plain batch norm and during the renorm warm-up). Backward, for ``g = dL/dy``:
    ``dbias = sum g``, ``dscale = (sum g * xc + k sqrt(v) dbias) / sigma`` and
    ``dx = a (g - dbias / M) + xc * B`` with ``B = (k S1 / (sqrt(v) sigma) - S2 / (r^2 sigma^2)) / (M - 1)``,
    ``S1 = scale * dbias``, ``S2 = scale * dscale`` (M: batch size).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        x: th.Tensor,
        scale: th.Tensor,
        bias: th.Tensor,
        ra_mean: th.Tensor,
        ra_var: th.Tensor,
        momentum: float,
        eps: float,
        renorm_active: bool,
        rmax: float,
        dmax: float,
    ) -> th.Tensor:
        y, xc, a, inv_sigma, renorm = batch_norm_train(
            x, scale, bias, ra_mean, ra_var, momentum, eps, renorm_active, rmax, dmax
        )
        ctx.save_for_backward(xc, scale, a, inv_sigma, *(renorm or ()))
        ctx.renorm_active = renorm_active
        ctx.x_shape = x.shape
        return y

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor | None, ...]:  # type: ignore[override]
        xc, scale, a, inv_sigma, *saved = ctx.saved_tensors
        renorm = tuple(saved) if ctx.renorm_active else None
        dx, dscale, dbias = batch_norm_grads(grad, xc, scale, a, inv_sigma, renorm, ctx.needs_input_grad[0])
        if dx is not None and dx.shape != ctx.x_shape:  # input shared by all ensemble members
            dx = dx.sum(dim=0, keepdim=True)
        dscale = dscale.reshape(scale.shape) if ctx.needs_input_grad[1] else None
        dbias = dbias.reshape(scale.shape) if ctx.needs_input_grad[2] else None
        return dx, dscale, dbias, None, None, None, None, None, None, None


class EnsembleLinear(nn.Module):
    """``n`` independent linear layers evaluated as one batched matrix product (``torch.baddbmm``).

    The weight is stored as ``(n, in_features, out_features)``, i.e. member ``i`` computes ``x @ weight[i] +
    bias[i]``; each member is initialised like ``torch.nn.Linear`` (uniform in ``±1/sqrt(in_features)``).

    :param n: Number of members
    :param in_features: Input dimension
    :param out_features: Output dimension
    """

    def __init__(self, n: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(th.empty(n, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(th.empty(n, 1, out_features).uniform_(-bound, bound))
        self.n = n
        self.in_features = in_features
        self.out_features = out_features

    def forward(self, x: th.Tensor, detach_params: bool = False) -> th.Tensor:
        """:param x: Input of shape ``(n, batch, in_features)`` or ``(1, batch, in_features)`` (shared by all members)
        :param detach_params: Use detached parameters (no gradient to them)
        :return: Output of shape ``(n, batch, out_features)``
        """
        weight, bias = (self.weight.detach(), self.bias.detach()) if detach_params else (self.weight, self.bias)
        if x.shape[0] != self.n:
            x = x.expand(self.n, -1, -1)
        return th.baddbmm(bias, x, weight)

    def extra_repr(self) -> str:
        """:return: The layer's sizes, for ``print(module)``"""
        return f"n={self.n}, in_features={self.in_features}, out_features={self.out_features}"


def _activate(activation: nn.Module, x: th.Tensor) -> th.Tensor:
    """Apply ``activation``; ReLU in place (``x`` is a fresh matmul output that backward does not need)."""
    if type(activation) is nn.ReLU:
        return th.relu_(x)
    return activation(x)


def _is_flat(features_extractor: nn.Module, observation_space: spaces.Space) -> bool:
    """Whether features are the (float) observation itself: no extractor work is needed."""
    return (
        type(features_extractor) is FlattenExtractor
        and isinstance(observation_space, spaces.Box)
        and len(observation_space.shape) == 1
    )


class Actor(_NormLayers, BasePolicy):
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
        self.mirror: tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor] | None = None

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
        self.mirror = mirror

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
            latent_pi = self.latent(th.cat([obs, obs[:, obs_perm] * obs_sign]), train)  # type: ignore[index]
            mean_actions, raw_log_std = self.mu(latent_pi), self.log_std(latent_pi)  # type: ignore[operator]
            mean_actions = 0.5 * (mean_actions[:n] + mean_actions[n:, action_perm] * action_sign)
            log_std = 0.5 * (raw_log_std[:n] + raw_log_std[n:, action_perm])
            return mean_actions, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX), {}
        latent_pi = self.latent(obs, train)
        mean_actions = self.mu(latent_pi)
        if self.use_sde:
            return mean_actions, self.log_std, dict(latent_sde=latent_pi)
        log_std = self.log_std(latent_pi).clamp(LOG_STD_MIN, LOG_STD_MAX)  # type: ignore[operator]
        return mean_actions, log_std, {}

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """Squashed action in [-1, 1]; normalisation layers follow ``self.training``.

        :param obs: Observation batch
        :param deterministic: Mean action (``tanh(mean)``) instead of a sample
        :return: Actions of shape ``(batch, action_dim)``
        """
        mean_actions, log_std, kwargs = self.get_action_dist_params(obs)
        if self.use_sde:
            return self.action_dist.actions_from_params(mean_actions, log_std, deterministic=deterministic, **kwargs)
        if deterministic:
            return th.tanh(mean_actions)
        return th.tanh(mean_actions + th.empty_like(mean_actions).normal_() * log_std.exp())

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


class CrossQCritic(_NormLayers, BaseModel):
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
    ) -> None:
        if norm not in NORMS:
            raise ValueError(f"Unknown norm {norm!r}: expected one of {NORMS}")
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
        """Put the parameters (and gradients) of the actor and of the critic each into one contiguous buffer and make
        their optimizers step that single flat tensor: one kernel per optimizer step and one ``zero_()`` per
        ``zero_grad`` instead of one per parameter tensor. The module parameters become views of the buffers, so
        ``state_dict``/``load_state_dict`` (which copies in place) keep working. Only for element-wise optimizers
        (Adam, AdamW); a no-op otherwise. Call it after moving the policy to its device (``CrossQ`` does).
        """
        if self.optimizer_class not in (th.optim.Adam, th.optim.AdamW):
            return
        for net, params in ((self.actor, list(self.actor.parameters())), (self.critic, self._critic_parameters())):
            if getattr(net, "flat_params", None) is not None:
                continue
            flat = nn.Parameter(th.cat([p.detach().reshape(-1) for p in params]))
            flat.grad = th.zeros_like(flat)
            offset, views = 0, []
            for param in params:
                n = param.numel()
                param.data = flat.data[offset : offset + n].view_as(param)
                param.grad = flat.grad[offset : offset + n].view_as(param)
                views.append((param, param.grad))
                offset += n
            # Plain attributes, not registered: the flat buffer must not appear in parameters() or state_dict()
            object.__setattr__(net, "flat_params", flat)
            object.__setattr__(net, "flat_grad", flat.grad)
            object.__setattr__(net, "_grad_views", views)
            net.optimizer = self._make_optimizer([flat], net.optimizer.param_groups[0]["lr"])

    @staticmethod
    def bind_flat_grads(net: nn.Module) -> None:
        """Point every parameter's ``.grad`` of a flattened ``net`` back at its view of the flat gradient buffer
        (``Module.zero_grad()`` sets them to None; autograd would then write fresh tensors the optimizer never
        sees, and the hand-written updates would have nowhere to write). A few identity checks; a no-op for a
        network that is not flattened.

        :param net: the actor or the critic
        """
        flat = getattr(net, "flat_params", None)
        if flat is None:
            return
        if flat.grad is not net.flat_grad:
            flat.grad = net.flat_grad
        for param, view in net._grad_views:
            if param.grad is not view:
                param.grad = view

    def _apply(self, fn: Any, recurse: bool = True) -> "CrossQPolicy":
        """Keep the flat buffers of :meth:`flatten_parameters` through ``.to()``, ``.double()`` and the like.

        Converting the module converts each parameter on its own, which would cut them loose from the flat
        buffer the optimizer steps. So the buffers are undone first and rebuilt after, and the optimizers'
        state (Adam's moments, the learning rate) is carried over, converted like the parameters.
        """
        flat_nets = [net for net in (self.actor, self.critic) if getattr(net, "flat_params", None) is not None]
        states = {}
        for net in flat_nets:
            states[id(net)] = net.optimizer.state_dict()
            object.__setattr__(net, "flat_params", None)
            object.__setattr__(net, "flat_grad", None)
            object.__setattr__(net, "_grad_views", [])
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


def convert_sb3_contrib_state_dict(state_dict: dict[str, th.Tensor], policy: CrossQPolicy) -> dict[str, th.Tensor]:
    """Map the state dict of an ``sb3_contrib`` CrossQ policy (``nn.Sequential`` per critic, ``BatchRenorm1d``
    layers) to the layout of :class:`CrossQPolicy` (batched critic ensemble).

    :param state_dict: State dict of ``sb3_contrib.crossq.policies.CrossQPolicy``
    :param policy: The target policy (gives the structure)
    :return: State dict for ``policy.load_state_dict``
    """
    out: dict[str, th.Tensor] = {}
    norm_names = {"ra_mean": "ra_mean", "ra_var": "ra_var", "steps": "steps", "scale": "scale", "bias": "bias"}
    for key, value in state_dict.items():
        if key.startswith(("actor.features_extractor", "critic.features_extractor", "features_extractor")):
            out[key] = value
    # Actor: latent_pi is a Sequential [BN, Linear, act, BN, Linear, act, ..., BN]
    seq = sorted({int(k.split(".")[2]) for k in state_dict if k.startswith("actor.latent_pi.")})
    lin_idx = [i for i in seq if f"actor.latent_pi.{i}.weight" in state_dict]
    bn_idx = [i for i in seq if f"actor.latent_pi.{i}.ra_mean" in state_dict]
    for j, i in enumerate(lin_idx):
        out[f"actor.linears.{j}.weight"] = state_dict[f"actor.latent_pi.{i}.weight"]
        out[f"actor.linears.{j}.bias"] = state_dict[f"actor.latent_pi.{i}.bias"]
    for j, i in enumerate(bn_idx):
        for name, ours in norm_names.items():
            out[f"actor.norms.{j}.{ours}"] = state_dict[f"actor.latent_pi.{i}.{name}"]
    for head in ("mu", "log_std"):
        for key in [k for k in state_dict if k.startswith(f"actor.{head}")]:
            out[key] = state_dict[key]
    # Critic: qf{c} is a Sequential [BN, Linear, act, BN, Linear, act, BN, Linear]
    n = policy.critic.n_critics
    seq = sorted({int(k.split(".")[2]) for k in state_dict if k.startswith("critic.qf0.")})
    lin_idx = [i for i in seq if f"critic.qf0.{i}.weight" in state_dict]
    bn_idx = [i for i in seq if f"critic.qf0.{i}.ra_mean" in state_dict]
    for j, i in enumerate(lin_idx):
        out[f"critic.linears.{j}.weight"] = th.stack([state_dict[f"critic.qf{c}.{i}.weight"].T for c in range(n)])
        out[f"critic.linears.{j}.bias"] = th.stack([state_dict[f"critic.qf{c}.{i}.bias"][None] for c in range(n)])
    for j, i in enumerate(bn_idx):
        for name, ours in norm_names.items():
            if name == "steps":
                out[f"critic.norms.{j}.steps"] = state_dict[f"critic.qf0.{i}.steps"]
            else:
                out[f"critic.norms.{j}.{ours}"] = th.stack(
                    [state_dict[f"critic.qf{c}.{i}.{name}"][None] for c in range(n)]
                )
    return out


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
