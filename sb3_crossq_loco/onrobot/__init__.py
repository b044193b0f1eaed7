"""On-robot training sessions: CrossQ learning beside the robot's 40 Hz loop, crash-safe checkpoints, resume.

::

    from sb3_crossq_loco.onrobot import OnRobotSession

    OnRobotSession("HoneyBadger-Real-TrackX-CPG-v0").run()             # or: python -m sb3_crossq_loco.onrobot train
    OnRobotSession.resume("logs/onrobot/HoneyBadger-Real-TrackX-CPG-v0_1").run()
"""

from sb3_crossq_loco.onrobot.checkpoint import Checkpoint, CheckpointError, CheckpointManager
from sb3_crossq_loco.onrobot.learner import ActingActor, Learner, ThreadSafeReplayBuffer
from sb3_crossq_loco.onrobot.pacing import RealtimePacer
from sb3_crossq_loco.onrobot.session import COUNTERS, OnRobotSession, make_session_env

__all__ = [
    "COUNTERS",
    "ActingActor",
    "Checkpoint",
    "CheckpointError",
    "CheckpointManager",
    "Learner",
    "OnRobotSession",
    "RealtimePacer",
    "ThreadSafeReplayBuffer",
    "make_session_env",
]
