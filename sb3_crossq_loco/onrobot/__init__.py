"""On-robot training sessions: CrossQ learning beside the robot's 40 Hz loop, crash-safe checkpoints, resume; and
running a trained policy with live velocity commands.

::

    from sb3_crossq_loco.onrobot import OnRobotSession

    OnRobotSession("HoneyBadger-Real-TrackX-CPG-v0").run()             # or: python -m sb3_crossq_loco.onrobot train
    OnRobotSession.resume("logs/onrobot/HoneyBadger-Real-TrackX-CPG-v0_1").run()

Names are imported on first use: ``python -m sb3_crossq_loco.onrobot play --model policy.onnx`` imports no torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "COUNTERS": "sb3_crossq_loco.onrobot.session",
    "OnRobotSession": "sb3_crossq_loco.onrobot.session",
    "make_session_env": "sb3_crossq_loco.onrobot.session",
    "ActingActor": "sb3_crossq_loco.onrobot.learner",
    "Learner": "sb3_crossq_loco.onrobot.learner",
    "ThreadSafeReplayBuffer": "sb3_crossq_loco.onrobot.learner",
    "Checkpoint": "sb3_crossq_loco.onrobot.checkpoint",
    "CheckpointError": "sb3_crossq_loco.onrobot.checkpoint",
    "CheckpointManager": "sb3_crossq_loco.onrobot.checkpoint",
    "RealtimePacer": "sb3_crossq_loco.onrobot.pacing",
    "PolicyPlayer": "sb3_crossq_loco.onrobot.play",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import a name on first use (PEP 562).

    :param name: the attribute asked for
    :return: the class, function or constant
    :raises AttributeError: for a name the package does not export
    """
    if name not in _EXPORTS:
        raise AttributeError(f"module 'sb3_crossq_loco.onrobot' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
