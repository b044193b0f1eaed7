"""Wall-clock pacing of a simulated env: a rehearsal of an on-robot session at the robot's 40 Hz."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from honeybadger_gym import constants as C
from honeybadger_gym.real.clock import Ticker

__all__ = ["RealtimePacer"]


class RealtimePacer(gym.Wrapper):
    """Make a simulated env keep the real robot's clock: :meth:`step` returns at the next tick of a
    ``frequency`` Hz monotonic clock, the real env's own :class:`~honeybadger_gym.real.clock.Ticker` (absolute
    deadlines, a tick called past its deadline is an overrun, a whole period behind re-anchors the grid), and
    reports the same ``info["timing"]`` (``period``, ``busy``, ``late``, ``overrun``, ``overruns``, ``skipped``,
    ``ticks``, ``env_time``), so a session cannot tell a rehearsal from the robot by its timing.

    :meth:`reset` takes ``reset_seconds`` of wall-clock, as the real env's reset takes at least the robot's
    stand-up (``STAND_UP_DURATION``, 1.5 s; the operator or the twin putting it back comes on top), and starts the
    clock anew: no tick is owed across it. A session's learner keeps learning meanwhile, as it does on the robot.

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
        self.reset_seconds = float(reset_seconds)
        self._clock = clock
        self._sleep = sleep
        self.ticker = Ticker(1.0 / frequency, clock=clock, sleep=sleep)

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
        self.ticker.start()
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the wrapped env, then wait for the next tick.

        :param action: the action
        :return: the wrapped env's step, with ``info["timing"]`` added
        """
        start = self._clock()
        obs, reward, terminated, truncated, info = self.env.step(action)
        env_time = self._clock() - start
        timing = self.ticker.wait()
        timing["env_time"] = env_time
        info["timing"] = timing
        return obs, reward, terminated, truncated, info
