"""Checks of the keywords both envs take, before anything is built or sent.

A keyword that reaches the robot (a gain, a timeout) or the reward (a coefficient) must be a finite number in its
documented range; a wrong one is a :class:`ValueError` that names the keyword, its range and the value given, at
construction, never a ``TypeError`` deep inside the first step (after the robot stood up) or a NaN sent to a drive.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Real

import numpy as np

__all__ = ["check_number", "check_vector"]


def check_number(name: str, value: object, low: float = -math.inf, high: float = math.inf, *,
                 low_open: bool = False, high_open: bool = False, unit: str = "") -> float:
    """A keyword's value as a float, checked to be a finite number in its range.

    :param name: the keyword, for the message.
    :param value: what was given.
    :param low: the smallest value allowed.
    :param high: the largest value allowed.
    :param low_open: ``low`` itself is not allowed.
    :param high_open: ``high`` itself is not allowed.
    :param unit: the unit, for the message.
    :return: ``float(value)``.
    :raises ValueError: naming the keyword, for a value that is not a real number (a string, None, a bool), not
        finite, or out of range.
    """
    text = _interval(low, high, low_open, high_open) + (f" {unit}" if unit else "")
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number in {text}, got {value!r} ({type(value).__name__})")
    number = float(value)
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if not math.isfinite(number) or below or above:
        raise ValueError(f"{name} must be a finite number in {text}, got {value!r}")
    return number


def check_vector(name: str, value: object, size: int, low: float = -math.inf, high: float = math.inf, *,
                 low_open: bool = False, unit: str = "") -> tuple[float, ...]:
    """A keyword's sequence of numbers, each checked as :func:`check_number` does.

    :param name: the keyword, for the message.
    :param value: what was given (a sequence, or a 1-D numpy array).
    :param size: how many numbers it must hold.
    :param low: the smallest value allowed for each.
    :param high: the largest value allowed for each.
    :param low_open: ``low`` itself is not allowed.
    :param unit: the unit, for the message.
    :return: the numbers as a tuple of floats.
    :raises ValueError: naming the keyword, for anything but ``size`` numbers in range.
    """
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != size:
        shown = f"{value!r} ({type(value).__name__})" if not isinstance(value, Sequence) else repr(value)
        raise ValueError(f"{name} must be {size} numbers, got {shown}")
    return tuple(check_number(f"{name}[{i}]", v, low, high, low_open=low_open, unit=unit) for i, v in enumerate(value))


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    left = "(" if low_open or low == -math.inf else "["
    right = ")" if high_open or high == math.inf else "]"
    return f"{left}{low:g}, {high:g}{right}"
