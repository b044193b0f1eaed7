"""The three tasks: their velocity commands, their task reward, and the omnidirectional curriculum."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym import rewards

#: Task names accepted by the envs, with the names used in the env ids.
TASK_IDS = {"track_x": "TrackX", "max_x": "MaxX", "track_xy": "TrackXY"}


class OmniCurriculum:
    """The paper's omnidirectional curriculum (appendix).

    Directions on the circle are split into a left half (v_y >= 0) and a right half (v_y <= 0), each
    into ``bins_per_half`` bins numbered from backward (bin 0, next to 180 deg) to forward. Training
    starts with the backward bin of each half open. An episode picks a half at random, an open bin of
    it at random, and a direction uniformly inside the bin; when an episode in a half's newest bin
    reaches ``success_fraction`` of the commanded speed (its velocity along the command, averaged over
    a sliding window of ``CURRICULUM_WINDOW_S``, gets there at some point; episodes of at least
    ``min_steps``), the next bin towards forward opens.

    :param bins_per_half: number of bins in each half circle.
    :param success_fraction: fraction of the commanded speed an episode must reach (0.95 in the paper).
    :param speed: the commanded speed (m/s).
    :param min_steps: shortest episode that may open a bin (a fall after a lucky lunge may not).
    """

    def __init__(self, bins_per_half: int = C.CURRICULUM_BINS_PER_HALF,
                 success_fraction: float = C.CURRICULUM_SUCCESS_FRACTION, speed: float = C.TARGET_VELOCITY,
                 min_steps: int = 80) -> None:
        if bins_per_half < 1 or not 0 < success_fraction <= 1 or speed <= 0:
            raise ValueError("curriculum needs bins_per_half >= 1, 0 < success_fraction <= 1 and speed > 0")
        self.bins_per_half, self.success_fraction = bins_per_half, success_fraction
        self.speed, self.min_steps = speed, min_steps
        self.open_bins = {"left": 1, "right": 1}
        self.last: tuple[str, int] | None = None

    def bin_range(self, half: str, index: int) -> tuple[float, float]:
        """:return: the (low, high) direction angles of a bin (rad, from +x, counter-clockwise)."""
        width = math.pi / self.bins_per_half
        if half == "left":
            return math.pi - (index + 1) * width, math.pi - index * width
        return -math.pi + index * width, -math.pi + (index + 1) * width

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """:param rng: the env's generator. :return: a command (v_x, v_y) from an open bin."""
        half = "left" if rng.random() < 0.5 else "right"
        index = int(rng.integers(self.open_bins[half]))
        low, high = self.bin_range(half, index)
        angle = rng.uniform(low, high)
        self.last = (half, index)
        return self.speed * np.array([math.cos(angle), math.sin(angle)])

    def update(self, speed_along: float, steps: int) -> bool:
        """Report the last sampled episode's result.

        :param speed_along: the episode's best sliding-window mean velocity along the command (m/s).
        :param steps: the episode's length.
        :return: whether a new bin opened.
        """
        if self.last is None:
            return False
        half, index = self.last
        self.last = None
        frontier = self.open_bins[half] - 1
        if (index == frontier and steps >= self.min_steps and self.open_bins[half] < self.bins_per_half
                and speed_along >= self.success_fraction * self.speed):
            self.open_bins[half] += 1
            return True
        return False


class Task:
    """A locomotion task: what is commanded and how it is rewarded.

    :param name: ``"track_x"``, ``"max_x"`` or ``"track_xy"``.
    :param target_velocity: v-bar (m/s): TrackX's target and MaxX's normaliser.
    :param command_range: TrackXY's range of v_x and v_y (m/s).
    :param curriculum: TrackXY only: use :class:`OmniCurriculum` to draw the commands.
    :param curriculum_kwargs: keywords of :class:`OmniCurriculum`.
    :param yaw_coefficient: c_yaw; None takes the task's figure from the constants.
    """

    def __init__(self, name: str, target_velocity: float = C.TARGET_VELOCITY,
                 command_range: tuple[float, float] = C.OMNI_VELOCITY_RANGE, curriculum: bool = False,
                 curriculum_kwargs: dict[str, Any] | None = None, yaw_coefficient: float | None = None) -> None:
        if name not in TASK_IDS:
            raise ValueError(f"unknown task {name!r}; choose one of {sorted(TASK_IDS)}")
        if not target_velocity > 0:
            raise ValueError(f"target_velocity must be positive, got {target_velocity}")
        if curriculum and name != "track_xy":
            raise ValueError("curriculum=True is only defined for the track_xy task")
        low, high = command_range
        if not low <= high:
            raise ValueError(f"command_range must be (low, high) with low <= high, got {command_range}")
        self.name, self.target_velocity, self.command_range = name, float(target_velocity), (low, high)
        self.curriculum = OmniCurriculum(**(curriculum_kwargs or {})) if curriculum else None
        self.yaw_coefficient = C.REWARD_YAW[name] if yaw_coefficient is None else float(yaw_coefficient)

    def sample_command(self, rng: np.random.Generator, command: Any = None) -> np.ndarray:
        """The episode's command (v_x, v_y), body frame.

        :param rng: the env's generator.
        :param command: a command to use instead (``reset(options={"command": ...})``; TrackXY only).
        :return: the command (m/s).
        """
        if command is not None:
            if self.name != "track_xy":
                raise ValueError(f"task {self.name} takes no command option (only track_xy does)")
            value = np.asarray(command, dtype=float)
            if value.shape != (2,) or not np.all(np.isfinite(value)):
                raise ValueError(f"command must be two finite numbers (v_x, v_y), got {command!r}")
            if self.curriculum is not None:
                self.curriculum.last = None  # an evaluation command does not move the curriculum
            return value
        if self.name == "track_x":
            return np.array([self.target_velocity, 0.0])
        if self.name == "max_x":
            return np.zeros(2)  # no target: the faster the better
        if self.curriculum is not None:
            return self.curriculum.sample(rng)
        return rng.uniform(*self.command_range, size=2)

    def task_reward(self, vx: float, vy: float, command: np.ndarray) -> float:
        """r_task for the body-frame velocity (vx, vy) under ``command``."""
        if self.name == "track_x":
            return rewards.track_velocity(vx, self.target_velocity)
        if self.name == "max_x":
            return rewards.max_velocity(vx, vy, self.target_velocity)
        return rewards.track_xy_velocity(vx, vy, command, self.target_velocity)

    def end_episode(self, peak_speed_along: float, steps: int) -> None:
        """Tell the curriculum how the episode went (a no-op without one).

        :param peak_speed_along: the episode's best sliding-window mean (``CURRICULUM_WINDOW_S``) of the
            velocity along the command (m/s; ``-inf`` if the episode was shorter than the window).
        :param steps: the episode's length.
        """
        if self.curriculum is None or steps == 0:
            return
        self.curriculum.update(peak_speed_along, steps)
