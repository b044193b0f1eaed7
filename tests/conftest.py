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
# Fast DDS (the rclpy transport, and the stand-in ROS 2 robot of test_ros2.py) likewise: loopback only.
os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(
    Path(__file__).resolve().parent.parent / "honeybadger_gym" / "assets" / "fastdds-loopback.xml")
os.environ.pop("ROS_DOMAIN_ID", None)  # each test names its domain; test_ros2.py sets this one itself
# SB3 makes a dated folder under the system's temp for every learn() without a log folder (SB3_LOGDIR, if set, is
# used instead): one folder of this run's, removed at its end, rather than hundreds of empty ones left in /tmp.
if "SB3_LOGDIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["SB3_LOGDIR"] = tempfile.mkdtemp(prefix="sb3-test-logs-")
    atexit.register(shutil.rmtree, os.environ["SB3_LOGDIR"], True)
if os.environ.get("PYTEST_XDIST_WORKER"):
    # `pytest -n 2` on a 2-core machine: one torch / OpenMP thread per worker (and its subprocesses), not two each
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import pytest

import honeybadger_gym  # noqa: F401  (registers the envs)

# pytester: tests/test_realtime_plugin.py runs the plugin on throwaway test files
pytest_plugins = ["pytester", "realtime_plugin"]

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(autouse=True)
def _warm_cache_markers_of_the_test(monkeypatch, tmp_path_factory):
    """Each test's own folder for the markers of a warm compile cache (``engine.warm_marker_folder``): tests that
    replace ``torch.compile`` by a stand-in must not tell later runs on this machine that torch's cache holds what it
    never compiled, and no test's rule of ``use_compile="auto"`` may depend on the tests before it."""
    from sb3_crossq_loco.crossq import engine

    folder = tmp_path_factory.mktemp("warm-markers")
    monkeypatch.setattr(engine, "warm_marker_folder", lambda: folder)


@pytest.fixture(scope="session")
def load_benchmark():
    """A loader of the scripts in ``benchmarks/``: ``load_benchmark("paper_sim")`` executes
    ``benchmarks/paper_sim.py`` afresh and returns it as a module (registered in ``sys.modules``, where
    dataclasses look their module up)."""
    import importlib.util
    import sys

    def _load(name):
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module

    return _load


# A fresh DDS domain per test, from a random start per session, so parallel sessions rarely meet. Under
# pytest-xdist each worker draws from a slice of its own, so two workers never share a domain.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_DOMAIN_SLICE = 131 // max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
_DOMAIN_IDS = itertools.count(random.SystemRandom().randrange(_DOMAIN_SLICE))


@pytest.fixture
def dds_domain():
    """A DDS domain id no other test of this session (or of another xdist worker) uses (100 .. 230)."""
    return 100 + _WORKER * _DOMAIN_SLICE + next(_DOMAIN_IDS) % _DOMAIN_SLICE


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


