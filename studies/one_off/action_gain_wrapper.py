r"""The one-off of 2026-12-18, afternoon: ``paper_sim.py`` with every JTP env's action sent as clip(g a, -1, 1).

It ran on commit d1ca331, before the envs had the ``action_gain`` keyword; on later commits
``paper_sim.py --env-kwargs '{"action_gain": g}'`` does the same step for step (seed 6 at g = 1.1 gave the same
figures to the last digit). Usage::

    JTP_GAIN=1.2 PYTHONPATH=. python studies/one_off/action_gain_wrapper.py \
        --envs HoneyBadger-MaxX-JTP-v0 --seeds 6 --out /tmp/gain
"""

import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

REPO = Path(__file__).resolve().parents[3]
GAIN = float(os.environ["JTP_GAIN"])
_make = gym.make


class ClipGain(gym.ActionWrapper):
    """Sends clip(GAIN * a, -1, 1) to the env."""

    def action(self, action: np.ndarray) -> np.ndarray:
        """:param action: the policy's action. :return: the one sent."""
        return np.clip(GAIN * np.asarray(action, dtype=float), -1.0, 1.0)


def make(env_id: str, *args: object, **kwargs: object) -> gym.Env:
    """``gym.make``, with the JTP envs wrapped."""
    env = _make(env_id, *args, **kwargs)
    return ClipGain(env) if "JTP" in str(env_id) else env


gym.make = make
sys.path.insert(0, str(REPO / "benchmarks"))
import paper_sim  # noqa: E402

paper_sim.main()
