"""Learning beside the control loop: a thread-safe replay buffer, an acting copy of the actor, the learner thread."""

from __future__ import annotations

import copy
import os
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from torch.torch_version import TorchVersion

from sb3_crossq_loco.callbacks import TargetEntropySchedule
from sb3_crossq_loco.crossq import AugmentedReplayBuffer, CrossQ, TensorReplayBuffer
from sb3_crossq_loco.crossq.policies import Actor

__all__ = ["ActingActor", "Learner", "ThreadSafeReplayBuffer", "renice_thread"]


def renice_thread(nice: int, absolute: bool = False) -> int | None:
    """Change the niceness of the calling thread only (Linux: ``setpriority`` on the thread id). Lowering it (a
    negative change: a higher priority) needs ``CAP_SYS_NICE`` or an ``RLIMIT_NICE`` allowance; without them
    nothing changes.

    :param nice: the change (or, with ``absolute``, the new value)
    :param absolute: set ``nice`` instead of adding it
    :return: the niceness before, or None if it could not be changed (not permitted, or not Linux)
    """
    if not hasattr(os, "setpriority") or not hasattr(threading, "get_native_id"):
        return None
    tid = threading.get_native_id()
    try:
        before = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, nice if absolute else before + nice)
    except OSError:
        return None
    return before


class ThreadSafeReplayBuffer(AugmentedReplayBuffer):
    """:class:`~sb3_crossq_loco.crossq.AugmentedReplayBuffer` (a :class:`~sb3_crossq_loco.crossq.TensorReplayBuffer`
    that mirrors and relabels only when asked) whose :meth:`add` and the gathering of a sample hold one lock, so the
    control loop can insert while the learner thread samples (an insert writes a row, then moves ``pos``; a sample
    reads ``pos``, then rows: unlocked, a sample could see a half-written row). Both hold the lock for microseconds;
    a batch is augmented after the lock is let go. Same arguments as
    :class:`~sb3_crossq_loco.crossq.AugmentedReplayBuffer`.

    :param args: positional arguments of :class:`~sb3_crossq_loco.crossq.AugmentedReplayBuffer`
    :param kwargs: keyword arguments of :class:`~sb3_crossq_loco.crossq.AugmentedReplayBuffer`
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state.pop("lock", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self.lock = threading.Lock()

    def add(self, *args: Any, **kwargs: Any) -> None:
        """:meth:`TensorReplayBuffer.add` under the buffer's lock.

        :param args: positional arguments of :meth:`TensorReplayBuffer.add`
        :param kwargs: keyword arguments of :meth:`TensorReplayBuffer.add`
        """
        with self.lock:
            super().add(*args, **kwargs)

    def _sample_rows(self, batch_size: int) -> th.Tensor:
        with self.lock:
            return super()._sample_rows(batch_size)

    @classmethod
    def adopt(cls, buffer: TensorReplayBuffer, **kwargs: Any) -> ThreadSafeReplayBuffer:
        """:meth:`AugmentedReplayBuffer.adopt`, with the lock.

        :param buffer: the buffer
        :param kwargs: as :meth:`AugmentedReplayBuffer.adopt`
        :return: the same buffer
        """
        adopted = super().adopt(buffer, **kwargs)
        adopted.lock = threading.Lock()
        return adopted  # type: ignore[return-value]

    def rows(self, start: int, stop: int) -> np.ndarray:
        """Copies of the stored rows of transitions ``start`` to ``stop`` (global transition indices, counted from
        the first insert; the ring position of transition ``g`` is ``g % buffer_size``).

        :param start: first transition
        :param stop: one past the last transition
        :return: float32 array ``(stop - start, row_dim)``
        """
        with self.lock:
            index = np.arange(start, stop) % self.buffer_size
            return self._storage[index, 0].copy()

    def restore(self, start: int, rows: np.ndarray) -> None:
        """Write rows of transitions ``start`` .. ``start + len(rows)`` back (the inverse of :meth:`rows`).

        :param start: global index of the first transition
        :param rows: float32 array ``(n, row_dim)``
        """
        if rows.ndim != 2 or rows.shape[1] != self._row_dim:
            raise ValueError(f"rows of shape {rows.shape} do not fit this buffer's rows of {self._row_dim} values")
        with self.lock:
            self._storage[np.arange(start, start + len(rows)) % self.buffer_size, 0] = rows

    def set_size(self, transitions: int) -> None:
        """Set ``pos`` and ``full`` as after ``transitions`` inserts.

        :param transitions: number of transitions inserted so far
        """
        with self.lock:
            self.pos = transitions % self.buffer_size
            self.full = transitions >= self.buffer_size


class ActingActor:
    """Copies of the actor that only the control loop runs (running normalisation statistics, sampled actions),
    refreshed from the learner's actor after its updates, so a forward pass never sees weights mid-update.

    Three copies, and the lock guards only which one is which (a few pointer assignments, never a torch op):
    the loop acts with the *front* copy; a refresh writes into a copy that is neither the front nor the one the
    loop is acting with, outside the lock, then makes it the front. So the learner never holds a lock the loop
    waits for while it copies (a niced learner thread descheduled inside the copy would otherwise stall the
    loop), and the loop never waits for more than the swap.

    Its exploration noise comes from a generator of its own (:attr:`generator`), not from torch's global one: the
    learner thread's compiler puts the global generator back as it found it around each trace, so draws from it
    while a compile runs would repeat. The sample is the actor's, ``tanh(mean + std * noise)``.

    :param actor: the learning actor (``model.actor``)
    :param seed: seed of the exploration noise (``None``: a fresh random one)
    """

    def __init__(self, actor: Actor, seed: int | None = None) -> None:
        self.generator = th.Generator(device=next(actor.parameters()).device)
        self.reseed(seed)
        self.source = actor
        self._src = [*actor.parameters(), *actor.buffers()]
        self.copies = [self._copy(actor) for _ in range(3)]
        self._tensors = {id(c): [*c.parameters(), *c.buffers()] for c in self.copies}
        self.front = self.copies[0]
        self._in_use: Actor | None = None
        self.lock = threading.Lock()
        self.syncs = 0

    @staticmethod
    def _copy(actor: Actor) -> Actor:
        params = actor._get_constructor_parameters()
        params["features_extractor"] = copy.deepcopy(params["features_extractor"])
        clone = Actor(**params).to(next(actor.parameters()).device)
        if actor.mirror is not None:  # a mirror-equivariant actor acts so on the robot too (not in the state dict)
            clone.set_mirror(tuple(t.clone() for t in actor.mirror))
        clone.load_state_dict(actor.state_dict())
        clone.set_training_mode(False)
        for param in clone.parameters():
            param.requires_grad_(False)
        return clone

    @property
    def actor(self) -> Actor:
        """The copy the loop acts with now."""
        return self.front

    def reseed(self, seed: int | None) -> None:
        """Seed the exploration noise.

        :param seed: the seed (``None``: a fresh random one)
        """
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))

    def sync(self) -> None:
        """Copy the learning actor's weights and normalisation statistics into a free copy and make it the front
        (one ``_foreach_copy_``, ~50 us, outside the lock).
        """
        with self.lock:
            target = next(c for c in self.copies if c is not self.front and c is not self._in_use)
        with th.no_grad():
            th._foreach_copy_(self._tensors[id(target)], self._src)
        with self.lock:
            self.front = target
        self.syncs += 1

    def act(self, obs: np.ndarray) -> np.ndarray:
        """A sampled action for one observation.

        :param obs: one observation
        :return: the action in [-1, 1] (the policy's scaled space), shape ``(action_dim,)``
        """
        with self.lock:
            actor = self._in_use = self.front
        try:
            with th.inference_mode():
                obs_tensor = th.as_tensor(obs, dtype=th.float32).reshape(1, -1)
                return actor(obs_tensor, generator=self.generator).numpy()[0]
        finally:
            with self.lock:
                self._in_use = None


class Learner(threading.Thread):
    """The learner thread: one CrossQ update (``model.train(1, batch_size)``) whenever the updates so far are
    below ``utd * (steps - learning_starts)``, else it waits for the control loop to count a step.

    The loop calls :meth:`step_done` after each insert. :attr:`model_lock` is held during each update: whoever
    reads or writes the model (logging, checkpoints) takes it, which pauses the learner between two updates.
    Updates are counted by the model (``model._n_updates``, saved with it), so the ratio survives a resume.

    :param model: the CrossQ model (its replay buffer is filled by the control loop)
    :param acting: the acting copy, refreshed after every update
    :param utd: update-to-data ratio: gradient updates per env step once learning has started
    :param learning_starts: env steps before the first update (at least one batch must be stored)
    :param batch_size: minibatch size of an update
    :param steps: env steps already collected (when resuming)
    :param nice: niceness added to the learner thread (Linux; ``0`` leaves it): a positive value makes the OS
        prefer the control loop (and the robot's other processes) whenever both want a CPU
    :param entropy_schedules: target-entropy schedules applied before each update, at the env steps collected so
        far (in an unpaced rehearsal, which runs in lock-step, that is the step the update belongs to, as in
        ``learn()``; a learner that fell behind the robot uses the robot's step)
    :param precompile: compile the updates when the thread starts, while the robot collects its warm-up steps
        (:meth:`~sb3_crossq_loco.crossq.engine.UpdateEngine.precompile`: on copies of the networks, so nothing
        waits for it; the seconds it took are in :attr:`compile_seconds`)
    """

    #: The wrapper the learner compiles its updates with (``UpdateEngine.cpp_wrapper``). The control loop runs in
    #: this process and must get the GIL within the session's switch interval. From torch 2.4 on, the C++ wrapper,
    #: as ``learn()``'s: its compiled call releases the GIL on entry (pytorch/pytorch#123897), and runs less Python
    #: per update than Python's wrapper, which releases it in every matrix product. Torch 2.3's C++ wrapper held it
    #: through the whole update; there the learner takes Python's.
    cpp_wrapper = TorchVersion(th.__version__) >= "2.4"

    def __init__(self, model: CrossQ, acting: ActingActor, utd: float, learning_starts: int, batch_size: int,
                 steps: int = 0, nice: int = 0,
                 entropy_schedules: Sequence[TargetEntropySchedule] = (), precompile: bool = False) -> None:
        super().__init__(name="crossq-learner", daemon=True)
        if utd <= 0:
            raise ValueError(f"the update-to-data ratio must be positive, got {utd}")
        self.model = model
        self.acting = acting
        self.utd = float(utd)
        self.learning_starts = max(int(learning_starts), 1)  # a sample needs one stored transition
        self.batch_size = int(batch_size)
        self.steps = int(steps)
        self.nice = int(nice)
        self.entropy_schedules = tuple(entropy_schedules)  # (the session checks the model tunes its entropy)
        self.model_lock = threading.Lock()
        self._cond = threading.Condition()
        self._stopping = False
        self.error: BaseException | None = None
        self.update_time = 0.0  # s spent in updates
        self.precompile = bool(precompile)
        engine = model.engine
        if engine.cpp_wrapper != self.cpp_wrapper:
            engine.cpp_wrapper = self.cpp_wrapper
            if engine.compiled:
                engine.configure(compile_now=True)
        self.compile_seconds = 0.0  # s spent compiling before the first update
        self._updates_at_start = int(model._n_updates)

    @property
    def updates(self) -> int:
        """Gradient updates so far (the model's counter)."""
        return int(self.model._n_updates)

    def updates_this_segment(self) -> int:
        """Gradient updates done by this thread (since the session started or resumed)."""
        return self.updates - self._updates_at_start

    def target(self, steps: int | None = None) -> int:
        """Updates owed after ``steps`` env steps: ``floor(utd * (steps - learning_starts))``, at least 0.

        :param steps: env steps (default: those counted so far)
        :return: the number of updates
        """
        steps = self.steps if steps is None else steps
        return max(0, int(self.utd * (steps - self.learning_starts) + 1e-9))

    def achieved_utd(self) -> float:
        """Achieved update-to-data ratio: ``updates / (steps - learning_starts)`` (0 before learning starts)."""
        learning_steps = self.steps - self.learning_starts
        return self.updates / learning_steps if learning_steps > 0 else 0.0

    def step_done(self, steps: int) -> None:
        """Count the env steps collected so far (called by the control loop after each insert).

        :param steps: env steps collected so far
        """
        self.steps = steps
        if self.target(steps) > self.updates:
            with self._cond:
                self._cond.notify_all()

    def wait_caught_up(self, timeout: float | None = None) -> bool:
        """Block until the updates owed so far are done (the unpaced, lock-step mode of a sim rehearsal).

        :param timeout: longest wait (s); ``None`` waits as long as it takes
        :return: whether the learner caught up
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self.updates < self.target() and not self._stopping and self.error is None:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return False
                self._cond.wait(remaining if remaining is not None else 0.1)
        return self.updates >= self.target()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop after the current update and wait for the thread.

        :param timeout: longest wait for the thread (s)
        """
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self.is_alive():
            self.join(timeout)

    def run(self) -> None:
        """The thread's loop (do not call: use :meth:`start`)."""
        th.set_num_threads(1)
        if self.nice:
            renice_thread(self.nice)
        model = self.model
        try:
            if self.precompile:
                # a stop asked meanwhile starts no further compile (each takes seconds, the first tens)
                self.compile_seconds = model.engine.precompile(self.batch_size, should_stop=lambda: self._stopping)
            while True:
                with self._cond:
                    while not self._stopping and self.updates >= self.target():
                        self._cond.wait(0.1)
                    if self._stopping:
                        return
                start = time.perf_counter()
                with self.model_lock:
                    for schedule in self.entropy_schedules:
                        schedule.apply(model, self.steps)
                    model.train(gradient_steps=1, batch_size=self.batch_size)
                self.update_time += time.perf_counter() - start
                self.acting.sync()
                with self._cond:
                    self._cond.notify_all()
        except BaseException as error:  # reported to the control loop, which stops the session safely
            self.error = error
            with self._cond:
                self._cond.notify_all()
