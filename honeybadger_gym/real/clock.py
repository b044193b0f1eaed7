"""The real env's fixed-rate clock: absolute deadlines on the monotonic clock, overruns counted.

Each tick's deadline is ``start + k * period``, so sleeping late never accumulates into drift: the
mean period over any run is the nominal one, however the individual ticks jitter. A tick that is
already past its deadline when :meth:`Ticker.wait` is called is an overrun: it is counted and
reported, the loop goes on at once, and if it fell behind by a whole period or more, the grid is
re-anchored at the present (the missed ticks are skipped, not made up in a burst).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class Ticker:
    """A fixed-rate clock.

    :param period: the tick period (s).
    :param clock: the time source (s); ``time.monotonic`` unless testing.
    :param sleep: how to wait (s); ``time.sleep`` unless testing.
    """

    def __init__(self, period: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not period > 0:
            raise ValueError(f"the tick period must be positive, got {period}")
        self.period = float(period)
        self._clock, self._sleep = clock, sleep
        self.start()

    def start(self) -> None:
        """Restart the grid at the present: the next tick is one period from now."""
        self._start = self._last_tick = self._clock()
        self._k = 0
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0

    def wait(self) -> dict[str, float | bool | int]:
        """Wait for the next tick.

        :return: the tick's timing: ``period`` (s since the previous tick), ``busy`` (s of work
            between the previous tick and this call), ``late`` (s past the deadline, 0 if on time),
            ``overrun`` (bool), ``overruns`` and ``skipped`` (totals since :meth:`start`), ``ticks``.
        """
        self._k += 1
        deadline = self._start + self._k * self.period
        now = self._clock()
        busy = now - self._last_tick
        late = now - deadline
        overrun = late > 0.0
        if overrun:
            self.overruns += 1
            if late >= self.period:  # a whole period or more behind: skip the missed ticks
                missed = int(math.floor(late / self.period))
                self.skipped += missed
                self._k += missed
        else:
            self._sleep(-late)
        tick = self._clock()
        period, self._last_tick = tick - self._last_tick, tick
        self.ticks += 1
        return {"period": period, "busy": busy, "late": max(late, 0.0), "overrun": overrun,
                "overruns": self.overruns, "skipped": self.skipped, "ticks": self.ticks}
