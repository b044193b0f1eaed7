"""An on-robot training session: CrossQ learning beside a 40 Hz control loop, with crash-safe checkpoints."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import threading
import time
from collections import Counter, deque
from pathlib import Path
from types import FrameType
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger, make_output_format
from stable_baselines3.common.save_util import load_from_zip_file

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C
from honeybadger_gym.validation import check_number
from sb3_crossq_loco.configs import algorithm_keywords, check_keywords, env_keywords, merge_env_kwargs
from sb3_crossq_loco.crossq import AugmentedReplayBuffer, CrossQ, TensorReplayBuffer
from sb3_crossq_loco.crossq.buffers import keyword_default
from sb3_crossq_loco.crossq.engine import auto_compile_threshold
from sb3_crossq_loco.crossq.guard import non_finite_tensors
from sb3_crossq_loco.onrobot.checkpoint import Checkpoint, CheckpointError, CheckpointManager, atomic_write
from sb3_crossq_loco.onrobot.config import load_session_config
from sb3_crossq_loco.onrobot.console import Console, make_console
from sb3_crossq_loco.onrobot.learner import ActingActor, Learner, ThreadSafeReplayBuffer, renice_thread
from sb3_crossq_loco.onrobot.pacing import RealtimePacer

__all__ = ["COUNTERS", "OnRobotSession", "make_session_env"]

#: The session's counters: saved in every checkpoint, restored on resume, logged as ``onrobot/<name>``.
#: ``transitions`` are the steps stored in the replay buffer: every step but the ``rejected_transitions``, whose
#: observation, next observation or reward was not finite or not valid (the env's ``info["observation_valid"]``).
COUNTERS = ("steps", "episodes", "falls", "safety_triggers", "interventions", "overruns", "timed_ticks", "transitions",
            "rejected_transitions")
#: What a checkpoint written before a counter existed stands for: ``transitions`` were the steps then.
_COUNTER_DEFAULTS = {"rejected_transitions": 0}

#: rl_zoo3 keys of a config entry that a session reads itself rather than passing them to CrossQ.
_SESSION_KEYS = ("train_freq", "gradient_steps")

#: Seconds the switch interval of the GIL is lowered to during a session (Python's default is 5 ms): the loop,
#: woken at its deadline, waits at most this long for the learner's Python code to hand the GIL over. Against
#: the twin on the loaded 2-core machine, 5 ms and 2 ms gave 29 to 54 overrun ticks per 1,000, 0.5 ms 0 to 15.
_SWITCH_INTERVAL = 0.0005


class _SpacesEnv(gym.Env):
    """An env with the session env's spaces only: the model is built on it, so SB3 never steps the robot. It
    carries the session env's ``mirror_maps`` too, if it has them (``MirrorReplayBuffer`` and the symmetric actor
    read them), and its ``command_relabeling`` (what ``CommandRelabelingReplayBuffer`` reads).
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space,
                 mirror_maps: Any | None = None, command_relabeling: Any | None = None) -> None:
        self.observation_space = observation_space
        self.action_space = action_space
        if mirror_maps is not None:
            self.mirror_maps = mirror_maps
        self.command_relabeling = command_relabeling

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        raise RuntimeError("the session steps the env itself; SB3 never resets it")

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        raise RuntimeError("the session steps the env itself; SB3 never steps it")


def make_session_env(env_id: str, env_kwargs: dict[str, Any] | None = None, realtime: bool = False) -> gym.Env:
    """Make the env of a session.

    :param env_id: a registered env id (``HoneyBadger-Real-...`` for the robot, a sim id for a rehearsal)
    :param env_kwargs: keywords of the env
    :param realtime: pace the env at the robot's 40 Hz wall-clock (:class:`RealtimePacer`; for sim envs)
    :return: the env
    :raises ValueError: for an unknown env id (listing the HoneyBadger ids)
    """
    _check_env_id(env_id)
    if realtime and env_id in honeybadger_gym.REAL_ENV_IDS:
        raise ValueError(f"--realtime paces a simulated env; {env_id} keeps the robot's own 40 Hz clock")
    env = gym.make(env_id, **(env_kwargs or {}))
    return RealtimePacer(env) if realtime else env


def _check_env_id(env_id: str) -> None:
    if env_id not in gym.registry:
        known = sorted(name for name in gym.registry if name.startswith("HoneyBadger"))
        raise ValueError(f"unknown env id {env_id!r}; the HoneyBadger ids are: {', '.join(known)}")


def _whole(name: str, value: object, minimum: int) -> int:
    """A whole-number option, checked (``--steps -5`` must not stand the robot up for a session of 0 steps)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum}, got {value!r}")
    return int(value)


def _finite_checkpoint(checkpoint: Checkpoint) -> str | None:
    """Why a checkpoint must not be resumed from (its weights hold NaN or infinite values), or None."""
    _, params, variables = load_from_zip_file(checkpoint.model_path, device="cpu")
    bad = non_finite_tensors({**(params or {}), **(variables or {})})
    if not bad:
        return None
    return f"its weights hold non-finite values ({', '.join(bad[:3])}{', ...' if len(bad) > 3 else ''})"


def _finite_rows(rows: np.ndarray) -> tuple[np.ndarray, int]:
    """Replay rows with every non-finite row replaced by a copy of the nearest finite one before it (after it, for
    leading ones); they only come from checkpoints of versions that stored such rows.

    :return: the rows and how many were replaced
    :raises CheckpointError: if no row of the piece is finite
    """
    finite = np.isfinite(rows).all(axis=1)
    bad = int((~finite).sum())
    if not bad:
        return rows, 0
    if not finite.any():
        raise CheckpointError(f"none of {len(rows)} stored transitions of a buffer chunk is finite")
    good = np.flatnonzero(finite)
    source = np.maximum.accumulate(np.where(finite, np.arange(len(rows)), -1))
    source[source < 0] = good[0]
    return rows[source], bad


def _next_run_dir(root: Path, env_id: str) -> Path:
    numbers = [int(p.name.rsplit("_", 1)[1]) for p in root.glob(f"{env_id}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    return root / f"{env_id}_{max(numbers, default=0) + 1}"


class OnRobotSession:
    """Train CrossQ on a robot (or a rehearsal on the simulator) in one session of tens of minutes.

    The main thread runs the control loop: it acts (a sample of an acting copy of the actor, or a uniform action
    for the first ``learning_starts`` steps), steps the env (the real env paces itself to its 40 Hz clock, a sim
    env too with ``realtime=True``), inserts the transition and counts. A learner thread does CrossQ's gradient
    updates beside it, one per env step on average (``utd``), and refreshes the acting copy after each one; the
    loop never waits for it, except in an unpaced simulation, where the loop steps in lock-step with the updates
    (so a rehearsal without ``realtime`` equals ordinary training). Torch runs one thread in each.

    Every ``checkpoint_every`` steps a writer thread checkpoints the model with its optimisers, the replay buffer
    and the counters (:class:`~sb3_crossq_loco.onrobot.checkpoint.CheckpointManager`: atomic, fsynced, the last
    ``keep_checkpoints`` kept); :meth:`resume` continues from the newest complete one. SIGINT and SIGTERM (and
    the end of the session, or an error) send the robot to damping (``env.unwrapped.damp()``), stop the learner,
    write a last checkpoint and close the env.

    Nothing non-finite is learned from: a transition whose observation, next observation or reward is not finite,
    or that the env marks ``info["observation_valid"] = False`` (the real env's steps without a valid reading), is not
    stored (``onrobot/rejected_transitions``) and ends the episode as a safety trigger; CrossQ refuses an update whose
    loss or gradient is not finite (``train/skipped_updates``); a checkpoint is never written from non-finite weights,
    and a resume passes over one that holds them.

    Logged through SB3's logger at each episode end (``progress.csv`` in the run directory, and stdout):
    ``onrobot/steps``, ``onrobot/transitions`` (stored), ``onrobot/rejected_transitions``, ``onrobot/episodes``,
    ``onrobot/falls``, ``onrobot/safety_triggers``,
    ``onrobot/interventions`` (resets where the operator put the robot back), ``onrobot/overruns`` (ticks that
    missed their deadline), ``onrobot/overrun_fraction``, ``onrobot/utd`` (achieved: updates /
    (steps - learning_starts)), ``onrobot/updates``, ``onrobot/catch_up_seconds`` (s spent waiting for the learner
    between episodes, see ``catch_up``), ``onrobot/tick_period_mean`` and ``onrobot/tick_period_max``
    (s, since the last dump), ``onrobot/loop_work_max`` (s, the loop's own work in a tick: acting, inserting,
    counting), ``onrobot/forward_velocity`` (m/s, the episode's mean: on the robot the estimate),
    ``onrobot/true_forward_velocity`` (against the twin: the episode's mean of its truth), ``onrobot/elapsed`` (s),
    ``rollout/...``
    and CrossQ's ``train/...``. ``summary.json`` holds the session's figures at the end.

    :param env_id: env id (``HoneyBadger-Real-TrackX-CPG-v0`` on the robot; a sim id for a rehearsal)
    :param total_steps: session length in env steps (default: the config's ``n_timesteps``)
    :param log_dir: run directory (default: ``logs/onrobot/<env_id>_<n>``, the next free ``n``)
    :param hyperparams: CrossQ keywords replacing the config's (rl_zoo3 names)
    :param env_kwargs: env keywords over the config's, dict values merged key by key
        (:func:`~sb3_crossq_loco.configs.merge_env_kwargs`); a resumed session takes the keywords it saved instead
        of the config's, so a config changed since does not change the robot's env mid-session
    :param config_file: rl_zoo3 config (default: the project's ``zoo_configs/crossq.yml``); of its entry's
        ``callback`` key, a session applies the target-entropy schedules
        (:class:`~sb3_crossq_loco.callbacks.TargetEntropySchedule`, before each update, at the steps collected so
        far) and refuses any other callback
    :param realtime: pace a sim env at 40 Hz wall-clock (a rehearsal of the robot's timing)
    :param utd: update-to-data ratio (default: the config's ``gradient_steps / train_freq``)
    :param checkpoint_every: env steps between checkpoints
    :param keep_checkpoints: how many checkpoints to keep
    :param init_from: an SB3 CrossQ zip (e.g. trained in simulation with ``velocity_source="estimated"``) whose
        actor, critics, optimisers and entropy coefficient start the session (fine-tuning); the session then acts
        with that policy from its first step (no uniform warm-up), and learns after ``learning_starts`` steps
    :param seed: seed of the model and of the warm-up actions
    :param console: ``"rich"`` (a live panel), ``"plain"`` (a status line every ``status_every`` s), ``"none"``
        or ``"auto"`` (rich on a terminal, plain otherwise)
    :param log_formats: SB3 logger formats (``"csv"``, ``"stdout"``, ``"tensorboard"``, ``"json"``, ``"log"``)
    :param status_every: seconds between two plain status lines
    :param catch_up: on a machine whose updates take longer than a tick, the learner falls behind the loop; at an
        episode's end (and the session's) the session then waits, with the robot in damping, until the learner
        has done the updates it owes, for at most this many seconds per wait (``0``: never wait; the achieved UTD
        is then what the machine gives). Waits of this segment (since the start or the resume) are counted in the
        summary (``catch_ups``, ``catch_up_seconds``)
    :param catch_up_lag: after an episode that ran to its time limit (the robot is standing) the session waits only
        when more than this many updates are owed, and first sits the robot down under position control (the real
        env's ``sit_down()``), never dropping it; after a fall (the robot lies in damping anyway) and at the
        session's end it waits whenever any are owed
    :param env: an env to use instead of making ``env_id`` (tests, custom set-ups); the session closes it
    """

    def __init__(
        self,
        env_id: str,
        *,
        total_steps: int | None = None,
        log_dir: str | Path | None = None,
        hyperparams: dict[str, Any] | None = None,
        env_kwargs: dict[str, Any] | None = None,
        config_file: str | Path | None = None,
        realtime: bool = False,
        utd: float | None = None,
        checkpoint_every: int = C.ONROBOT_CHECKPOINT_EVERY,
        keep_checkpoints: int = C.ONROBOT_KEEP_CHECKPOINTS,
        init_from: str | Path | None = None,
        seed: int | None = None,
        console: str = "auto",
        log_formats: tuple[str, ...] = ("stdout", "csv"),
        status_every: float = 1.0,
        catch_up: float = C.ONROBOT_CATCH_UP_LIMIT,
        catch_up_lag: int = C.ONROBOT_CATCH_UP_LAG,
        env: gym.Env | None = None,
        _resume_from: Checkpoint | None = None,
        _resumed_init_from: str | None = None,
    ) -> None:
        # ---- every option, hyperparameter and env keyword is checked before the env is made or a file written
        checkpoint_every = _whole("checkpoint_every", checkpoint_every, 1)
        keep_checkpoints = _whole("keep_checkpoints", keep_checkpoints, 1)
        if console not in ("auto", "rich", "plain", "none"):
            raise ValueError(f"console must be 'auto', 'rich', 'plain' or 'none', got {console!r}")
        if env is None:
            _check_env_id(env_id)
        crossq_kwargs, config_env_kwargs, n_timesteps, schedules = load_session_config(env_id, config_file, hyperparams)
        check_keywords("CrossQ hyperparameter", crossq_kwargs, [*algorithm_keywords(CrossQ), *_SESSION_KEYS])
        #: the config entry's target-entropy schedules, which the learner applies (the only callbacks a session runs)
        self.entropy_schedules = schedules
        self.env_id = env_id
        # a resumed session's env_kwargs are the complete ones it saved (resume() puts them there)
        self.env_kwargs = merge_env_kwargs({} if _resume_from is not None else config_env_kwargs, env_kwargs)
        if env is None:
            check_keywords(f"{env_id} keyword", self.env_kwargs, env_keywords(env_id))
        self.hyperparams = dict(hyperparams or {})
        self.config_file = None if config_file is None else str(config_file)
        self.total_steps = _whole("total_steps", total_steps if total_steps is not None else n_timesteps, 1)
        if _resume_from is not None and self.total_steps <= _resume_from.step:
            raise ValueError(f"total_steps {self.total_steps} is not beyond the checkpoint's {_resume_from.step} "
                             f"steps: a resumed session needs a longer total to run any step")
        train_freq = crossq_kwargs.pop("train_freq", 1)
        gradient_steps = crossq_kwargs.pop("gradient_steps", 1)
        if isinstance(train_freq, bool) or not isinstance(train_freq, int) or train_freq < 1 or not isinstance(
                gradient_steps, int) or gradient_steps < 1:
            raise ValueError(f"on-robot sessions need train_freq in steps and gradient_steps >= 1, got "
                             f"{train_freq!r} and {gradient_steps!r}")
        self.utd = check_number("utd", utd if utd is not None else gradient_steps / train_freq, 0.0, low_open=True)
        self.realtime = bool(realtime)
        self.checkpoint_every = checkpoint_every
        self.init_from = None if init_from is None else str(init_from)
        #: act with the policy from the first step (a fine-tuning session, also once resumed)
        self.warmup_random = init_from is None and _resumed_init_from is None
        self._init_from_record = self.init_from or _resumed_init_from
        self.seed = None if seed is None else _whole("seed", seed, 0)
        self.console_mode = console if console != "auto" else ("rich" if sys.stdout.isatty() else "plain")
        self.status_every = check_number("status_every", status_every, 0.0, low_open=True, unit="s")
        self.catch_up = check_number("catch_up", catch_up, 0.0, unit="s")
        self.catch_up_lag = _whole("catch_up_lag", catch_up_lag, 0)
        self.resumed_from = _resume_from
        root = Path("logs") / "onrobot"
        self.log_dir = Path(log_dir) if log_dir is not None else _next_run_dir(root, env_id)

        # ---- env and model (the model never sees the env: it is built on its spaces); the env checks its keywords'
        # values before it connects, the model its hyperparameters', and nothing is written before both stand
        self.env = env if env is not None else make_session_env(env_id, self.env_kwargs, self.realtime)
        try:
            self._build_model(crossq_kwargs)
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self.checkpoints = CheckpointManager(self.log_dir / "checkpoints", keep=keep_checkpoints)
            self.checkpoints.clean_temporaries()
            self._make_logger(log_formats)
        except BaseException:
            self.env.close()
            raise
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.elapsed_before = 0.0  # session time of the earlier segments (resumes), s
        self.segment = 0
        self._episode_returns: deque[float] = deque(maxlen=100)
        self._episode_lengths: deque[int] = deque(maxlen=100)
        if _resume_from is not None:
            self._restore(_resume_from)
        self._save_session_file()

        self._stop_requested = False
        self._stop_reason = ""
        self._in_reset = False
        self._shutting_down = False
        self._writer: _CheckpointWriter | None = None
        self._console: Console = Console(self.status)
        self.learner: Learner | None = None
        self.passed_over: list[dict[str, Any]] = []  # newer checkpoints a resume could not use (resume() sets it)
        self.last_checkpoint_step = _resume_from.step if _resume_from is not None else 0
        self.last_checkpoint_updates = int(self.model._n_updates)
        self._periods: list[float] = []
        self._overrun_steps: list[int] = []
        self._work: list[float] = []
        self._dump_periods: list[float] = []
        self._dump_work: list[float] = []
        self._velocity: deque[float] = deque(maxlen=int(C.CONTROL_FREQUENCY))
        self._episode_velocity = 0.0
        self._episode_true_velocity, self._episode_true_steps = 0.0, 0
        self._status = "starting"
        self._start_time = time.monotonic()
        self.loop_reniced = False
        #: why episodes ended early this segment (``"fall:tilt"``, ``"safety:nan"``, ...), with how often
        self.end_causes: Counter[str] = Counter()
        self.catch_ups = 0  # waits for the learner between episodes (this segment)
        self.catch_up_seconds = 0.0

    # ------------------------------------------------------------------------------------------ set-up
    @classmethod
    def resume(cls, run_dir: str | Path, env_id: str | None = None, **overrides: Any) -> OnRobotSession:
        """A session continuing a run from its newest complete checkpoint: the same replay buffer contents, model,
        optimisers and counters; the episode in progress at the checkpoint is not continued (a new one starts).

        A checkpoint that does not verify (a damaged file) or whose weights are not finite is passed over for the one
        before it: the session says so on stderr, with the steps lost, and records it in the summary
        (``resumed_from["passed_over"]``, ``resumed_from["steps_lost"]``).

        :param run_dir: the run directory (``logs/onrobot/<env_id>_<n>``)
        :param env_id: the env the caller means to resume (``--env``); another one in the run is refused before
            anything is made or written
        :param overrides: constructor keywords replacing the run's (``total_steps``, ``console``, ``env``, ...);
            ``env_kwargs`` are merged into the run's saved ones key by key (e.g. a new ``transport_kwargs`` domain
            after a network change); the config's env keywords are not read again
        :return: the session, ready to :meth:`run`
        :raises FileNotFoundError: if the directory or its checkpoints are missing
        :raises CheckpointError: if no checkpoint there is complete and intact
        :raises ValueError: if the run is of another env than ``env_id``
        """
        run_dir = Path(run_dir)
        session_file = run_dir / "session.json"
        if not session_file.is_file():
            raise FileNotFoundError(f"cannot resume: {session_file} does not exist (is {run_dir} a session's run "
                                    f"directory?)")
        if not (run_dir / "checkpoints").is_dir():
            raise FileNotFoundError(f"cannot resume: {run_dir / 'checkpoints'} does not exist")
        saved = json.loads(session_file.read_text())
        if env_id is not None and env_id != saved["env_id"]:
            raise ValueError(f"{run_dir} is a session of {saved['env_id']}, not of {env_id}")
        manager = CheckpointManager(run_dir / "checkpoints")
        checkpoint = manager.latest(accept=_finite_checkpoint)
        if checkpoint is None:
            raise CheckpointError(f"cannot resume: no complete checkpoint in {run_dir / 'checkpoints'}"
                                  + "".join(f"; {p['name']}: {p['reason']}" for p in manager.passed_over))
        if manager.passed_over:
            newest = max(p["step"] for p in manager.passed_over)
            print(f"warning: resuming from step {checkpoint.step}, not from the newer checkpoint(s) "
                  + ", ".join(f"{p['name']} ({p['reason']})" for p in manager.passed_over)
                  + f": {newest - checkpoint.step} steps lost", file=sys.stderr)
        passed_over = list(manager.passed_over)
        kwargs: dict[str, Any] = {key: saved[key] for key in (
            "total_steps", "hyperparams", "env_kwargs", "config_file", "realtime", "utd", "checkpoint_every",
            "keep_checkpoints", "seed", "status_every", "catch_up", "catch_up_lag") if key in saved}
        env_kwargs = merge_env_kwargs(kwargs.get("env_kwargs") or {}, overrides.pop("env_kwargs", None))
        kwargs.update(overrides, env_kwargs=env_kwargs)
        session = cls(saved["env_id"], log_dir=run_dir, _resume_from=checkpoint,
                      _resumed_init_from=saved.get("init_from"), **kwargs)
        session.passed_over = passed_over
        return session

    def _build_model(self, crossq_kwargs: dict[str, Any]) -> None:
        env = self.env
        spaces_env = _SpacesEnv(env.observation_space, env.action_space, getattr(env.unwrapped, "mirror_maps", None),
                                getattr(env.unwrapped, "command_relabeling", None))
        if self.resumed_from is not None:
            self.model = CrossQ.load(self.resumed_from.model_path, env=spaces_env, device="cpu")
        else:
            crossq_kwargs = {**crossq_kwargs, **_session_buffer(crossq_kwargs), "device": "cpu"}
            crossq_kwargs.setdefault("seed", self.seed)
            self.model = CrossQ("MlpPolicy", spaces_env, **crossq_kwargs)
            if self.init_from is not None:
                self._load_init(Path(self.init_from))
        model = self.model
        if not isinstance(model.replay_buffer, ThreadSafeReplayBuffer):
            raise TypeError(f"the session needs a ThreadSafeReplayBuffer, the model has {type(model.replay_buffer)}")
        for schedule in self.entropy_schedules:  # a fixed entropy coefficient is refused before the robot moves
            schedule.check_model(model)
        th.set_num_threads(1)
        self.acting = ActingActor(model.actor, seed=self.seed)
        self._rng = np.random.default_rng(self.seed)

    def _make_logger(self, log_formats: tuple[str, ...]) -> None:
        suffix = "" if self.resumed_from is None else f"_resume{self._segment_number()}"
        self.logger = Logger(str(self.log_dir), [make_output_format(f, str(self.log_dir), suffix) for f in log_formats])
        self.model.set_logger(self.logger)

    def _segment_number(self) -> int:
        return len(list(self.log_dir.glob("progress_resume*.csv"))) + 1

    def _load_init(self, path: Path) -> None:
        """Start from a saved CrossQ's actor, critics, optimisers and entropy coefficient (``--init-from``)."""
        if not path.is_file():
            raise FileNotFoundError(f"--init-from: {path} does not exist")
        data, params, variables = load_from_zip_file(path, device="cpu")
        for name, ours in (("observation", self.model.observation_space), ("action", self.model.action_space)):
            theirs = (data or {}).get(f"{name}_space")
            if theirs != ours:
                raise ValueError(f"--init-from {path}: its {name} space {theirs} differs from {self.env_id}'s {ours}; "
                                 f"the policy was trained for another env (a JTP policy into a CPG env?)")
        try:
            self.model.set_parameters(params, exact_match=True, device="cpu")
        except (RuntimeError, ValueError, KeyError) as error:
            raise ValueError(f"--init-from {path}: its networks do not fit this session's (check net_arch and "
                             f"n_critics in the config): {error}") from error
        if self.model.log_ent_coef is not None and variables and "log_ent_coef" in variables:
            with th.no_grad():
                self.model.log_ent_coef.copy_(variables["log_ent_coef"])

    def _restore(self, checkpoint: Checkpoint) -> None:
        """Counters, buffer and chunk bookkeeping from a checkpoint (the model was loaded from its zip)."""
        state = checkpoint.state
        buffer: ThreadSafeReplayBuffer = self.model.replay_buffer  # type: ignore[assignment]
        if int(state["buffer"]["buffer_size"]) != buffer.buffer_size:
            raise CheckpointError(f"{checkpoint.path}: buffer size {state['buffer']['buffer_size']} differs from "
                                  f"the model's {buffer.buffer_size}")
        replaced = 0
        for start, rows in checkpoint.buffer_rows():
            rows, bad = _finite_rows(rows)
            replaced += bad
            buffer.restore(start, rows)
        if replaced:  # written by a version that stored them: never learn from them again
            print(f"warning: {replaced} stored transitions of {checkpoint.path} held non-finite values; each is "
                  f"replaced by a copy of the nearest finite one", file=sys.stderr)
        buffer.set_size(checkpoint.transitions)
        saved_counters = state["counters"]
        defaults = {**_COUNTER_DEFAULTS, "transitions": int(saved_counters["steps"])}
        self.counters = {name: int(saved_counters.get(name, defaults.get(name, 0))) for name in COUNTERS}
        if self.counters["steps"] != checkpoint.step or int(self.model.num_timesteps) != checkpoint.step:
            raise CheckpointError(f"{checkpoint.path}: inconsistent step counts (state {checkpoint.step}, counters "
                                  f"{self.counters['steps']}, model {self.model.num_timesteps})")
        self.elapsed_before = float(state.get("elapsed", 0.0))
        self.segment = int(state.get("segment", 0)) + 1
        self._episode_returns.extend(state.get("episode_returns", []))
        self._episode_lengths.extend(state.get("episode_lengths", []))
        self.checkpoints.adopt(checkpoint)
        self._rng = np.random.default_rng(None if self.seed is None else self.seed + checkpoint.step)
        self.acting.reseed(None if self.seed is None else self.seed + checkpoint.step)

    def _save_session_file(self) -> None:
        def plain(value: Any) -> Any:
            """JSON as far as it goes: a class by its dotted path (what a config's replay_buffer_class names)."""
            if isinstance(value, dict):
                return {str(key): plain(item) for key, item in value.items()}
            if isinstance(value, (list, tuple)):
                return [plain(item) for item in value]
            if isinstance(value, type):
                return f"{value.__module__}.{value.__qualname__}"
            try:
                json.dumps(value)
                return value
            except TypeError:
                return repr(value)

        record = {
            "env_id": self.env_id, "total_steps": self.total_steps, "hyperparams": plain(self.hyperparams),
            "env_kwargs": plain(self.env_kwargs), "config_file": self.config_file, "realtime": self.realtime,
            "utd": self.utd, "checkpoint_every": self.checkpoint_every, "keep_checkpoints": self.checkpoints.keep,
            "seed": self.seed, "init_from": self._init_from_record, "status_every": self.status_every,
            "catch_up": self.catch_up, "catch_up_lag": self.catch_up_lag,
        }
        atomic_write(self.log_dir / "session.json", lambda f: f.write(json.dumps(record, indent=1).encode()))

    # ------------------------------------------------------------------------------------------ status
    @property
    def elapsed(self) -> float:
        """Session time over all segments so far (s)."""
        return self.elapsed_before + (time.monotonic() - self._start_time)

    def status(self) -> dict[str, Any]:
        """A snapshot of the session's figures for the console (safe to call from another thread)."""
        counters = dict(self.counters)
        learner = self.learner
        ticks = max(counters["timed_ticks"], 1)
        recent = self._periods[-40:]
        return {
            **counters,
            "status": self._status,
            "total_steps": self.total_steps,
            "elapsed": self.elapsed,
            "updates": learner.updates if learner is not None else int(self.model._n_updates),
            "utd": learner.achieved_utd() if learner is not None else 0.0,
            "overrun_fraction": counters["overruns"] / ticks,
            "velocity": float(np.mean(self._velocity)) if self._velocity else math.nan,
            "period_mean": float(np.mean(recent)) if recent else math.nan,
            "period_max": float(np.max(recent)) if recent else math.nan,
            "last_checkpoint": self.last_checkpoint_step,
            "ep_rew_mean": float(np.mean(self._episode_returns)) if self._episode_returns else math.nan,
        }

    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the loop to stop at the next tick (thread-safe; the signal handler calls it).

        :param reason: why, for the log and the summary
        """
        if not self._stop_requested:
            self._stop_reason = reason
        self._stop_requested = True

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self._shutting_down:  # damping and the last checkpoint must not be interrupted
            print("stopping: the robot is in damping, the last checkpoint is being written", file=sys.stderr)
            return
        first = not self._stop_requested
        self.request_stop(f"signal {signal.Signals(signum).name}")
        if self._in_reset or not first:
            # a reset can block for the operator; a second Ctrl-C means now
            raise KeyboardInterrupt

    # ------------------------------------------------------------------------------------------ running
    def run(self) -> dict[str, Any]:
        """Run the session to ``total_steps`` (or until SIGINT / SIGTERM / :meth:`request_stop`).

        :return: the summary (also written to ``summary.json`` in the run directory)
        """
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                handlers[signum] = signal.signal(signum, self._on_signal)
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(_SWITCH_INTERVAL)
        self._start_time = time.monotonic()
        model = self.model
        self.learner = Learner(model, self.acting, self.utd, model.learning_starts, model.batch_size,
                               self.counters["steps"], nice=C.ONROBOT_LEARNER_NICE,
                               entropy_schedules=self.entropy_schedules, precompile=self.compiles)
        self._writer = _CheckpointWriter(self)
        console = self._console = make_console(self.console_mode, self.status, self.status_every)
        error: BaseException | None = None
        previous_nice: int | None = None
        try:
            self.learner.start()
            self._writer.start()
            console.start()
            # after starting the other threads (a new thread inherits its creator's niceness)
            previous_nice = renice_thread(C.ONROBOT_LOOP_NICE)
            self.loop_reniced = previous_nice is not None
            self._loop()
        except KeyboardInterrupt:
            self.request_stop(self._stop_reason or "KeyboardInterrupt")
        except BaseException as raised:
            error = raised
            self.request_stop(f"error: {type(raised).__name__}: {raised}")
        finally:
            self._shutting_down = True
            try:
                summary = self._shutdown(error)
            finally:
                if previous_nice is not None:
                    renice_thread(previous_nice, absolute=True)
                console.stop()
                sys.setswitchinterval(switch_interval)
                for signum, handler in handlers.items():
                    signal.signal(signum, handler)
        if error is not None:
            raise error
        if console.prints_summary:
            print(_summary_text(summary))
        return summary

    def _reset(self) -> np.ndarray:
        self._in_reset = True
        self._status = "reset"
        try:
            with self._console.paused():
                obs, info = self.env.reset()
        finally:
            self._in_reset = False
        if info.get("operator_intervention"):
            self.counters["interventions"] += 1
        self._episode_velocity = 0.0
        self._episode_true_velocity, self._episode_true_steps = 0.0, 0
        self._status = "learning" if self.counters["steps"] >= self.model.learning_starts else "warm-up"
        return obs

    def _loop(self) -> None:
        env, model, learner, acting = self.env, self.model, self.learner, self.acting
        assert learner is not None and self._writer is not None
        buffer: ThreadSafeReplayBuffer = model.replay_buffer  # type: ignore[assignment]
        policy = model.policy
        counters = self.counters
        low, high = -np.ones(env.action_space.shape), np.ones(env.action_space.shape)
        warmup_random = self.warmup_random
        lockstep: bool | None = None if not self.realtime else False
        episode_return, episode_length = 0.0, 0
        terminated, standing = False, True
        obs = self._reset()
        last_return = None
        while counters["steps"] < self.total_steps and not self._stop_requested:
            if learner.error is not None:
                raise RuntimeError("the learner thread failed") from learner.error
            if self._writer.error is not None:
                raise RuntimeError("writing a checkpoint failed") from self._writer.error
            if lockstep:
                learner.wait_caught_up()
            steps = counters["steps"]
            if warmup_random and steps < model.learning_starts:
                scaled = self._rng.uniform(low, high).astype(np.float32)
            else:
                scaled = acting.act(obs)
            action = policy.unscale_action(scaled)
            called = time.perf_counter()
            next_obs, reward, terminated, truncated, info = env.step(action)
            if last_return is not None:
                self._work.append(called - last_return)
                self._dump_work.append(called - last_return)
            # the transition, as SB3's collect_rollouts stores it (time-limit truncations bootstrap); one that is not
            # finite, or that the env says holds no valid reading, is never learned from, and ends the episode
            standing = not terminated  # (the env's own end: a rejected step at the time limit ends standing)
            stored = info.get("observation_valid", True) and _finite_transition(obs, next_obs, reward)
            if stored:
                done = terminated or truncated
                stored_info = {"TimeLimit.truncated": truncated and not terminated}
                if buffer.extra_info_key is not None:  # what command_relabeling recomputes the reward from
                    stored_info[buffer.extra_info_key] = info[buffer.extra_info_key]
                buffer.add(obs[None], next_obs[None], scaled[None], np.array([reward]), np.array([done]),
                           [stored_info])
                counters["transitions"] += 1
            else:
                counters["rejected_transitions"] += 1
                if not (terminated or truncated):  # the env did not end it: end it as a safety trigger does
                    abort = getattr(env.unwrapped, "abort_episode", None)
                    if callable(abort):
                        abort("non_finite")
                    info = {**info, "safety_trigger": "non_finite"}
                terminated = True
                done = True
            steps += 1
            counters["steps"] = steps  # (model.num_timesteps is set when the model is saved, to its checkpoint's)
            learner.step_done(steps)
            # counting
            timing = info.get("timing")
            if lockstep is None:  # decided at the first step: a self-paced env has timing, a plain sim has none
                lockstep = timing is None
            if timing is not None:
                counters["timed_ticks"] += 1
                if timing.get("overrun", False):
                    counters["overruns"] += 1
                    if len(self._overrun_steps) < 1000:
                        self._overrun_steps.append(steps)
                self._periods.append(float(timing["period"]))
                self._dump_periods.append(float(timing["period"]))
            if info.get("fell"):
                counters["falls"] += 1
                self.end_causes[f"fall:{info.get('fall_cause')}"] += 1
            elif info.get("safety_trigger") is not None:  # a fall that also tripped a limit counts once, as a fall
                counters["safety_triggers"] += 1
                self.end_causes[f"safety:{info['safety_trigger']}"] += 1
            velocity = info.get("velocity")
            if velocity is not None:
                self._velocity.append(float(velocity[0]))
                self._episode_velocity += float(velocity[0])
            truth = info.get("true_velocity")  # the twin's (a robot has none)
            if truth is not None:
                self._episode_true_velocity += float(truth[0])
                self._episode_true_steps += 1
            episode_return += float(reward) if stored else 0.0  # a rejected reward may be NaN
            episode_length += 1
            if steps % self.checkpoint_every == 0:
                self._writer.request(steps, self._checkpoint_state())
            if steps == model.learning_starts:
                self._status = "learning"
            if done:
                counters["episodes"] += 1
                self._episode_returns.append(episode_return)
                self._episode_lengths.append(episode_length)
                record = self._log_record(self._episode_velocity / max(episode_length, 1))
                if self._episode_true_steps:
                    record["onrobot/true_forward_velocity"] = self._episode_true_velocity / self._episode_true_steps
                self._writer.log(steps, record)
                episode_return, episode_length = 0.0, 0
                if steps < self.total_steps and not self._stop_requested and lockstep is False:
                    # after a fall the robot lies in damping anyway: every owed update; a standing one only for a lag
                    self._catch_up(standing=standing, lag=0 if not standing else self.catch_up_lag)
                if steps < self.total_steps and not self._stop_requested and learner.error is None:
                    obs = self._reset()
                last_return = None
            else:
                obs = next_obs
                last_return = time.perf_counter()
        if lockstep and not self._stop_requested:
            learner.wait_caught_up()
        elif lockstep is False and not self._stop_requested and counters["steps"] >= self.total_steps:
            self._catch_up(standing=standing, lag=0)  # the session is over: every owed update

    def _catch_up(self, standing: bool, lag: int) -> None:
        """Between two episodes (and at the session's end), let a learner that fell behind do the updates it owes,
        with the robot in damping, for at most ``catch_up`` seconds. Nothing happens unless more than ``lag``
        updates are owed. A robot that is still standing (the episode ran to its time limit) is first sat down
        under position control (``env.unwrapped.sit_down()``, the stand-up in reverse), never dropped; the next
        reset stands it up again. A stop request (Ctrl-C) or a learner error ends the wait.

        :param standing: the robot is standing (the episode ended at its time limit, or the session's last
            episode was still running)
        :param lag: owed updates that are tolerated without waiting
        """
        learner = self.learner
        assert learner is not None
        owed = learner.target() - learner.updates
        if self.catch_up <= 0 or owed <= lag:
            return
        env = self.env.unwrapped
        self._status = "catching up"
        start = time.monotonic()
        sit_down = getattr(env, "sit_down", None)
        if standing and callable(sit_down):
            reason = sit_down()
            if reason is not None:
                print(f"warning: sitting the robot down for the learner stopped early ({reason}); the motors are "
                      f"in damping", file=sys.stderr)
        keep_damping = getattr(env, "keep_damping", None)
        deadline = start + self.catch_up
        with keep_damping() if callable(keep_damping) else contextlib.nullcontext():
            while not self._stop_requested and learner.error is None and time.monotonic() < deadline:
                if learner.wait_caught_up(timeout=min(0.1, max(deadline - time.monotonic(), 0.0))):
                    break
        self.catch_ups += 1
        self.catch_up_seconds += time.monotonic() - start

    def _checkpoint_state(self) -> dict[str, Any]:
        return {
            "env_id": self.env_id, "counters": dict(self.counters), "elapsed": self.elapsed, "segment": self.segment,
            "utd_target": self.utd, "learning_starts": int(self.model.learning_starts),
            "episode_returns": list(self._episode_returns), "episode_lengths": list(self._episode_lengths),
        }

    @property
    def compiles(self) -> bool:
        """Whether the learner compiles the updates before its first one (while the robot collects the warm-up
        steps): with ``use_compile=True``, or ``"auto"`` when the session owes at least
        :data:`~sb3_crossq_loco.crossq.engine.COMPILE_AUTO_MIN_UPDATES` updates, or
        :data:`~sb3_crossq_loco.crossq.engine.COMPILE_AUTO_MIN_UPDATES_WARM` when torch's cache holds them (the
        rule of ``learn()``, for the learner's wrapper, ``Learner.cpp_wrapper``).
        """
        use_compile = self.model.use_compile
        if use_compile == "auto":
            owed = self.utd * (self.total_steps - max(self.counters["steps"], self.model.learning_starts))
            return owed >= auto_compile_threshold(self.model.engine, cpp_wrapper=Learner.cpp_wrapper)
        return bool(use_compile)

    def save_model(self, path: Path, steps: int) -> dict[str, Any]:
        """Save the model (SB3 zip with optimisers) while the learner is paused between two updates.

        :param path: the zip to write
        :param steps: the env steps of the checkpoint (saved as the model's ``num_timesteps``)
        :return: ``{"n_updates": ...}``, read under the same pause
        """
        lock = self.learner.model_lock if self.learner is not None else threading.Lock()
        with lock:
            bad = self.model.non_finite_parameters()
            if bad:  # the newest good checkpoint must never be pushed out by a poisoned one
                raise CheckpointError(f"refusing to checkpoint step {steps}: the model's weights hold non-finite "
                                      f"values ({', '.join(bad[:3])})")
            self.model.num_timesteps = int(steps)
            self.model.save(path)
            return {"n_updates": int(self.model._n_updates)}

    def _log_record(self, forward_velocity: float | None = None) -> dict[str, float]:
        """The session's figures for SB3's logger (read in the loop: cheap, no lock)."""
        counters = self.counters
        values: dict[str, float] = {f"onrobot/{name}": counters[name] for name in COUNTERS if name != "timed_ticks"}
        values["onrobot/overrun_fraction"] = counters["overruns"] / max(counters["timed_ticks"], 1)
        if self.learner is not None:
            values["onrobot/utd"] = self.learner.achieved_utd()
        values["onrobot/updates"] = int(self.model._n_updates)
        values["onrobot/catch_up_seconds"] = self.catch_up_seconds
        if self._dump_periods:
            values["onrobot/tick_period_mean"] = float(np.mean(self._dump_periods))
            values["onrobot/tick_period_max"] = float(np.max(self._dump_periods))
        if self._dump_work:
            values["onrobot/loop_work_max"] = float(np.max(self._dump_work))
        if forward_velocity is not None:
            values["onrobot/forward_velocity"] = forward_velocity
        values["onrobot/elapsed"] = self.elapsed
        if self._episode_returns:
            values["rollout/ep_rew_mean"] = float(np.mean(self._episode_returns))
            values["rollout/ep_len_mean"] = float(np.mean(self._episode_lengths))
        self._dump_periods.clear()
        self._dump_work.clear()
        return values

    def _dump_logs(self, values: dict[str, float], steps: int) -> None:
        """Write figures and CrossQ's training statistics through SB3's logger (pauses the learner between two
        updates: it records to the same logger; so it runs on the writer thread, never in the loop).
        """
        lock = self.learner.model_lock if self.learner is not None else threading.Lock()
        with lock:
            for key, value in values.items():
                self.logger.record(key, value)
            self.model._record_train_stats()
            self.logger.dump(steps)

    def _shutdown(self, error: BaseException | None) -> dict[str, Any]:
        """Damp the robot, stop the learner, write the last checkpoint, close the env; return the summary."""
        self._status = "stopping"
        damp = getattr(self.env.unwrapped, "damp", None)
        if callable(damp):
            try:
                damp()
            except Exception as damp_error:  # never skip saving because the robot link is gone
                print(f"warning: damping failed: {damp_error}", file=sys.stderr)
        if self.learner is not None:
            self.learner.stop()
        writer = self._writer
        checkpoint_error: BaseException | None = None
        if writer is not None:
            try:
                if (self.counters["steps"] > self.last_checkpoint_step or writer.pending()
                        or int(self.model._n_updates) > self.last_checkpoint_updates):
                    writer.request(self.counters["steps"], self._checkpoint_state())
                writer.close()
                if writer.error is not None:
                    raise writer.error
            except BaseException as raised:
                checkpoint_error = raised
                print(f"error: the last checkpoint could not be written: {raised}", file=sys.stderr)
        try:
            self._dump_logs(self._log_record(), self.counters["steps"])
        except Exception as dump_error:
            print(f"warning: logging failed at shutdown: {dump_error}", file=sys.stderr)
        final_model = None
        if checkpoint_error is None and self.last_checkpoint_step == self.counters["steps"] and self.counters["steps"]:
            latest = self.checkpoints.complete()[-1]
            final_model = self.log_dir / f"{self.env_id}.zip"
            data = (latest / "model.zip").read_bytes()
            atomic_write(final_model, lambda f: f.write(data))
        try:
            self.env.close()
        except Exception as close_error:
            print(f"warning: closing the env failed: {close_error}", file=sys.stderr)
        summary = self._summary(error, checkpoint_error, final_model)
        atomic_write(self.log_dir / "summary.json", lambda f: f.write(json.dumps(summary, indent=1).encode()))
        self.logger.close()
        if error is None and checkpoint_error is not None:
            raise checkpoint_error
        return summary

    def _summary(self, error: BaseException | None, checkpoint_error: BaseException | None,
                 final_model: Path | None) -> dict[str, Any]:
        periods = np.array(self._periods) if self._periods else None
        work = np.array(self._work) if self._work else None
        counters = self.counters
        learner = self.learner
        summary: dict[str, Any] = {
            "env_id": self.env_id, "log_dir": str(self.log_dir), **counters,
            "stopped": self._stop_reason or "completed",
            "error": None if error is None else f"{type(error).__name__}: {error}",
            "elapsed": self.elapsed,
            "updates": int(self.model._n_updates),
            "learning_starts": int(self.model.learning_starts),
            "utd_target": self.utd,
            # after the learner stopped: with the update that was running when the loop ended
            "utd": learner.achieved_utd() if learner is not None else None,
            "update_seconds_mean": (learner.update_time / max(learner.updates_this_segment(), 1)
                                    if learner is not None else None),
            "compiled": bool(self.model.engine.compiled),
            "compile_seconds": learner.compile_seconds if learner is not None else 0.0,
            "overrun_fraction": counters["overruns"] / counters["timed_ticks"] if counters["timed_ticks"] else None,
            "overrun_steps": self._overrun_steps,
            "last_checkpoint_step": self.last_checkpoint_step,
            "checkpoint_write_seconds": self.checkpoints.last_write_seconds,
            "checkpoint_bytes": self.checkpoints.last_size_bytes,
            "checkpoint_error": None if checkpoint_error is None else str(checkpoint_error),
            "final_model": None if final_model is None else str(final_model),
            "skipped_updates": int(self.model.skipped_updates),
            "end_causes": dict(self.end_causes),
            "resumed_from": None if self.resumed_from is None else {
                "step": self.resumed_from.step, "path": str(self.resumed_from.path),
                "counters": self.resumed_from.state["counters"], "passed_over": self.passed_over,
                "steps_lost": (max(p["step"] for p in self.passed_over) - self.resumed_from.step
                               if self.passed_over else 0)},
            "init_from": self._init_from_record,
            "loop_reniced": self.loop_reniced,
            "catch_ups": self.catch_ups,
            "catch_up_seconds": self.catch_up_seconds,
        }
        if periods is not None:
            summary["tick_period"] = {"mean": float(periods.mean()), "std": float(periods.std()),
                                      "p50": float(np.percentile(periods, 50)),
                                      "p99": float(np.percentile(periods, 99)), "max": float(periods.max())}
        if work is not None:
            summary["loop_work"] = {"mean": float(work.mean()), "p99": float(np.percentile(work, 99)),
                                    "max": float(work.max())}
        return summary


class _CheckpointWriter(threading.Thread):
    """Writes the checkpoints and the log dumps a session requests, off the control loop; checkpoint requests made
    while it writes are merged into the newest (the buffer rows are read at write time, from the last written
    chunk on).
    """

    def __init__(self, session: OnRobotSession) -> None:
        super().__init__(name="checkpoint-writer", daemon=True)
        self.session = session
        self._cond = threading.Condition()
        self._request: tuple[int, dict[str, Any]] | None = None
        self._logs: list[tuple[int, dict[str, float]]] = []
        self._busy = False
        self._closing = False
        self.error: BaseException | None = None

    def request(self, step: int, state: dict[str, Any]) -> None:
        """Ask for a checkpoint of ``step`` transitions (returns at once)."""
        with self._cond:
            self._request = (step, state)
            self._cond.notify_all()

    def log(self, steps: int, values: dict[str, float]) -> None:
        """Ask for a log dump of ``values`` at ``steps`` (returns at once)."""
        with self._cond:
            self._logs.append((steps, values))
            self._cond.notify_all()

    def pending(self) -> bool:
        """Whether a requested checkpoint is not written yet."""
        with self._cond:
            return self._request is not None or self._busy

    def close(self, timeout: float = 120.0) -> None:
        """Write what is pending, then stop the thread."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self.is_alive():
            self.join(timeout)
        elif self._request is not None:  # never started (an error before the loop)
            self._write(*self._request)

    def run(self) -> None:
        """The thread's loop (do not call: use :meth:`start`)."""
        while True:
            with self._cond:
                while self._request is None and not self._logs and not self._closing:
                    self._cond.wait()
                if self._request is None and not self._logs:
                    return
                logs, self._logs = self._logs, []
                request, self._request = self._request, None
                self._busy = True
            try:
                for steps, values in logs:
                    self.session._dump_logs(values, steps)
                if request is not None:
                    self._write(*request)
            except BaseException as error:
                self.error = error
                return
            finally:
                with self._cond:
                    self._busy = False

    def _write(self, step: int, state: dict[str, Any]) -> None:
        session = self.session
        buffer: ThreadSafeReplayBuffer = session.model.replay_buffer  # type: ignore[assignment]
        first = session.checkpoints.buffered_until
        transitions = int(state["counters"]["transitions"])
        rows = buffer.rows(first, transitions)
        checkpoint = session.checkpoints.write(step, rows, buffer.buffer_size, state,
                                               lambda path: session.save_model(path, step), transitions=transitions)
        session.last_checkpoint_updates = int(checkpoint.state["n_updates"])
        session.last_checkpoint_step = step


def _finite_transition(obs: np.ndarray, next_obs: np.ndarray, reward: float) -> bool:
    """Whether a transition's observations and reward are all finite."""
    return bool(np.isfinite(obs).all() and np.isfinite(next_obs).all() and math.isfinite(float(reward)))


def _summary_text(summary: dict[str, Any]) -> str:
    period = summary.get("tick_period") or {}
    lines = [
        f"session {summary['stopped']}: {summary['steps']} steps, {summary['episodes']} episodes, "
        f"{summary['falls']} falls, {summary['safety_triggers']} safety triggers, "
        f"{summary['interventions']} interventions in {summary['elapsed']:.0f} s",
        f"updates {summary['updates']} (UTD {summary['utd'] or 0:.3f}, target {summary['utd_target']:g}); "
        f"overruns {summary['overruns']} of {summary['timed_ticks']} ticks",
    ]
    if summary.get("rejected_transitions") or summary.get("skipped_updates"):
        lines.append(f"not learned from: {summary['rejected_transitions']} transitions with non-finite or invalid "
                     f"readings; {summary['skipped_updates']} updates refused (non-finite loss or gradient)")
    if summary.get("catch_ups"):
        lines.append(f"the learner fell behind: {summary['catch_ups']} waits for it between episodes, "
                     f"{summary['catch_up_seconds']:.1f} s in all ({summary['update_seconds_mean'] * 1e3:.1f} ms "
                     f"per update against a {1e3 / C.CONTROL_FREQUENCY:.0f} ms tick)")
    if period:
        lines.append(f"tick period mean {period['mean'] * 1e3:.2f} ms, p99 {period['p99'] * 1e3:.2f} ms, "
                     f"max {period['max'] * 1e3:.2f} ms")
    lines.append(f"last checkpoint at step {summary['last_checkpoint_step']} in {summary['log_dir']}/checkpoints"
                 + (f"; model {summary['final_model']}" if summary["final_model"] else ""))
    return "\n".join(lines)


def _session_buffer(crossq_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The session's replay buffer, thread-safe: the augmentations of the one asked for (``MirrorReplayBuffer``,
    ``CommandRelabelingReplayBuffer``) carried over to a :class:`ThreadSafeReplayBuffer`.

    :param crossq_kwargs: the CrossQ keywords of the session
    :return: ``replay_buffer_class`` and ``replay_buffer_kwargs``
    :raises ValueError: for a buffer class that is not one of this package's augmenting buffers
    """
    given = crossq_kwargs.get("replay_buffer_class")
    buffer_kwargs = dict(crossq_kwargs.get("replay_buffer_kwargs") or {})
    if given is not None and given is not ThreadSafeReplayBuffer:
        if not (isinstance(given, type) and issubclass(given, (AugmentedReplayBuffer, TensorReplayBuffer))):
            raise ValueError(f"an on-robot session keeps its transitions in its own thread-safe buffer, which mirrors "
                             f"and relabels as AugmentedReplayBuffer does; replay_buffer_class={given} cannot be one")
        for name in ("mirror", "command_relabeling"):
            value = keyword_default(given, name, buffer_kwargs)
            if value is not None:
                buffer_kwargs[name] = value
    return {"replay_buffer_class": ThreadSafeReplayBuffer, "replay_buffer_kwargs": buffer_kwargs}
