"""Callbacks for SB3's ``learn``: the locomotion figures Gait in Eight reports, for any algorithm, and a schedule of
the target entropy of SAC-style algorithms (CrossQ, SAC).
"""

import math
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["LocomotionMetricsCallback", "TargetEntropySchedule"]


class LocomotionMetricsCallback(BaseCallback):
    """Log the locomotion figures of "Gait in Eight" (Bohlinger, Kinzel et al., 2025)
    from the envs' ``info`` dicts through SB3's logger, for any SB3 algorithm and any number of envs::

        model.learn(20_000, callback=LocomotionMetricsCallback())

    Logged every time the algorithm dumps its logs (and so into its CSV, stdout or tensorboard output):

    - ``locomotion/falls``: falls so far in training (cumulative, steps with ``info["fell"]`` true);
    - ``locomotion/safety_triggers``: safety triggers so far that were not falls (cumulative,
      ``info["safety_trigger"]`` not None; on the robot a tilt beyond both limits is a fall, counted once);
    - ``locomotion/episodes``: episodes finished so far (cumulative);
    - ``locomotion/forward_velocity``: mean of ``info["velocity"][0]`` (m/s, body frame);
    - ``locomotion/tracking_error``: mean of ``|info["velocity"][:2] - info["command"]|`` (Euclidean norm, m/s);
      not logged for the MaxX tasks, which have no velocity target;
    - ``locomotion/action_rate``: mean of ``info["action_rate"]``, the squared action-rate norm
      ``||a_t - a_{t-1}||^2``;
    - ``locomotion/curriculum_left``, ``locomotion/curriculum_right``: the open bins of the omnidirectional
      curriculum's two half circles (``info["curriculum_open_bins"]``, latest value of the first env that has it).

    The means are over the env steps (of all envs) since the last log dump: for an on-policy algorithm that is
    the rollout, for an off-policy one the steps since the previous dump (every ``log_interval`` episodes).
    A figure whose key is missing from ``info`` is skipped. The cumulative counts are also kept as attributes
    (:attr:`falls`, :attr:`safety_triggers`, :attr:`episodes`).

    :param track_velocity: Whether to log the tracking error; ``None`` (default): unless the training env's id
        contains ``"MaxX"``
    :param verbose: Verbosity level: 0 none, 1 a line per fall
    """

    def __init__(self, track_velocity: bool | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.track_velocity = track_velocity
        self.falls = 0
        self.safety_triggers = 0
        self.episodes = 0

    def _on_training_start(self) -> None:
        if self.track_velocity is None:
            self.track_velocity = "MaxX" not in self._env_id()

    def _env_id(self) -> str:
        """The training env's id (``""`` if unknown)."""
        try:
            spec = self.training_env.get_attr("spec", indices=[0])[0]
        except (AttributeError, IndexError):
            return ""
        return "" if spec is None else str(spec.id)

    def _on_step(self) -> bool:
        infos: list[dict[str, Any]] = self.locals.get("infos", [])
        dones = self.locals.get("dones")
        record_mean = self.logger.record_mean
        bins = None
        for info in infos:
            if info.get("fell", False):
                self.falls += 1
                if self.verbose:
                    print(f"fall at step {self.num_timesteps} ({info.get('fall_cause')})")
            elif info.get("safety_trigger") is not None:
                self.safety_triggers += 1
            velocity = info.get("velocity")
            if velocity is not None:
                record_mean("locomotion/forward_velocity", float(velocity[0]))
                command = info.get("command")
                if self.track_velocity and command is not None:
                    error = np.asarray(velocity[:2], dtype=float) - np.asarray(command, dtype=float)
                    record_mean("locomotion/tracking_error", float(np.hypot(error[0], error[1])))
            if "action_rate" in info:
                record_mean("locomotion/action_rate", float(info["action_rate"]))
            if bins is None:
                bins = info.get("curriculum_open_bins")
        if bins is not None:
            self.logger.record("locomotion/curriculum_left", int(bins[0]))
            self.logger.record("locomotion/curriculum_right", int(bins[1]))
        if dones is not None:
            self.episodes += int(np.sum(dones))
        self.logger.record("locomotion/falls", self.falls)
        self.logger.record("locomotion/safety_triggers", self.safety_triggers)
        self.logger.record("locomotion/episodes", self.episodes)
        return True


class TargetEntropySchedule(BaseCallback):
    """Move the target entropy of an automatically tuned entropy coefficient (``model.target_entropy`` of CrossQ,
    sb3-contrib's CrossQ or SB3's SAC, with ``ent_coef="auto"``) linearly from ``start`` to ``end`` between the env
    steps ``start_step`` and ``end_step``; before ``start_step`` it is ``start``, after ``end_step`` it is ``end``::

        model = CrossQ("MlpPolicy", env, target_entropy=-6.0)
        model.learn(20_000, callback=TargetEntropySchedule(start=-6.0, end=-24.0, start_step=10_000, end_step=20_000))

    Lowering the target late in training lets the policy settle on sharper actions once it has found its gait (on
    MaxX-JTP: results/notebook.md). The value is set after every env step, from the model's step count, so the
    updates that follow that step use it (as a change of ``target_entropy`` before each ``train`` call would).
    It depends only on the step count: a resumed run (``reset_num_timesteps=False``) or an on-robot session
    (:class:`sb3_crossq_loco.onrobot.OnRobotSession`, which has no callbacks and calls :meth:`apply` from its
    learner) continues the same schedule. In an rl_zoo3 config::

        callback:
          - sb3_crossq_loco.callbacks.TargetEntropySchedule:
              start: -6.0
              end: -24.0
              start_step: 10000
              end_step: 20000

    Logged: ``train/target_entropy`` (its value at the last step before the log dump).

    :param start: target entropy up to ``start_step`` (the model's ``target_entropy`` is replaced from the first
        step, so give the one it was built with to leave the early training as it was)
    :param end: target entropy from ``end_step`` on
    :param start_step: env step (the model's ``num_timesteps``) where the change begins
    :param end_step: env step where it ends (greater than ``start_step``)
    :param verbose: Verbosity level: 0 none, 1 a line when the change begins and ends
    :raises ValueError: for a non-finite entropy, a negative ``start_step`` or ``end_step <= start_step``; at the
        start of training, for a model without an automatically tuned entropy coefficient
    """

    def __init__(self, start: float, end: float, start_step: int, end_step: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if not (math.isfinite(start) and math.isfinite(end)):
            raise ValueError(f"the target entropies must be finite, got start={start} and end={end}")
        if start_step < 0 or end_step <= start_step:
            raise ValueError(f"need 0 <= start_step < end_step, got start_step={start_step} and end_step={end_step}")
        self.start = float(start)
        self.end = float(end)
        self.start_step = int(start_step)
        self.end_step = int(end_step)
        self._phase = -1

    def value(self, step: int) -> float:
        """The target entropy at env step ``step``.

        :param step: env steps so far
        :return: ``start + f * (end - start)`` with ``f = clip((step - start_step) / (end_step - start_step), 0, 1)``
        """
        fraction = min(max((step - self.start_step) / (self.end_step - self.start_step), 0.0), 1.0)
        return self.start + fraction * (self.end - self.start)

    @staticmethod
    def check_model(model: BaseAlgorithm) -> None:
        """Check that ``model`` tunes its entropy coefficient towards a ``target_entropy``.

        :param model: the algorithm
        :raises ValueError: if it has no ``target_entropy`` or a fixed entropy coefficient
        """
        if not hasattr(model, "target_entropy"):
            raise ValueError(f"TargetEntropySchedule needs an algorithm with a target entropy (SAC, CrossQ), not "
                             f"{type(model).__name__}")
        if getattr(model, "ent_coef_optimizer", None) is None:
            raise ValueError(f"TargetEntropySchedule has no effect with a fixed entropy coefficient (ent_coef="
                             f"{getattr(model, 'ent_coef', None)!r}); use ent_coef='auto'")

    def apply(self, model: BaseAlgorithm, step: int) -> float:
        """Set ``model.target_entropy`` to its value at env step ``step``.

        :param model: the algorithm
        :param step: env steps so far
        :return: the value set
        """
        model.target_entropy = value = self.value(step)  # type: ignore[attr-defined]
        return value

    def _on_training_start(self) -> None:
        self.check_model(self.model)
        self.apply(self.model, self.model.num_timesteps)

    def _on_step(self) -> bool:
        value = self.apply(self.model, self.num_timesteps)
        self.logger.record("train/target_entropy", value)
        if self.verbose:
            phase = int(self.num_timesteps > self.start_step) + int(self.num_timesteps >= self.end_step)
            if phase > self._phase and phase > 0:
                what = f"moves from {self.start} to {self.end}" if phase == 1 else f"has reached {self.end}"
                print(f"step {self.num_timesteps}: the target entropy {what}")
            self._phase = phase
        return True
