"""The critic update of :class:`sb3_crossq_loco.CrossQ` written out by hand: forward and backward of the whole
critic ensemble in one function, with the normalisation folded into the linear layers.

Why: on the CPUs this package targets, an update at batch 2 x 128 and width 256 is bound by memory traffic, not by
arithmetic. Every element-wise pass over a ``(n_critics, 256, 256)`` activation streams 0.5 MB through a cache
that other tensors have just evicted, and one such pass costs as much as a fifth of a matrix product here.
Autograd's version of the same maths (batch normalisation as ``mean``, ``sub``, ``mul``, ``sum``, ``addcmul``, its
backward, ReLU, gradient accumulation) makes about twice as many passes as needed. This one:

- never materialises the normalised activations: a normalisation ``y = h * a + c`` (per feature; ``a``, ``c`` from
  the batch statistics) followed by a linear layer is the linear layer ``h @ (a * W) + (c @ W + bias)``;
- takes the batch statistics in three quick passes (no saved centred copy);
- gets the normalisation's parameter gradients from the weight gradient's matrix product (``P = h^T g``, then
  ``sum_m g_y h = rowsum(W * P)`` and ``sum_m g_y = (sum_m g) W^T``) instead of from passes over activations;
- folds the normalisation's input gradient into the matrix product that back-propagates through the linear layer
  (``baddbmm`` with the folded weight and the per-feature constant), then one ``addcmul_`` and ReLU's backward;
- skips the input gradient of the first layer (the observations and actions need none);
- writes every gradient straight into the flat gradient buffer (no zeroing, no accumulation).

Same arithmetic as the autograd path (``CrossQ._critic_loss``) up to float round-off:
``tests/test_crossq_fused.py`` checks loss, gradients and running statistics against it, for batch normalisation and
batch renormalisation, and ``tests/test_crossq_parity.py`` checks a whole update against sb3_contrib.
"""

from collections.abc import Callable

import torch as th
from torch import nn

from sb3_crossq_loco.crossq.policies import (
    BatchRenorm,
    CrossQCritic,
    batch_affine,
    batch_input_grad_coef,
    batch_scale_grad,
)

__all__ = ["critic_loss_and_grad", "supports_fused_critic"]


def supports_fused_critic(critic: CrossQCritic) -> bool:
    """Whether :func:`critic_loss_and_grad` can update ``critic``: normalisation layers, ReLU, flat observations
    (a ``FlattenExtractor``, which has no parameters), flat parameter and gradient buffers.

    :param critic: The critic ensemble
    :return: True if the hand-written update applies
    """
    return (
        critic.norms is not None
        and type(critic.activation) is nn.ReLU
        and critic._flat
        and getattr(critic, "flat_params", None) is not None
    )


class _Layer:
    """What the backward pass needs of one (normalisation, linear) pair."""

    __slots__ = ("h", "a", "c", "mean", "inv", "folded", "renorm")

    def __init__(self) -> None:
        self.h: th.Tensor  # input of the normalisation, (1 or n, M, d_in)
        self.a: th.Tensor  # per-feature scale of the normalisation, (n, 1, d_in)
        self.c: th.Tensor  # per-feature offset: y = h * a + c
        self.mean: th.Tensor  # batch mean, (1 or n, 1, d_in)
        self.inv: th.Tensor  # 1 / sigma
        self.folded: th.Tensor  # a^T * W, (n, d_in, d_out)
        self.renorm: tuple[th.Tensor, th.Tensor, th.Tensor] | None  # (r, std, k sqrt(v)) when renormalising


def _normalise(norm: BatchRenorm, h: th.Tensor, layer: _Layer) -> None:
    """Training-mode statistics of ``h`` (and the update of the running ones), as ``BatchRenorm.forward``."""
    # mean, then the centred sum of squares in a scratch tensor (torch's var_mean over a non-innermost dimension is
    # about 10x slower here; the uncentred sum of squares loses the variance of near-constant features)
    mean = h.mean(dim=-2, keepdim=True)
    dev = h - mean
    var = dev.mul_(dev).sum(dim=-2, keepdim=True).div_(h.shape[-2] - 1)
    renorm_active = norm._renorm_active
    norm.advance()
    a, shift, inv, layer.renorm = batch_affine(
        mean, var, norm.ra_mean, norm.ra_var, norm.scale, norm.bias, norm.eps, renorm_active, norm.rmax, norm.dmax
    )
    norm.ra_mean.lerp_(mean, norm.momentum)
    norm.ra_var.lerp_(var, norm.momentum)
    layer.h, layer.a, layer.c, layer.mean, layer.inv = h, a, shift - mean * a, mean, inv


def critic_loss_and_grad(
    critic: CrossQCritic,
    x: th.Tensor,
    n_current: int,
    target_fn: Callable[[th.Tensor], th.Tensor],
) -> th.Tensor:
    """CrossQ's critic loss on one joint batch, and its gradient written into the critic's parameter gradients.

    Same result as ``CrossQ._critic_loss`` followed by ``backward()`` (training-mode statistics, running statistics
    updated). Call under ``torch.no_grad()``; the gradients of every critic parameter are overwritten.

    :param critic: The critic ensemble (see :func:`supports_fused_critic`)
    :param x: Joint input ``(M, features + actions)``: the first ``n_current`` rows are the current ``(o, a)``, the
        rest ``(o', a')``
    :param n_current: Number of current rows (the batch size)
    :param target_fn: Maps the next rows' Q-values ``(n_critics, M - n_current, 1)`` to the TD target
        ``(n_current, 1)`` (no gradient flows through it)
    :return: The loss ``0.5 * sum_i mean((Q_i(o, a) - y)^2)`` (a 0-dim tensor)
    """
    norms, linears = critic.norms, critic.linears
    assert norms is not None
    n_layers = len(linears)
    m = x.shape[0]
    layers = [_Layer() for _ in range(n_layers)]

    # ---- forward: z = h @ (a^T * W) + (c @ W + bias), ReLU on the hidden layers
    h = x.unsqueeze(0)
    for i, linear in enumerate(linears):
        layer = layers[i]
        _normalise(norms[i], h, layer)
        weight = linear.weight
        layer.folded = weight * layer.a.transpose(1, 2)
        offset = th.baddbmm(linear.bias, layer.c, weight)
        inp = h if h.shape[0] == linear.n else h.expand(linear.n, -1, -1)
        h = th.baddbmm(offset, inp, layer.folded)
        if i < n_layers - 1:
            h.relu_()
    q = h  # (n, M, 1)

    # ---- loss and its gradient with respect to q (zero for the next rows: the target is detached)
    diff = q[:, :n_current] - target_fn(q[:, n_current:])
    loss = 0.5 * diff.square().mean(dim=(1, 2)).sum()
    grad = th.zeros_like(q)
    th.mul(diff, 1.0 / n_current, out=grad[:, :n_current])

    # ---- backward
    for i in reversed(range(n_layers)):
        layer, linear, norm = layers[i], linears[i], norms[i]
        weight = linear.weight
        h = layer.h if layer.h.shape[0] == linear.n else layer.h.expand(linear.n, -1, -1)
        # Linear layer: dW = y^T g = a^T * (h^T g) + c^T (sum_m g), dbias = sum_m g
        prod = th.bmm(h.transpose(1, 2), grad)  # P = h^T g, (n, d_in, d_out)
        grad_sum = grad.sum(dim=-2, keepdim=True)  # (n, 1, d_out)
        assert weight.grad is not None and linear.bias.grad is not None
        th.mul(prod, layer.a.transpose(1, 2), out=weight.grad)
        weight.grad.baddbmm_(layer.c.transpose(1, 2), grad_sum)
        linear.bias.grad.copy_(grad_sum)
        # Normalisation: with g_y = g W^T, sum_m g_y = (sum_m g) W^T and sum_m g_y h = rowsum(W * P)
        dbias = th.bmm(grad_sum, weight.transpose(1, 2))  # (n, 1, d_in)
        s_gh = (weight * prod).sum(dim=-1).unsqueeze(1)  # (n, 1, d_in)
        s_gxc = s_gh - layer.mean * dbias  # sum_m g_y (h - mean)
        dscale = batch_scale_grad(s_gxc, dbias, layer.inv, layer.renorm)
        assert norm.scale.grad is not None and norm.bias.grad is not None
        norm.scale.grad.copy_(dscale)
        norm.bias.grad.copy_(dbias)
        if i == 0:
            break  # the inputs need no gradient
        # dh = a g_y + (h - mean) coef - a dbias / M  (as the hand-written BatchRenorm backward), then ReLU's backward
        coef = batch_input_grad_coef(dscale, dbias, norm.scale, layer.inv, layer.renorm, m)
        const = -layer.a * dbias / m - layer.mean * coef
        if layer.folded.shape[-1] == 1:  # output layer: an outer product
            dh = th.addcmul(const, grad, layer.folded.transpose(1, 2))
        else:
            dh = th.baddbmm(const, grad, layer.folded.transpose(1, 2))  # a g_y + const
        dh.addcmul_(layer.h, coef)
        grad = th.ops.aten.threshold_backward(dh, layer.h, 0)
    return loss
