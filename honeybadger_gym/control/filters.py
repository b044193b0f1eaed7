"""Action filters: the One-Euro filter (the paper's default), a first-order low-pass, and none.

All filters work on a vector (one channel per action dimension) at a fixed sample rate and keep their
state between calls. After :meth:`reset` they start, by default, from the first sample they see (it passes
unchanged, no transient from zero); with ``start="zero"`` they start from the zero action instead, so the
first samples of an episode are smoothed from it (:data:`FILTER_STARTS`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from honeybadger_gym import constants as C


def smoothing_factor(cutoff_hz: np.ndarray | float, dt: float) -> np.ndarray | float:
    """The exponential-smoothing factor of a first-order low-pass at ``cutoff_hz`` sampled every ``dt``.

    :param cutoff_hz: cut-off frequency f_c (Hz).
    :param dt: sample period (s).
    :return: alpha = 1 / (1 + tau / dt) with tau = 1 / (2 pi f_c).
    """
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt)


#: Where a filter starts after :meth:`reset`: ``"first"``, the first sample passes unchanged (the default), or
#: ``"zero"``, the filter's state starts at the zero action (at rest, the derivative zero too). The zero action is
#: what the robot stands in when an episode starts (JTP: the nominal pose; CPG: the bare trot), and the previous
#: action the observation reports then.
FILTER_STARTS: tuple[str, ...] = ("first", "zero")


def _check_start(start: str) -> str:
    """:param start: a filter's ``start``. :return: it, if it is one of :data:`FILTER_STARTS`; else a ValueError."""
    if start not in FILTER_STARTS:
        raise ValueError(f"unknown filter start {start!r}; choose one of {list(FILTER_STARTS)}")
    return start


class NoFilter:
    """The identity: actions pass unchanged.

    :param start: accepted, and checked, as the other filters' (:data:`FILTER_STARTS`), so that a config's
        ``action_filter_kwargs={"start": ...}`` still holds when the filter is switched off; without a state,
        either start gives the same actions.
    """

    def __init__(self, start: str = "first") -> None:
        self.start = _check_start(start)

    def reset(self) -> None:
        """Nothing to forget."""

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """:param x: the raw sample. :return: ``x`` itself (a copy)."""
        return np.array(x, dtype=float)


class LowPassFilter:
    """First-order low-pass, y_k = y_{k-1} + alpha (x_k - y_{k-1}).

    :param dt: sample period (s), 1 / policy frequency.
    :param cutoff: cut-off frequency (Hz); the paper's table gives 0.4.
    :param start: where the filter starts after :meth:`reset`, one of :data:`FILTER_STARTS`.
    """

    def __init__(self, dt: float, cutoff: float = C.LOW_PASS_CUTOFF, start: str = "first") -> None:
        if dt <= 0 or cutoff <= 0:
            raise ValueError(f"low-pass filter needs dt > 0 and cutoff > 0, got dt={dt}, cutoff={cutoff}")
        self.dt, self.cutoff, self.start = dt, cutoff, _check_start(start)
        self.alpha = float(smoothing_factor(cutoff, dt))
        self._y: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the state: the next sample passes unchanged, or with ``start="zero"`` is smoothed from zero."""
        self._y = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """:param x: the raw sample. :return: the filtered sample."""
        x = np.asarray(x, dtype=float)
        if self._y is None:
            if self.start == "first":
                self._y = x.copy()
                return x.copy()
            self._y = np.zeros_like(x)
        self._y = self._y + self.alpha * (x - self._y)
        return self._y.copy()


class OneEuroFilter:
    """The One-Euro filter (Casiez, Roussel and Vogel, CHI 2012): a low-pass whose cut-off rises with speed.

    The derivative is estimated and low-passed at ``dcutoff``; the signal is then low-passed at
    f_c = mincutoff + beta |dx|, so slow motion is smoothed hard and fast motion lags little.

    :param dt: sample period (s), 1 / policy frequency.
    :param mincutoff: minimum cut-off frequency (Hz); the paper: 2.5.
    :param beta: speed coefficient (s); the paper: 0.1.
    :param dcutoff: cut-off of the derivative's low-pass (Hz); the paper: 100.
    :param start: where the filter starts after :meth:`reset`, one of :data:`FILTER_STARTS`. With ``"zero"`` a
        jump from rest to full scale reaches half of it at the first sample and about 0.8 at the third (the
        paper's figures at 40 Hz).
    """

    def __init__(self, dt: float, mincutoff: float = C.ONE_EURO_MINCUTOFF, beta: float = C.ONE_EURO_BETA,
                 dcutoff: float = C.ONE_EURO_DCUTOFF, start: str = "first") -> None:
        if dt <= 0 or mincutoff <= 0 or dcutoff <= 0 or beta < 0:
            raise ValueError(f"One-Euro filter needs dt, mincutoff, dcutoff > 0 and beta >= 0, got dt={dt}, "
                             f"mincutoff={mincutoff}, beta={beta}, dcutoff={dcutoff}")
        self.dt, self.mincutoff, self.beta, self.dcutoff = dt, mincutoff, beta, dcutoff
        self.start = _check_start(start)
        self._alpha_d = float(smoothing_factor(dcutoff, dt))
        k = 2.0 * math.pi * dt
        self._inv_dt, self._k_beta, self._k_mincutoff = 1.0 / dt, k * beta, k * mincutoff
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the state: the next sample passes unchanged, or with ``start="zero"`` is smoothed from rest."""
        self._x = None
        self._dx = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """:param x: the raw sample. :return: the filtered sample."""
        x = np.asarray(x, dtype=float)
        if self._x is None:
            self._dx = np.zeros_like(x)
            if self.start == "first":
                self._x = x.copy()
                return x.copy()
            self._x = np.zeros_like(x)
        # alpha(f_c) = k f_c / (k f_c + 1) with k = 2 pi dt: smoothing_factor() with fewer operations.
        step = x - self._x
        self._dx += self._alpha_d * (step * self._inv_dt - self._dx)
        kfc = self._k_beta * np.abs(self._dx)
        kfc += self._k_mincutoff
        step *= kfc / (kfc + 1.0)
        self._x += step
        return self._x.copy()


#: Names accepted by ``action_filter``.
FILTERS = {"one_euro": OneEuroFilter, "low_pass": LowPassFilter, "none": NoFilter}


def make_filter(name: str, dt: float, **kwargs: Any) -> OneEuroFilter | LowPassFilter | NoFilter:
    """Build an action filter by name.

    :param name: ``"one_euro"``, ``"low_pass"`` or ``"none"``.
    :param dt: sample period (s).
    :param kwargs: the filter's own keywords (``mincutoff``, ``beta``, ``dcutoff``; ``cutoff``; both: ``start``).
    :return: the filter.
    """
    if name not in FILTERS:
        raise ValueError(f"unknown action_filter {name!r}; choose one of {sorted(FILTERS)}")
    if name == "none":
        if set(kwargs) - {"start"}:
            raise ValueError(f"action_filter 'none' takes no keywords but start, got {sorted(kwargs)}")
        return NoFilter(**kwargs)
    return FILTERS[name](dt, **kwargs)
