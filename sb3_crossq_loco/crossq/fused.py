"""The critic and actor updates of :class:`sb3_crossq_loco.CrossQ` written out by hand.

:func:`critic_loss_and_grad`: forward and backward of the whole critic ensemble in one function, with the
normalisation folded into the linear layers (below). :func:`actor_loss_and_grad`: the actor loss's forward and
backward without an autograd graph, the critics' running statistics folded into their linear layers and only the
action's gradient taken through them. The squashed Gaussian's gradient is taken in closed form: its Gaussian term
does not depend on the mean or the log-std (``gaussian - mean = noise * std``), which autograd finds only after
adding two terms of size ``noise / std`` that cancel; at the lower log-std clamp (std = e^-20) that leaves
percent-level float32 round-off in autograd's gradient of the mean and none here.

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
- writes the products with a single row or column (the folded offset ``c @ W``, the output layer, the outer
  products of the backward) as broadcasts and sums, which the compiler fuses into passes that read the same tensors
  anyway: as library calls, each costs tens of microseconds, mostly in dispatch;
- writes every gradient straight into the flat gradient buffer (no zeroing, no accumulation).

Same arithmetic as the autograd paths (``CrossQ._critic_loss``, ``CrossQ._actor_loss``) up to float round-off
(except autograd's round-off at the lower log-std clamp, above): ``tests/test_crossq_fused.py`` checks losses,
gradients and running statistics against them, for batch normalisation and batch renormalisation, and
``tests/test_crossq_parity.py`` checks whole updates against sb3_contrib.
"""

from collections.abc import Callable

import torch as th
from torch import nn

from sb3_crossq_loco.crossq.mirror import average_with_mirror, with_mirror_images
from sb3_crossq_loco.crossq.policies import (
    _LOG_SQRT_2PI,
    _TANH_EPS,
    LOG_STD_MAX,
    LOG_STD_MIN,
    Actor,
    BatchRenorm,
    CrossQCritic,
    batch_affine,
    batch_input_grad_coef,
    batch_norm_grads,
    batch_norm_train,
    batch_scale_grad,
)

__all__ = ["actor_loss_and_grad", "critic_loss_and_grad", "supports_fused_actor", "supports_fused_critic"]



def _row_times(v: th.Tensor, w: th.Tensor) -> th.Tensor:
    """``v @ w`` for a row ``v`` ``(n, 1, k)`` and ``w`` ``(n, k, d)``. Compiled, as a product and a sum, which the
    compiler fuses into the pass that reads ``w`` anyway (a matrix product with one row is a library call of its own);
    eager, as the matrix product (the product and the sum would each be a pass of their own).
    """
    if th.compiler.is_compiling():
        return (v.transpose(1, 2) * w).sum(dim=1, keepdim=True)
    return th.bmm(v, w)


def _times_column(h: th.Tensor, w: th.Tensor) -> th.Tensor:
    """``h @ w`` for ``h`` ``(n, m, k)`` and a column ``w`` ``(n, k, 1)`` (the output layer), as :func:`_row_times`.
    """
    if th.compiler.is_compiling():
        return (h * w.transpose(1, 2)).sum(dim=-1, keepdim=True)
    return th.bmm(h, w)


def _plus_times(offset: th.Tensor, h: th.Tensor, w: th.Tensor) -> th.Tensor:
    """``offset + h @ w`` for ``h`` ``(n, m, k)`` and ``w`` ``(n, k, d)``: one ``baddbmm``, or for the output layer's
    column (``d == 1``) :func:`_times_column` and the sum.
    """
    if w.shape[-1] == 1:
        return _times_column(h, w) + offset
    return th.baddbmm(offset, h, w)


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
    # the step counter is advanced by the caller (no Python int changes inside a torch.compile-d trace)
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
    updated, but not their step counters: call ``critic.advance_norms()`` after). Call under ``torch.no_grad()``; the
    gradients of every critic parameter are overwritten.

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
        offset = linear.bias + _row_times(layer.c, weight)
        inp = h if h.shape[0] == linear.n else h.expand(linear.n, -1, -1)
        h = _plus_times(offset, inp, layer.folded)
        if i < n_layers - 1:
            h.relu_()
    q = h  # (n, M, 1)

    # ---- loss and its gradient with respect to q (zero for the next rows: the target is detached)
    diff = q[:, :n_current] - target_fn(q[:, n_current:])
    loss = 0.5 * diff.square().mean(dim=(1, 2)).sum()
    grad = th.cat([diff * (1.0 / n_current), th.zeros_like(q[:, n_current:])], dim=1)

    # ---- backward
    for i in reversed(range(n_layers)):
        layer, linear, norm = layers[i], linears[i], norms[i]
        weight = linear.weight
        h = layer.h if layer.h.shape[0] == linear.n else layer.h.expand(linear.n, -1, -1)
        # Linear layer: dW = y^T g = a^T * (h^T g) + c^T (sum_m g), dbias = sum_m g
        compiling = th.compiler.is_compiling()  # one-row products as broadcasts (see _row_times)
        if grad.shape[-1] == 1 and compiling:  # the output layer: P = h^T g is a column
            prod = (h * grad).sum(dim=1, keepdim=True).transpose(1, 2)
        else:
            prod = th.bmm(h.transpose(1, 2), grad)  # P = h^T g, (n, d_in, d_out)
        grad_sum = grad.sum(dim=-2, keepdim=True)  # (n, 1, d_out)
        assert weight.grad is not None and linear.bias.grad is not None
        if compiling:  # the outer product c^T (sum_m g) as a broadcast, in the same pass as a^T * P
            weight.grad.copy_(prod * layer.a.transpose(1, 2) + layer.c.transpose(1, 2) * grad_sum)
        else:
            th.mul(prod, layer.a.transpose(1, 2), out=weight.grad)
            weight.grad.baddbmm_(layer.c.transpose(1, 2), grad_sum)
        linear.bias.grad.copy_(grad_sum)
        # Normalisation: with g_y = g W^T, sum_m g_y = (sum_m g) W^T and sum_m g_y h = rowsum(W * P)
        dbias = _row_times(grad_sum, weight.transpose(1, 2))  # (n, 1, d_in); compiled, in the pass of rowsum(W * P)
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


def supports_fused_actor(actor: Actor, critic: CrossQCritic) -> bool:
    """Whether :func:`actor_loss_and_grad` can update ``actor`` against ``critic``: both with normalisation layers
    and ReLU, flat observations, flat parameter buffers, no gSDE (a mirror-equivariant actor too).

    :param actor: The actor
    :param critic: The critic ensemble
    :return: True if the hand-written update applies
    """
    return (
        supports_fused_critic(critic)
        and actor.norms is not None
        and not actor.use_sde
        and type(actor.activation) is nn.ReLU
        and actor._flat
        and getattr(actor, "flat_params", None) is not None
    )


def _actor_normalise(norm: BatchRenorm, h: th.Tensor) -> tuple[th.Tensor, _Layer, th.Tensor]:
    """Training-mode (re)normalisation of a ``(B, d)`` actor activation, as ``BatchRenorm.forward`` (the centred
    copy is kept: at 128 rows it is cheap, and the backward needs it).
    """
    layer = _Layer()
    renorm_active = norm._renorm_active
    # the step counter is advanced by the caller (no Python int changes inside a torch.compile-d trace)
    y, xc, layer.a, layer.inv, layer.renorm = batch_norm_train(
        h, norm.scale, norm.bias, norm.ra_mean, norm.ra_var, norm.momentum, norm.eps, renorm_active, norm.rmax,
        norm.dmax,
    )
    layer.h = h
    return y, layer, xc


def _actor_norm_backward(norm: BatchRenorm, layer: _Layer, xc: th.Tensor, grad: th.Tensor, input_grad: bool
                         ) -> th.Tensor | None:
    """Write the normalisation's parameter gradients; return its input gradient (if ``input_grad``)."""
    dx, dscale, dbias = batch_norm_grads(grad, xc, norm.scale, layer.a, layer.inv, layer.renorm, input_grad)
    assert norm.scale.grad is not None and norm.bias.grad is not None
    norm.scale.grad.copy_(dscale.squeeze(-2))
    norm.bias.grad.copy_(dbias.squeeze(-2))
    return dx


def actor_loss_and_grad(
    actor: Actor, critic: CrossQCritic, obs: th.Tensor, ent_coef: th.Tensor, noise: th.Tensor
) -> tuple[th.Tensor, th.Tensor]:
    """CrossQ's actor loss and its gradient written into the actor's parameter gradients: the actor with batch
    statistics (its running statistics updated), the critics with their running statistics and no gradient.

    Same result as ``CrossQ._actor_loss`` followed by ``backward()``. The critics' evaluation-mode normalisation is
    folded into their linear layers (an affine map per feature); only the gradient with respect to the action is
    propagated through them. A mirror-equivariant actor (``actor.mirror``) passes the observations and their mirror
    images through its body as one batch and averages its outputs for ``o`` with the mirrored ones for ``M o``; the
    backward pass splits the heads' gradients back over both halves. The actor's normalisation step counters are not
    advanced: call ``actor.advance_norms()`` after. Call under ``torch.no_grad()``; every actor gradient is
    overwritten.

    :param actor: The actor (see :func:`supports_fused_actor`)
    :param critic: The critic ensemble
    :param obs: Observations ``(B, obs_dim)``
    :param ent_coef: The entropy coefficient alpha (0-dim or ``(1,)``)
    :param noise: Standard normal noise of ``a ~ pi(o)``, ``(B, action_dim)``
    :return: The loss ``mean(alpha log pi(a|o) - min_i Q_i(o, a))`` (0-dim) and ``log pi(a|o)``, ``(B, 1)``
    """
    norms, linears = actor.norms, actor.linears
    assert norms is not None and critic.norms is not None
    b = obs.shape[0]
    mirror = actor.mirror
    # ---- actor forward: norm, linear, ReLU per hidden layer, a last norm, the two heads
    h = obs.float()
    if mirror is not None:  # o and M o in one batch: the batch statistics are those of a mirror-symmetric batch
        obs_perm, obs_sign, action_perm, action_sign = mirror
        h = with_mirror_images(h, obs_perm, obs_sign)
    saved = []
    for i, linear in enumerate(linears):
        y, layer, xc = _actor_normalise(norms[i], h)
        h = th.addmm(linear.bias, y, linear.weight.t()).relu_()
        saved.append((y, layer, xc))
    latent, last, last_xc = _actor_normalise(norms[-1], h)
    mean_actions, raw_log_std = actor.heads(latent)
    if mirror is not None:  # the average of pi(o) and the mirror image of pi(M o)
        mean_actions, raw_log_std = average_with_mirror(mean_actions, raw_log_std, b, action_perm, action_sign)
    log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    std = log_std.exp()
    gaussian = mean_actions + noise * std
    actions = th.tanh(gaussian)
    one_minus_a2 = 1 - actions**2
    log_prob = -((gaussian - mean_actions) ** 2) / (2 * std**2) - th.log(std) - _LOG_SQRT_2PI
    log_prob = (log_prob.sum(dim=1) - th.log(one_minus_a2 + _TANH_EPS).sum(dim=1)).unsqueeze(1)

    # ---- critics forward, running statistics folded: z = h @ (a^T * W) + (c @ W + bias)
    x = th.cat([critic.features(obs), actions], dim=1).unsqueeze(0)
    folded, hidden = [], []
    n_layers = len(critic.linears)
    q = x
    for i, linear in enumerate(critic.linears):
        norm = critic.norms[i]
        a = norm.scale * th.rsqrt(norm.ra_var + norm.eps)
        w = linear.weight * a.transpose(1, 2)
        offset = linear.bias + _row_times(norm.bias - norm.ra_mean * a, linear.weight)
        inp = q if q.shape[0] == linear.n else q.expand(linear.n, -1, -1)
        q = _plus_times(offset, inp, w)
        folded.append(w)
        if i < n_layers - 1:
            q.relu_()
            hidden.append(q)
    q_min, which = q.min(dim=0)  # (B, 1)
    loss = (ent_coef * log_prob - q_min).mean()

    # ---- backward through the critics to the action (-1/B on each row's lowest critic)
    grad = th.zeros_like(q)
    grad.scatter_(0, which.unsqueeze(0), -1.0 / b)
    for i in reversed(range(1, n_layers)):
        w = folded[i]
        grad = th.bmm(grad, w.transpose(1, 2)) if w.shape[-1] > 1 else grad * w.transpose(1, 2)
        grad = th.ops.aten.threshold_backward(grad, hidden[i - 1], 0)
    n_features = x.shape[-1] - actions.shape[1]
    d_actions = th.bmm(grad, folded[0][:, n_features:].transpose(1, 2)).sum(dim=0)  # (B, A)

    # ---- backward through the squashed Gaussian: the Gaussian term of log pi does not depend on mu and log_std
    # (gaussian - mean = noise * std); log pi = ... - log std - sum log(1 - a^2 + eps)
    scale = ent_coef / b
    d_actions.addcmul_(actions, 2 * scale / (one_minus_a2 + _TANH_EPS))
    d_mean = d_actions * one_minus_a2
    d_log_std = (d_mean * noise * std - scale) * ((raw_log_std >= LOG_STD_MIN) & (raw_log_std <= LOG_STD_MAX))
    if mirror is not None:  # back over both halves (the permutation is its own inverse)
        d_mean = th.cat([0.5 * d_mean, (0.5 * d_mean * action_sign)[:, action_perm]])
        d_log_std = th.cat([0.5 * d_log_std, (0.5 * d_log_std)[:, action_perm]])
    # both heads in one product each way, as in the forward pass
    d_heads = th.cat([d_mean, d_log_std], dim=1)
    head_grads = d_heads.t() @ latent
    n_actions = d_mean.shape[1]
    for head, rows in ((actor.mu, slice(0, n_actions)), (actor.log_std, slice(n_actions, None))):
        assert head.weight.grad is not None and head.bias.grad is not None
        head.weight.grad.copy_(head_grads[rows])
        th.sum(d_heads[:, rows], dim=0, out=head.bias.grad)
    d_latent = d_heads @ th.cat([actor.mu.weight, actor.log_std.weight])

    # ---- backward through the actor's body
    grad = _actor_norm_backward(norms[-1], last, last_xc, d_latent, True)
    for i in reversed(range(len(linears))):
        y, layer, xc = saved[i]
        linear = linears[i]
        h_out = saved[i + 1][1].h if i + 1 < len(linears) else last.h
        grad = th.ops.aten.threshold_backward(grad, h_out, 0)
        assert linear.weight.grad is not None and linear.bias.grad is not None
        th.mm(grad.t(), y, out=linear.weight.grad)
        th.sum(grad, dim=0, out=linear.bias.grad)
        grad = _actor_norm_backward(norms[i], layer, xc, grad @ linear.weight, i > 0)
    return loss, log_prob
