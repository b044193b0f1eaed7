"""CrossQ's layers: batch (re)normalisation, written out so that its gradient can be too, and the linear layer of a
critic ensemble evaluated as one batched network.
"""

import math
from typing import Any

import torch as th
from torch import nn

__all__ = ["NORMS", "BatchRenorm", "EnsembleLinear", "NormLayers", "batch_affine", "batch_input_grad_coef",
           "batch_norm_grads", "batch_norm_train", "batch_scale_grad"]

#: Accepted values of the ``norm`` policy keyword
NORMS = ("batch_norm", "batch_renorm")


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
        # Plain int and bool attributes, written to the instance's dict: nn.Module.__setattr__ would look for a
        # parameter, buffer or submodule of the name first, at every update. torch.compile guards on the bool (one
        # recompilation when renormalisation starts).
        state = self.__dict__
        state["_steps"] = steps = state["_steps"] + 1
        state["_renorm_active"] = self.renorm and steps > self.warmup_steps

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


class NormLayers:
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
