"""Refusing non-finite updates: a NaN or an infinity never reaches CrossQ's weights.

One non-finite value in a batch (a sensor fault that slipped through, an overflow) makes the loss and the gradients
non-finite, and a single optimiser step with them leaves every weight NaN for good: the policy then acts NaN, and
every checkpoint after holds the poison. So each optimiser step of an update is taken only when its loss and its
gradients are finite (one sum over the network's flat gradient buffer: about 15 us for a 256 x 256 critic pair).

The normalisation layers' running statistics change in the training-mode forward pass, before any gradient exists.
A pass whose batch statistics are not finite has a non-finite loss, so a refused step puts its network's running
statistics back to the last snapshot known to be finite; the snapshots are taken, and checked, every
:data:`SNAPSHOT_EVERY` updates (a running statistic moves by about 1 % per update, so the snapshot is a few percent
behind at most), which keeps the per-update cost to the gradient check. A refused step changes no weight, no
optimiser moment and no running statistic (the update counters still advance); CrossQ counts it
(``CrossQ.skipped_updates``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import torch as th
from torch import nn

from sb3_crossq_loco.crossq.engine import optimizer_step

__all__ = ["SNAPSHOT_EVERY", "FiniteUpdates", "UpdateGuard", "non_finite_tensors"]

#: Updates between two checked snapshots of the running statistics.
SNAPSHOT_EVERY = 64


def _gradients(net: nn.Module) -> list[th.Tensor]:
    flat = getattr(net, "flat_grad", None)  # CrossQPolicy.flatten_parameters(): one buffer for the whole network
    if flat is not None:
        return [flat]
    return [p.grad for p in net.parameters() if p.grad is not None]


def _all_finite(tensors: Iterable[th.Tensor]) -> bool:
    """Whether every value of ``tensors`` is finite: their sum is (a sum is finite only if every term is; a finite sum
    too large for float32 counts as not finite, which is no gradient to step with either).
    """
    total = None
    for tensor in tensors:
        part = tensor.detach().sum(dtype=th.float32)
        total = part if total is None else total + part
    return total is None or math.isfinite(total.item())


class UpdateGuard:
    """What keeps CrossQ's updates from writing a non-finite value into the weights or the running statistics.

    :param norm_modules: each network's modules whose floating-point buffers a training-mode pass changes (the
        actor's and the critic's normalisation layers), by the network's name; read again at every snapshot, so that
        a model moved to another device stays guarded
    """

    def __init__(self, norm_modules: Mapping[str, Iterable[nn.Module]]) -> None:
        self._modules = {name: list(modules) for name, modules in norm_modules.items()}
        self._saved: dict[str, list[th.Tensor]] = {}
        self._updates = 0
        self.snapshot()

    def _buffers(self, name: str) -> list[th.Tensor]:
        return [b for module in self._modules[name] for b in module.buffers(recurse=False) if b.is_floating_point()]

    def snapshot(self) -> None:
        """Remember each network's running statistics if they are finite (else put back the last finite ones)."""
        for name in self._modules:
            buffers = self._buffers(name)
            saved = self._saved.get(name)
            if saved is not None and not _all_finite(buffers):
                self.restore(name)
            elif saved is None or [s.shape for s in saved] != [b.shape for b in buffers] or any(
                    s.device != b.device for s, b in zip(saved, buffers)):
                self._saved[name] = [b.detach().clone() for b in buffers]
            elif buffers:
                th._foreach_copy_(saved, buffers)

    def restore(self, name: str) -> None:
        """Put a network's running statistics back to the last finite snapshot.

        :param name: the network (``"actor"`` or ``"critic"``)
        """
        buffers, saved = self._buffers(name), self._saved.get(name)
        if buffers and saved is not None and [s.shape for s in saved] == [b.shape for b in buffers]:
            with th.no_grad():
                th._foreach_copy_(buffers, saved)

    def update_done(self) -> None:
        """Count one update; every :data:`SNAPSHOT_EVERY` of them, take a checked snapshot."""
        self._updates += 1
        if self._updates % SNAPSHOT_EVERY == 0:
            self.snapshot()

    def accept(self, name: str, losses: Iterable[th.Tensor | None], net: nn.Module) -> bool:
        """Whether an optimiser step may be taken: its losses and the network's gradients are all finite. A refused
        step puts the network's running statistics back (:meth:`restore`).

        :param name: the network's name, as given to the constructor
        :param losses: the step's losses (None is skipped)
        :param net: the network the step updates (its ``.grad`` or flat gradient buffer)
        :return: True to step; False: the caller must not step
        """
        if _all_finite([*(loss for loss in losses if loss is not None), *_gradients(net)]):
            return True
        self.restore(name)
        return False


def non_finite_tensors(tensors: Mapping[str, object]) -> list[str]:
    """The names of the tensors that hold a non-finite value, in a (nested) mapping of names to tensors: a model's
    ``state_dict()``, or what ``load_from_zip_file`` returns as its parameters.

    :param tensors: names to tensors, or to mappings of them (other values are ignored)
    :return: the dotted names of the non-finite floating-point tensors
    """
    found = []
    for name, value in tensors.items():
        if isinstance(value, Mapping):
            found.extend(f"{name}.{inner}" for inner in non_finite_tensors(value))
        elif isinstance(value, th.Tensor) and value.is_floating_point() and not bool(th.isfinite(value).all()):
            found.append(name)
    return found


class FiniteUpdates:
    """What an SB3 model with an :class:`UpdateGuard` (``self._guard``) gets: each optimiser step taken only when it
    is finite, the refused ones counted (``_skipped_updates``, saved with the model), a check of the model's tensors
    before it is saved over a good one, and the guard's snapshot renewed when parameters are loaded. A mixin, before
    the SB3 base class.
    """

    _guard: UpdateGuard
    _skipped_updates: int
    policy: nn.Module
    log_ent_coef: th.Tensor | None

    @property
    def skipped_updates(self) -> int:
        """Optimiser steps refused so far because their loss or gradient was not finite (each of the critic's and
        the actor's steps counts; the weights kept their last finite values). Logged as ``train/skipped_updates``.
        """
        return self._skipped_updates

    def _step_if_finite(self, name: str, optimizer: th.optim.Optimizer, losses: tuple[Any, ...],
                        net: nn.Module) -> bool:
        """Take an optimiser step only if its losses and ``net``'s gradients are finite; else count it refused (and
        the guard puts the network's running statistics back).

        :return: whether the step was taken
        """
        if not self._guard.accept(name, losses, net):
            self._skipped_updates += 1
            return False
        optimizer_step(optimizer)
        return True

    def non_finite_parameters(self) -> list[str]:
        """The model's tensors that hold a NaN or an infinity: the policy's parameters and running statistics, and
        the entropy coefficient. A model with any must not be saved over a good one (an on-robot session refuses to
        checkpoint it).

        :return: their names (empty for a sound model)
        """
        found = non_finite_tensors(self.policy.state_dict())
        log_ent_coef = getattr(self, "log_ent_coef", None)
        if log_ent_coef is not None and not bool(th.isfinite(log_ent_coef).all()):
            found.append("log_ent_coef")
        return found

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: th.device | str = "auto"
                       ) -> None:
        """SB3's ``set_parameters`` (what ``load`` and fine-tuning call), then the update guard's snapshot of the
        running statistics is taken anew: a refused update must put back the loaded ones, not the initial ones.

        :param load_path_or_dict: a saved model's path, or the parameters (``get_parameters()``)
        :param exact_match: every parameter of the model must be given
        :param device: where to load them
        """
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)  # type: ignore[misc]
        guard = self.__dict__.get("_guard")
        if guard is not None:
            guard.snapshot()
