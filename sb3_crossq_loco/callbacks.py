"""Callbacks for SB3's logger: the locomotion figures Gait in Eight reports, for any algorithm."""

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["LocomotionMetricsCallback"]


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
