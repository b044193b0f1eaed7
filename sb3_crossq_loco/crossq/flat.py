"""Flat parameter storage: a network's parameters (and gradients) as views of ONE contiguous buffer, so that its
optimiser steps a single tensor (one kernel per step, one ``zero_()`` per ``zero_grad``).

The module's parameters stay ordinary ``nn.Parameter`` views, so ``state_dict`` / ``load_state_dict`` (which copies
in place) keep working; the flat buffer is a plain attribute (``flat_params``, ``flat_grad``), never registered, so
it appears in neither ``parameters()`` nor ``state_dict()``. Only for element-wise optimisers (Adam, AdamW).
"""

from collections.abc import Callable

import torch as th
from torch import nn

__all__ = ["bind_flat_grads", "flatten", "is_flat", "unflatten"]


def is_flat(net: nn.Module) -> bool:
    """:param net: a network. :return: whether :func:`flatten` made its parameters views of one buffer."""
    return getattr(net, "flat_params", None) is not None


def flatten(net: nn.Module, params: list[nn.Parameter],
            make_optimizer: Callable[[list[nn.Parameter], float], th.optim.Optimizer]) -> None:
    """Make ``params`` views of one new buffer and give ``net`` an optimiser of that buffer (``net.optimizer``'s
    learning rate kept). A no-op if ``net`` is flat already.

    :param net: the actor or the critic (with its ``optimizer``)
    :param params: the parameters its optimiser steps
    :param make_optimizer: builds the optimiser of a parameter list at a learning rate
    """
    if is_flat(net):
        return
    flat = nn.Parameter(th.cat([p.detach().reshape(-1) for p in params]))
    flat.grad = th.zeros_like(flat)
    offset, views = 0, []
    for param in params:
        n = param.numel()
        param.data = flat.data[offset : offset + n].view_as(param)
        # the gradient shares the buffer's memory as the parameter does (``.data``), not as a view of it: a view's
        # ``_base`` makes torch.compile guard every gradient against it (in Python) at each call of an update
        grad = th.empty(0, dtype=flat.dtype, device=flat.device)
        grad.data = flat.grad[offset : offset + n].view_as(param)
        param.grad = grad
        views.append((param, param.grad))
        offset += n
    object.__setattr__(net, "flat_params", flat)
    object.__setattr__(net, "flat_grad", flat.grad)
    object.__setattr__(net, "_grad_views", views)
    net.optimizer = make_optimizer([flat], net.optimizer.param_groups[0]["lr"])


def unflatten(net: nn.Module) -> dict:
    """Cut ``net``'s parameters loose from its flat buffer (each keeps its values, as a view still) before a
    conversion (``.to()``, ``.double()``) that would otherwise convert them one by one.

    :param net: a flat network
    :return: its optimiser's state, to load into the optimiser :func:`flatten` makes after the conversion
    """
    state = net.optimizer.state_dict()
    object.__setattr__(net, "flat_params", None)
    object.__setattr__(net, "flat_grad", None)
    object.__setattr__(net, "_grad_views", [])
    return state


def bind_flat_grads(net: nn.Module) -> None:
    """Point every parameter's ``.grad`` of a flattened ``net`` back at its view of the flat gradient buffer
    (``Module.zero_grad()`` sets them to None; autograd would then write fresh tensors the optimizer never sees,
    and the hand-written updates would have nowhere to write). A few identity checks; a no-op for a network that is
    not flattened.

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
