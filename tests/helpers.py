"""Helpers the tests import (``from helpers import ...``): a module of its own, not ``conftest``, so that the
studies' conftest never shadows it when both suites run in one pytest.
"""

import os
from pathlib import Path

import gymnasium as gym
import numpy as np

from honeybadger_gym import constants as C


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


class SpacesOnly(gym.Env):
    """An env that only defines its spaces (for algorithm tests that feed fixed batches to the updates)."""

    def __init__(self, obs_dim, act_dim):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

    def reset(self, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, False, {}


def fixed_batches(n, batch, obs_dim, act_dim, seed=0, constant_feature=False):
    """``n`` replay batches ``(obs, actions, next_obs, dones, rewards)`` from a seeded generator; with
    ``constant_feature`` the first observation feature is 0.5 in every row (zero batch variance, as a command)."""
    import torch as th

    gen = th.Generator().manual_seed(seed)
    batches = []
    for _ in range(n):
        obs = th.randn(batch, obs_dim, generator=gen) * 2 + 0.5
        if constant_feature:
            obs[:, 0] = 0.5
        next_obs = obs + 0.1 * th.randn(batch, obs_dim, generator=gen)
        actions = th.rand(batch, act_dim, generator=gen) * 2 - 1
        rewards = th.randn(batch, 1, generator=gen)
        dones = (th.rand(batch, 1, generator=gen) < 0.2).float()
        batches.append((obs, actions, next_obs, dones, rewards))
    return batches


def sigkill_mid_run_and_resume(command, run_dir, every, cwd, extra_steps):
    """Start an on-robot trainer (``command``), SIGKILL it 2.5 checkpoint intervals in, check that its newest
    checkpoint is at most one interval behind, and resume from it in this process with the buffer as saved.

    :return: the checkpoint and the resumed session (not yet run; ``extra_steps`` past the checkpoint).
    """
    import signal
    import subprocess
    import sys

    from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession

    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": f"{repo}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    process = subprocess.Popen([sys.executable, *command], cwd=cwd, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    last_step, output = 0, []
    try:
        for line in process.stdout:
            output.append(line)
            if " step=" in line:
                last_step = int(line.split(" step=")[1].split("/")[0])
                if last_step >= 2 * every + every // 2:
                    process.send_signal(signal.SIGKILL)
                    break
    finally:
        process.kill()
        process.wait(30)
    assert last_step >= 2 * every, "".join(output[-20:])
    checkpoint = CheckpointManager(run_dir / "checkpoints").latest()
    assert checkpoint is not None and checkpoint.step % every == 0
    assert last_step - checkpoint.step < every + 10  # the steps since the newest checkpoint, and no more
    resumed = OnRobotSession.resume(run_dir, total_steps=checkpoint.step + extra_steps, console="none",
                                    log_formats=("csv",))
    rows = np.concatenate([r for _, r in checkpoint.buffer_rows()])
    np.testing.assert_array_equal(resumed.model.replay_buffer._storage[: checkpoint.step, 0], rows)
    assert resumed.counters == checkpoint.state["counters"] and resumed.counters["steps"] == checkpoint.step
    return checkpoint, resumed


def postgres_server():
    """Start a throwaway PostgreSQL server on 127.0.0.1, its data in a new folder under the system's temp (as the
    ``postgres`` user when run as root: initdb refuses root, and pytest's own temp folders are closed to others).
    Stop it, and remove its folder, with the returned function.

    :return: ``(url, stop)``: a SQLAlchemy URL of its ``postgres`` database, and a function that stops the server.
    :raises FileNotFoundError: no PostgreSQL server binaries on this machine.
    """
    import glob
    import shutil
    import socket
    import subprocess
    import tempfile

    candidates = [os.path.dirname(p) for p in sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))]
    found = shutil.which("initdb")
    bindir = os.path.dirname(found) if found else (candidates[-1] if candidates else None)
    if bindir is None:
        raise FileNotFoundError("no PostgreSQL server (initdb) on this machine: apt-get install postgresql")
    folder = Path(tempfile.mkdtemp(prefix="postgres-"))
    data, sockets = folder / "data", folder / "sockets"
    data.mkdir(parents=True)
    sockets.mkdir()
    prefix = []
    if os.geteuid() == 0:  # initdb and postgres refuse to run as root
        shutil.chown(folder, "postgres")
        for path in (data, sockets):
            shutil.chown(path, "postgres")
        prefix = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    subprocess.run([*prefix, f"{bindir}/initdb", "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8"],
                   check=True, capture_output=True)
    subprocess.run([*prefix, f"{bindir}/pg_ctl", "-D", str(data), "-w", "-l", str(folder / "server.log"),
                    "-o", f"-h 127.0.0.1 -p {port} -k {sockets}", "start"], check=True, capture_output=True)

    def stop():
        subprocess.run([*prefix, f"{bindir}/pg_ctl", "-D", str(data), "-m", "fast", "-w", "stop"],
                       capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)

    return f"postgresql://postgres@127.0.0.1:{port}/postgres", stop
