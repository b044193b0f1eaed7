import itertools
import os
import random
from pathlib import Path

# Offscreen rendering for the rendering tests: MuJoCo reads MUJOCO_GL once, when it is imported.
os.environ.setdefault("MUJOCO_GL", "egl")
# Cyclone DDS must never leave the loopback interface: it reads this when the first participant of a
# process is created, and the twins the tests start inherit it.
# (The checkout's copy, so it is found without importing the package first.)
os.environ["CYCLONEDDS_URI"] = (
    Path(__file__).resolve().parent.parent / "honeybadger_gym" / "assets" / "cyclonedds-loopback.xml").as_uri()

import gymnasium as gym  # noqa: E402
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C

# A fresh DDS domain per test, from a random start per session, so parallel sessions rarely meet.
_DOMAIN_IDS = itertools.count(random.SystemRandom().randrange(100, 200))


@pytest.fixture
def dds_domain():
    """A DDS domain id no other test of this session uses (100 .. 230)."""
    return 100 + (next(_DOMAIN_IDS) - 100) % 131


@pytest.fixture
def make_env():
    """gym.make with cleanup; returns the unwrapped sim env unless wrapped=True."""
    made = []

    def _make(env_id="HoneyBadger-TrackX-JTP-v0", wrapped=False, **kwargs):
        env = gym.make(env_id, **kwargs)
        made.append(env)
        return env if wrapped else env.unwrapped

    yield _make
    for env in made:
        env.close()


def stand(env, steps, action=None):
    """Step with a constant action; return the infos and the step at which the episode ended (or None)."""
    action = np.zeros(C.NUM_JOINTS) if action is None else action
    infos = []
    for i in range(steps):
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return infos, i + 1
    return infos, None
