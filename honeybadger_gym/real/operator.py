"""Who puts the robot back on its feet between episodes.

After a fall or a safety trigger the real env sends the robot to damping and hands over to an
operator: a callable ``operator(env, reason)`` that returns once the robot is upright on the
ground, ready to stand up. ``reason`` says why: ``"start"`` (the first episode), ``"fall:<cause>"``
or ``"safety:<cause>"``.

- ``"console"``: a person. The prompt says why, and the env waits for Enter.
- ``"auto"``: the digital twin. A reset request goes out on the reset topic and the env waits for
  the twin's readings to come back settled.
- any callable, for a custom procedure.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from honeybadger_gym.real.env import HoneyBadgerRealEnv

Operator = Callable[["HoneyBadgerRealEnv", str], None]


def console_operator(env: HoneyBadgerRealEnv, reason: str, stream: Any = None,
                     read: Callable[[str], str] = input) -> None:
    """Ask the person by the robot to set it down upright, then wait for Enter.

    :param env: the real env (its motors are in damping while the person works).
    :param reason: why the episode ended.
    :param stream: where the message goes (default ``sys.stdout``).
    :param read: reads the answer (default ``input``).
    """
    stream = stream or sys.stdout
    why = {"start": "Starting a session."}.get(reason, f"The episode ended: {reason}.")
    print(f"\n[honeybadger] {why} The motors are in damping mode.\n"
          "[honeybadger] Set the robot down upright on its feet (legs folded is fine), step back, "
          "and press Enter to stand it up.", file=stream, flush=True)
    read("")


def auto_operator(env: HoneyBadgerRealEnv, reason: str, pose: str = "crouch", settle: float = 0.3,
                  timeout: float = 5.0) -> None:
    """Ask the digital twin to put the robot back (a reset request), and wait until it has.

    :param env: the real env.
    :param reason: why the episode ended (not used: the twin resets whatever happened).
    :param pose: the pose the twin resets to: ``"crouch"`` or ``"stand"``.
    :param settle: wait this long after fresh readings arrive (s).
    :param timeout: give up after this long without fresh readings (s).
    :raises RuntimeError: if no fresh state arrives after the request.
    """
    transport = env.transport
    before = transport.joints.count
    asked = time.monotonic()
    transport.request_reset(pose)
    deadline = asked + timeout
    while transport.joints.count <= before + 2:
        transport.check()
        if time.monotonic() > deadline:
            raise RuntimeError(f"no joint_states within {timeout} s of the reset request: is the twin running?")
        time.sleep(0.01)
    time.sleep(settle)


OPERATORS: dict[str, Operator] = {"console": console_operator, "auto": auto_operator}


def make_operator(operator: str | Operator) -> Operator:
    """:param operator: ``"console"``, ``"auto"`` or a callable ``operator(env, reason)``. :return: the callable."""
    if callable(operator):
        return operator
    if operator not in OPERATORS:
        raise ValueError(f"unknown operator {operator!r}; choose one of {sorted(OPERATORS)} or pass a callable")
    return OPERATORS[operator]
