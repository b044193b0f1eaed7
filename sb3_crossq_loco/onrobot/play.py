"""Run a trained policy, with no learning: on the robot, on the twin, or in simulation, with live velocity commands.

::

    python -m sb3_crossq_loco.onrobot play --model policy.onnx --env HoneyBadger-Real-TrackXY-CPG-v0 \
        --commands cmd_vel --operator console          # the robot, steered from /cmd_vel
    python -m sb3_crossq_loco.onrobot play --model model.zip --env HoneyBadger-TrackXY-CPG-v0 --commands keyboard
    python -m sb3_crossq_loco.onrobot play --model model.zip --env HoneyBadger-TrackX-CPG-v0 --video walk.gif

The deterministic policy acts at 40 Hz: the real env keeps the robot's own clock, with the stand-up, the safety
triggers, the operator and damping of training; a sim env is shown in MuJoCo's viewer (paced at 40 Hz), rendered to
``--video`` offscreen, or run headless. Ctrl-C (or SIGTERM) damps the robot and ends the run. Every step is
recorded to a CSV (:data:`RECORD_COLUMNS`): ``examples/plot_gait.py`` draws commanded against measured velocity from
it. A ``.onnx`` policy (``python -m sb3_crossq_loco.export``) runs with onnxruntime and imports no torch.
"""

from __future__ import annotations

import csv
import math
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

import gymnasium as gym
import numpy as np

import honeybadger_gym
from honeybadger_gym import constants as C
from sb3_crossq_loco.onrobot.commands import CommandSource

__all__ = ["RECORD_COLUMNS", "PolicyPlayer", "load_policy"]

#: The columns of a run's record: time (s, the run's steps at 40 Hz), episode, step in it, the command, the velocity
#: the policy saw (the estimate on the robot), the true one (sim, or the twin's truth; empty on the robot), the 12
#: actions, and the episode's end (``fall:<cause>`` or ``safety:<trigger>``, else empty).
RECORD_COLUMNS = ("time", "episode", "step", "command_vx", "command_vy", "seen_vx", "seen_vy", "true_vx", "true_vy",
                  *(f"action_{i}" for i in range(C.NUM_JOINTS)), "end")


def load_policy(path: str | Path) -> tuple[Callable[[np.ndarray], np.ndarray], str | None, dict[str, Any] | None]:
    """A policy from a file, as a function of one observation.

    :param path: an exported ``.onnx`` (onnxruntime, no torch), a TorchScript ``.pt`` (both carry their env id and
        env keywords), or an SB3 CrossQ ``.zip``.
    :return: ``(predict, env_id, env_kwargs)``: the deterministic action of an observation, and the env id and keywords
        the file names (None for a zip).
    :raises FileNotFoundError: if the file is missing.
    :raises ValueError: for another kind of file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--model {path} does not exist")
    if path.suffix == ".onnx":
        from sb3_crossq_loco.onnx_policy import OnnxPolicy

        onnx_policy = OnnxPolicy(path)
        return onnx_policy.predict, onnx_policy.env_id, onnx_policy.env_kwargs
    if path.suffix == ".pt":
        import json

        import torch as th

        extra = {"metadata.json": ""}
        module = th.jit.load(str(path), _extra_files=extra)
        metadata = json.loads(extra["metadata.json"] or "{}")

        def predict_script(obs: np.ndarray) -> np.ndarray:
            with th.inference_mode():
                return module(th.as_tensor(obs, dtype=th.float32).reshape(1, -1)).numpy()[0]

        return predict_script, metadata.get("env_id"), metadata.get("env_kwargs")
    if path.suffix == ".zip":
        from sb3_crossq_loco import CrossQ

        model = CrossQ.load(path, device="cpu")
        return (lambda obs: model.predict(obs, deterministic=True)[0]), None, None
    raise ValueError(f"--model {path}: a policy is a .onnx or .pt export or an SB3 .zip")


class PolicyPlayer:
    """Run a policy in an env, deterministic, with live velocity commands and a record of every step.

    :param env: the env (the real env on the robot or the twin, or a sim env; made by the caller)
    :param predict: the policy: observation to action (:func:`load_policy`)
    :param commands: where the velocity command comes from (:mod:`sb3_crossq_loco.onrobot.commands`); None leaves
        the task's own command
    :param record: the CSV file of the run (None: no record)
    :param steps: stop after this many steps (None: until Ctrl-C, ``seconds`` or the commands' ``q``)
    :param seconds: stop after this long (s)
    :param seed: the first reset's seed
    :param video: a ``.gif`` or ``.mp4`` to render the run to (a sim env made with ``render_mode="rgb_array"``)
    :param realtime: pace a sim env at 40 Hz (for the viewer); the real env keeps its own clock
    :param show: where status lines go (default: print to stderr)
    """

    def __init__(self, env: gym.Env, predict: Callable[[np.ndarray], np.ndarray], *,
                 commands: CommandSource | None = None, record: str | Path | None = None, steps: int | None = None,
                 seconds: float | None = None, seed: int | None = 0, video: str | Path | None = None,
                 realtime: bool = False, show: Callable[[str], None] | None = None) -> None:
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
        if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"seconds must be a positive number, got {seconds!r}")
        if video is not None and Path(video).suffix not in (".gif", ".mp4"):
            raise ValueError(f"--video {video}: write a .gif or an .mp4")
        self.env, self.predict, self.commands = env, predict, commands
        self.record = None if record is None else Path(record)
        self.steps, self.seconds, self.seed = steps, seconds, seed
        self.video = None if video is None else Path(video)
        self.realtime = bool(realtime)
        self.show = show if show is not None else (lambda text: print(text, file=sys.stderr, flush=True))
        self._stop = threading.Event()
        self._in_reset = False
        self._shutting_down = False
        self.stop_reason = ""
        self.frames: list[np.ndarray] = []

    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop at the next step (thread-safe; Ctrl-C calls it).

        :param reason: why, for the summary
        """
        if not self._stop.is_set():
            self.stop_reason = reason
        self._stop.set()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self._shutting_down:  # damping and closing must not be cut short
            self.show("stopping: the robot is being damped and the env closed")
            return
        first = not self._stop.is_set()
        self.request_stop(f"signal {signal.Signals(signum).name}")
        if self._in_reset or not first:  # a stand-up or the operator can take long; a second Ctrl-C means now
            raise KeyboardInterrupt

    def run(self) -> dict[str, Any]:
        """Run until ``steps``, ``seconds``, the commands' quit or Ctrl-C; the robot is damped and the env closed at the
        end, whatever ends it.

        :return: the run's summary (``steps``, ``episodes``, ``falls``, ``safety_triggers``, ``seconds``, ``stopped``,
            ``record``, ``video``)
        """
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                handlers[signum] = signal.signal(signum, self._on_signal)
        inner = self.env.unwrapped
        takes_commands = getattr(getattr(inner, "core", None), "task", None) is not None and \
            inner.core.task.name != "max_x"
        if self.commands is not None and not takes_commands:
            warnings.warn("this env's task (max_x) takes no velocity command: the commands are ignored", RuntimeWarning,
                          stacklevel=2)
        file = writer = None
        counts = {"steps": 0, "episodes": 0, "falls": 0, "safety_triggers": 0}
        start = time.monotonic()
        try:
            if self.record is not None:
                self.record.parent.mkdir(parents=True, exist_ok=True)
                file = open(self.record, "w", newline="")  # noqa: SIM115 - closed in finally
                writer = csv.writer(file)
                writer.writerow(RECORD_COLUMNS)
            self._in_reset = True
            obs, _ = self.env.reset(seed=self.seed)
            self._in_reset = False
            if self.commands is not None and takes_commands:
                self.commands.begin(tuple(float(c) for c in inner.core.command))
            start = time.monotonic()
            next_tick = start
            episode_step = 0
            poller: threading.Thread | None = None
            while not self._stop.is_set():
                now = counts["steps"] / C.CONTROL_FREQUENCY  # the run's time at 40 Hz: a file's schedule keeps it
                if self.commands is not None and takes_commands:
                    if self.commands.quit_requested:
                        self.request_stop("quit key")
                        break
                    command = self.commands.command(now)
                    if command is not None:
                        inner.set_command(*command)
                    if self.commands.live and poller is None:  # from now on between the ticks too
                        poller = threading.Thread(target=self._poll, args=(inner,), name="live-commands",
                                                  daemon=True)
                        poller.start()
                action = np.asarray(self.predict(obs), dtype=np.float32)
                obs, _, terminated, truncated, info = self.env.step(action)
                counts["steps"] += 1
                episode_step += 1
                end = ""
                if terminated:
                    if info.get("fell"):
                        counts["falls"] += 1
                        end = f"fall:{info.get('fall_cause')}"
                    elif info.get("safety_trigger") is not None:
                        counts["safety_triggers"] += 1
                        end = f"safety:{info['safety_trigger']}"
                if writer is not None:
                    writer.writerow(self._row(now, counts["episodes"], episode_step, info, action, end))
                if self.video is not None and counts["steps"] % 2 == 0:  # 20 frames per second
                    try:
                        self.frames.append(np.asarray(self.env.render()))
                    except Exception as error:
                        raise RuntimeError(f"rendering failed ({error}): offscreen rendering needs MUJOCO_GL=egl "
                                           "and an EGL library (Debian: libegl1 libgl1 libegl-mesa0)") from error
                if (self.steps is not None and counts["steps"] >= self.steps) or (
                        self.seconds is not None and time.monotonic() - start >= self.seconds):
                    self.request_stop("completed")
                    break
                if terminated or truncated:
                    counts["episodes"] += 1
                    if end:
                        self.show(f"episode {counts['episodes']} ended: {end}")
                    self._in_reset = True
                    obs, _ = self.env.reset()
                    self._in_reset = False
                    episode_step = 0
                elif self.realtime:
                    next_tick += 1.0 / C.CONTROL_FREQUENCY
                    time.sleep(max(0.0, next_tick - time.monotonic()))
        except KeyboardInterrupt:
            self.request_stop(self.stop_reason or "KeyboardInterrupt")
        finally:
            self._shutting_down = True
            self._stop.set()  # (the poller's end)
            damp = getattr(inner, "damp", None)
            if callable(damp):
                try:
                    damp()
                except Exception as error:  # noqa: BLE001 - the env must still be closed
                    self.show(f"warning: damping failed: {error}")
            if file is not None:
                file.close()
            if self.commands is not None:
                self.commands.close()
            try:
                if self.video is not None and self.frames:
                    self._write_video()
            finally:
                self.env.close()
                for signum, handler in handlers.items():
                    signal.signal(signum, handler)
        return {**counts, "seconds": time.monotonic() - start, "stopped": self.stop_reason or "completed",
                "record": None if self.record is None else str(self.record),
                "video": None if self.video is None else str(self.video)}

    def _poll(self, inner: Any) -> None:
        """Hand a live source's command to the env every 5 ms, so that one received while the env waits for its tick
        is in the observation that tick returns (the env applies it to a whole step: ``set_command`` is thread-safe).
        """
        assert self.commands is not None
        last = None
        while not self._stop.wait(1.0 / C.SENSOR_RATE):
            command = self.commands.command(0.0)
            if command is not None and command != last:
                inner.set_command(*command)
                last = command

    @staticmethod
    def _row(now: float, episode: int, step: int, info: dict[str, Any], action: np.ndarray, end: str) -> list[Any]:
        command = info.get("command", (math.nan, math.nan))
        seen = info.get("velocity_estimate", info.get("velocity"))  # what the policy saw: the estimate on the robot
        truth = info.get("true_velocity")  # the twin's truth
        if "velocity_estimate" in info or ("true_velocity" not in info and "timing" not in info):
            truth = info.get("velocity")  # the sim's info["velocity"] is the truth
        seen = (math.nan, math.nan) if seen is None else seen
        true_part = ["", ""] if truth is None else [f"{truth[0]:.4f}", f"{truth[1]:.4f}"]
        return [f"{now:.4f}", episode, step, f"{command[0]:.4f}", f"{command[1]:.4f}", f"{seen[0]:.4f}",
                f"{seen[1]:.4f}", *true_part, *(f"{a:.5f}" for a in action), end]

    def _write_video(self) -> None:
        assert self.video is not None
        self.video.parent.mkdir(parents=True, exist_ok=True)
        if self.video.suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(frame) for frame in self.frames]
            images[0].save(self.video, save_all=True, append_images=images[1:], duration=50, loop=0)
        else:
            try:
                import imageio.v2 as imageio
            except ImportError as error:
                raise ImportError("an .mp4 needs imageio with imageio-ffmpeg (pip install imageio imageio-ffmpeg); "
                                  "a .gif needs neither") from error
            imageio.mimsave(self.video, self.frames, fps=20)
        self.show(f"wrote {len(self.frames)} frames to {self.video}")


def make_play_env(env_id: str, env_kwargs: dict[str, Any], video: bool, viewer: bool) -> gym.Env:
    """The env a policy plays in: the real env as it is, a sim env with its rendering.

    :param env_id: a registered HoneyBadger id
    :param env_kwargs: its keywords
    :param video: render offscreen (``rgb_array``; a sim env)
    :param viewer: show MuJoCo's viewer (``human``; a sim env)
    :return: the env
    :raises ValueError: for an unknown id, or rendering asked of the real env
    """
    if env_id not in gym.registry:
        known = sorted(name for name in gym.registry if name.startswith("HoneyBadger"))
        raise ValueError(f"unknown env id {env_id!r}; the HoneyBadger ids are: {', '.join(known)}")
    real = env_id in honeybadger_gym.REAL_ENV_IDS
    if real and (video or viewer):
        raise ValueError("--video and --viewer render a simulated env; the robot is where it is")
    kwargs = dict(env_kwargs)
    if video:
        kwargs = {"width": 320, "height": 240, **kwargs, "render_mode": "rgb_array"}
    elif viewer:
        kwargs["render_mode"] = "human"
    return gym.make(env_id, **kwargs)
