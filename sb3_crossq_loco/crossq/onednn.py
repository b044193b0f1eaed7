"""oneDNN's float32 matrix products for CrossQ's updates, where torch's default (MKL) is slow.

torch multiplies float32 matrices on an x86 CPU with MKL, which takes a generic code path on AMD processors: there,
oneDNN's own kernels multiply the update's matrices (``(2, 256, 256)`` batches) about twice as fast, in float32. torch
routes its matrix products through oneDNN only when ``torch.backends.mkldnn.matmul.fp32_precision`` is ``"bf16"``,
which *allows* oneDNN to round the inputs to bfloat16. Whether it does depends on the CPU (on those with AMX it does);
so CrossQ takes this route only where a check finds the products float32-exact (:func:`onednn_is_float32`), and only
inside its own updates (:func:`onednn_matmuls`), putting the setting back after.

``CrossQ(use_onednn=...)``: ``"auto"`` takes it on AMD CPUs that pass the check, for networks wide enough that it pays
(:data:`AUTO_MIN_PRODUCT`), ``True`` on any CPU that passes it, ``False`` never.
"""

import contextlib
import functools
import platform
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

import torch as th

__all__ = ["cpu_fields", "cpu_vendor", "largest_product", "onednn_is_float32", "onednn_matmuls", "relative_error",
           "resolve_use_onednn"]

#: ``"auto"`` takes the route for updates whose largest product has at least this many multiply-adds: oneDNN
#: spends about 15 us more than MKL on each call, which pays from about a (2, 128, 128, 128) batched product on
#: (41 against 97 us on 2 threads of an AMD EPYC; (2, 64, 64, 64): 28 against 16 us)
AUTO_MIN_PRODUCT = 2**21

#: the largest error of a checked product relative to its float64 value that counts as float32 (bfloat16 inputs
#: give about 1e-2 at these sizes, float32 about 1e-6)
FLOAT32_TOLERANCE = 1e-4


def cpu_fields(cpuinfo: str | Path = "/proc/cpuinfo") -> dict[str, str]:
    """The first processor's fields in Linux's ``/proc/cpuinfo`` (``vendor_id``, ``model name``, ``cpu family``...).

    :param cpuinfo: the file to read
    :return: field name to value; empty if the file is missing or unreadable (not Linux)
    """
    fields: dict[str, str] = {}
    with contextlib.suppress(OSError), open(cpuinfo, encoding="utf-8", errors="replace") as f:
        for line in f:
            key, sep, value = line.partition(":")
            if not sep:
                if fields:
                    break  # the first processor's block is enough
                continue
            fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_vendor() -> str:
    """:return: the CPU's vendor id (``"AuthenticAMD"``, ``"GenuineIntel"``; ``""``: unknown)"""
    return cpu_fields().get("vendor_id", "")


@functools.cache
def onednn_is_float32() -> bool:
    """Whether torch's oneDNN route multiplies float32 matrices in float32 on this CPU: products of the shapes of
    CrossQ's updates (batched and not, with and without an added term), each within :data:`FLOAT32_TOLERANCE` of its
    float64 value relative to its largest entry. Checked once per process.

    :return: whether CrossQ may take the route
    """
    if platform.machine().lower() not in ("x86_64", "amd64") or not th.backends.mkldnn.is_available():
        return False
    if not hasattr(getattr(th.backends.mkldnn, "matmul", None), "fp32_precision"):
        return False
    generator = th.Generator().manual_seed(0)

    def randn(*shape: int) -> th.Tensor:
        return th.randn(*shape, generator=generator)

    a, b, c = randn(2, 256, 256), randn(2, 256, 256), randn(2, 1, 256)
    x, w, bias = randn(128, 53), randn(256, 53), randn(256)
    with onednn_matmuls(True):
        products = [
            (th.bmm(a, b), a.double() @ b.double()),
            (th.baddbmm(c, a, b.transpose(1, 2)), c.double() + a.double() @ b.double().transpose(1, 2)),
            (th.addmm(bias, x, w.t()), bias.double() + x.double() @ w.double().t()),
            (th.mm(a[0].t(), b[1]), a[0].double().t() @ b[1].double()),
        ]
    return all(relative_error(got, want) < FLOAT32_TOLERANCE for got, want in products)


def relative_error(got: th.Tensor, want: th.Tensor) -> float:
    """:return: the largest error of ``got`` relative to the largest entry of ``want`` (its exact value)."""
    return float((got.double() - want.double()).abs().max() / want.double().abs().max())


def largest_product(linears: Iterable[th.nn.Module], rows: int) -> int:
    """Multiply-adds of the largest matrix product of one network over ``rows`` rows.

    :param linears: the network's linear layers (their last two weight dimensions are the product's)
    :param rows: the rows of the pass (the critic's: ``2 * batch_size``, the current and the next pairs)
    :return: the largest product's multiply-adds (0 without layers)
    """
    return max((rows * linear.weight.shape[-2] * linear.weight.shape[-1] for linear in linears), default=0)


def resolve_use_onednn(setting: bool | str, device: th.device, largest_product: int) -> bool:
    """What ``CrossQ(use_onednn=setting)`` means on this machine.

    :param setting: ``"auto"`` (AMD CPUs that pass the check, for updates whose largest product has at least
        :data:`AUTO_MIN_PRODUCT` multiply-adds), ``True`` (any CPU that passes it) or ``False``
    :param device: the model's device (only a CPU model takes the route)
    :param largest_product: multiply-adds of the update's largest matrix product (one critic's widest layer over
        the joint batch)
    :return: whether the updates take the oneDNN route
    """
    if setting not in (True, False, "auto"):
        raise ValueError(f"use_onednn must be True, False or 'auto', got {setting!r}")
    if setting is False or th.device(device).type != "cpu":
        return False
    if setting == "auto" and (cpu_vendor() != "AuthenticAMD" or largest_product < AUTO_MIN_PRODUCT):
        return False
    return onednn_is_float32()


_lock = threading.Lock()
_inside = 0  # blocks of onednn_matmuls(True) open now, over all threads
_before = "none"  # the setting before the first of them


@contextlib.contextmanager
def onednn_matmuls(enabled: bool) -> Iterator[None]:
    """Route torch's float32 matrix products through oneDNN within the block (if ``enabled``), then put the
    setting back. Blocks may nest and overlap across threads (an on-robot learner beside a model trained in the
    main thread): the first to open sets the route, the last to close puts back what was there before.

    :param enabled: take the route (:func:`resolve_use_onednn`'s answer)
    """
    global _inside, _before
    if not enabled:
        yield
        return
    matmul = th.backends.mkldnn.matmul
    with _lock:
        if _inside == 0:
            _before = matmul.fp32_precision
            matmul.fp32_precision = "bf16"
        _inside += 1
    try:
        yield
    finally:
        with _lock:
            _inside -= 1
            if _inside == 0:
                matmul.fp32_precision = _before
