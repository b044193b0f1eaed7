"""Wall-clock pacing of a simulated env: a rehearsal of an on-robot session at the robot's 40 Hz."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from honeybadger_gym import constants as C

__all__ = ["RealtimePacer"]


class RealtimePacer(gym.Wrapper):
    """Make a simulated env keep the real robot's clock: :meth:`step` returns at the next tick of a
    ``frequency`` Hz monotonic clock, as the real-robot env's ``step()`` does, and reports the same
    ``info["timing"]`` (so a session runner cannot tell a rehearsal from the robot by its timing).

    A tick is an *overrun* when the work since the previous tick (the runner's acting and bookkeeping,
    then the simulation itself) ended after the tick's deadline, the clock is then re-anchored at the
    late moment (the late tick is not made up by a short one). A wait that wakes up late is not an overrun
    by itself (it is in ``period``), but it eats into the next tick's budget. :meth:`reset` takes ``reset_seconds`` of
    wall-clock, as the real env's reset takes at least the robot's stand-up (``STAND_UP_DURATION``, 1.5 s; the
    operator or the twin putting it back comes on top), and starts the clock anew: no tick is owed across it.
    A session's learner keeps learning meanwhile, as it does on the robot.

    ``info["timing"]``: ``period`` (s, from the previous step's return to this one's), ``busy`` (s spent
    in the wrapped env's ``step``), ``overrun`` (bool, this tick was late) and ``overruns`` (the total).

    :param env: the env to pace (any Gymnasium env; the HoneyBadger sim envs are the intended one)
    :param frequency: the tick rate (Hz); the robot's policy rate by default
    :param reset_seconds: how long a reset takes (s); the robot's stand-up by default, 0 for an instant reset
    :param clock: monotonic clock (s)
    :param sleep: sleep function (s)
    """

    def __init__(
        self,
        env: gym.Env,
        frequency: float = C.CONTROL_FREQUENCY,
        reset_seconds: float = C.STAND_UP_DURATION,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        super().__init__(env)
        if frequency <= 0:
            raise ValueError(f"frequency must be positive, got {frequency}")
        if reset_seconds < 0:
            raise ValueError(f"reset_seconds must be >= 0, got {reset_seconds}")
        self.period = 1.0 / frequency
        self.reset_seconds = float(reset_seconds)
        self._clock = clock
        self._sleep = sleep
        self._deadline = 0.0
        self._last_return = 0.0
        self.overruns = 0
        self.ticks = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the wrapped env, take ``reset_seconds`` (the stand-up), start the clock: the first step is due one
        period from now.

        :param kwargs: passed to the wrapped env's ``reset``
        :return: observation and info of the wrapped env
        """
        start = self._clock()
        obs, info = self.env.reset(**kwargs)
        remaining = self.reset_seconds - (self._clock() - start)
        if remaining > 0:
            self._sleep(remaining)
        now = self._clock()
        self._deadline = now + self.period
        self._last_return = now
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the wrapped env, then wait for the next tick.

        :param action: the action
        :return: the wrapped env's step, with ``info["timing"]`` added
        """
        start = self._clock()
        obs, reward, terminated, truncated, info = self.env.step(action)
        now = self._clock()
        busy = now - start
        overrun = now > self._deadline
        if overrun:
            self.overruns += 1
            self._deadline = now + self.period
            returned = self._clock()
        else:
            self._sleep(self._deadline - now)
            returned = self._clock()
            self._deadline += self.period
        self.ticks += 1
        info["timing"] = {"period": returned - self._last_return, "busy": busy, "overrun": overrun,
                          "overruns": self.overruns}
        self._last_return = returned
        return obs, reward, terminated, truncated, info
