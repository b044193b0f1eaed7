"""The three tasks: their velocity commands, their task reward, and the omnidirectional curriculum."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from honeybadger_gym import constants as C
from honeybadger_gym import rewards
from honeybadger_gym.validation import check_number, check_vector

#: Task names accepted by the envs, with the names used in the env ids.
TASK_IDS = {"track_x": "TrackX", "max_x": "MaxX", "track_xy": "TrackXY"}
#: How :class:`OmniCurriculum` sizes its commands: ``"fixed"`` (one speed) or ``"square"`` (the task's U(-v, v)^2).
CURRICULUM_SPEED_SAMPLING: tuple[str, ...] = ("fixed", "square")
#: TrackXY's task terms: the paper's r_track-xy, or the released experiments' velocity-error term.
TRACK_XY_REWARDS: tuple[str, ...] = ("paper", "release")


class OmniCurriculum:
    """The paper's omnidirectional curriculum (appendix).

    Directions on the circle are split into a left half (v_y >= 0) and a right half (v_y <= 0), each
    into ``bins_per_half`` bins numbered from backward (bin 0, next to 180 deg) to forward. Training
    starts with the backward bin of each half open. An episode picks a half at random, an open bin of
    it at random, and a direction uniformly inside the bin; when an episode in a half's newest bin
    reaches ``success_fraction`` of the commanded speed (its velocity along the command, averaged over
    a sliding window of ``CURRICULUM_WINDOW_S``, gets there at some point; episodes of at least
    ``min_steps``), the next bin towards forward opens.

    The paper does not say how fast the curriculum's commands are. ``speed_sampling="fixed"`` (the default)
    commands ``speed`` in every direction. ``"square"`` keeps the task's own draw of v_x and v_y, each from
    U(-speed, speed), for the command's size: the direction is uniform inside the bin, and its speed is that
    of a point drawn uniformly from the square along that direction, so slow commands come up as often as the
    square gives them. Then only an episode commanded at least ``min_opening_speed`` may open a bin (a slow
    command is reached by a shuffle).

    :param bins_per_half: number of bins in each half circle.
    :param success_fraction: fraction of the commanded speed an episode must reach (0.95 in the paper).
    :param speed: the commanded speed (m/s) with ``"fixed"``; with ``"square"`` the square's half side.
    :param min_steps: shortest episode that may open a bin (a fall after a lucky lunge may not).
    :param speed_sampling: one of :data:`CURRICULUM_SPEED_SAMPLING`: ``"fixed"`` or ``"square"`` (above).
    :param min_opening_speed: the slowest command whose episode may open a bin (m/s); None takes half of
        ``speed`` with ``"square"`` and 0 with ``"fixed"``.
    :param frontier_probability: None (the default) picks an open bin of the half uniformly. A number p
        picks the half's newest bin with probability p, else an open bin uniformly, so new directions get
        more of the episodes (the released experiments' curriculum trained its newest band in 4 of 5).
    """

    def __init__(self, bins_per_half: int = C.CURRICULUM_BINS_PER_HALF,
                 success_fraction: float = C.CURRICULUM_SUCCESS_FRACTION, speed: float = C.TARGET_VELOCITY,
                 min_steps: int = 80, speed_sampling: str = "fixed", min_opening_speed: float | None = None,
                 frontier_probability: float | None = None) -> None:
        if bins_per_half < 1 or not 0 < success_fraction <= 1 or speed <= 0:
            raise ValueError("curriculum needs bins_per_half >= 1, 0 < success_fraction <= 1 and speed > 0")
        if speed_sampling not in CURRICULUM_SPEED_SAMPLING:
            raise ValueError(f"unknown speed_sampling {speed_sampling!r}; "
                             f"choose one of {list(CURRICULUM_SPEED_SAMPLING)}")
        if min_opening_speed is None:
            min_opening_speed = 0.5 * speed if speed_sampling == "square" else 0.0
        if not 0 <= min_opening_speed <= speed:
            raise ValueError(f"min_opening_speed must lie in [0, speed] = [0, {speed}], got {min_opening_speed}")
        if frontier_probability is not None and not 0 <= frontier_probability <= 1:
            raise ValueError(f"frontier_probability must be None or in [0, 1], got {frontier_probability}")
        self.frontier_probability = frontier_probability
        self.bins_per_half, self.success_fraction = bins_per_half, success_fraction
        self.speed, self.min_steps = speed, min_steps
        self.speed_sampling, self.min_opening_speed = speed_sampling, float(min_opening_speed)
        self.open_bins = {"left": 1, "right": 1}
        #: the last sampled episode's (half, bin, commanded speed), until :meth:`update` reports it
        self.last: tuple[str, int, float] | None = None

    def bin_range(self, half: str, index: int) -> tuple[float, float]:
        """:return: the (low, high) direction angles of a bin (rad, from +x, counter-clockwise)."""
        width = math.pi / self.bins_per_half
        if half == "left":
            return math.pi - (index + 1) * width, math.pi - index * width
        return -math.pi + index * width, -math.pi + (index + 1) * width

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """:param rng: the env's generator. :return: a command (v_x, v_y) from an open bin."""
        half = "left" if rng.random() < 0.5 else "right"
        if self.frontier_probability is not None and rng.random() < self.frontier_probability:
            index = self.open_bins[half] - 1
        else:
            index = int(rng.integers(self.open_bins[half]))
        low, high = self.bin_range(half, index)
        angle = rng.uniform(low, high)
        direction = np.array([math.cos(angle), math.sin(angle)])
        speed = self.speed
        if self.speed_sampling == "square":
            # a uniform point of the square, given its direction: radius R(angle) sqrt(u), R where the ray leaves it
            speed = self.speed / float(np.max(np.abs(direction))) * math.sqrt(rng.random())
        self.last = (half, index, speed)
        return speed * direction

    def update(self, speed_along: float, steps: int) -> bool:
        """Report the last sampled episode's result.

        :param speed_along: the episode's best sliding-window mean velocity along the command (m/s).
        :param steps: the episode's length.
        :return: whether a new bin opened.
        """
        if self.last is None:
            return False
        half, index, speed = self.last
        self.last = None
        frontier = self.open_bins[half] - 1
        if (index == frontier and steps >= self.min_steps and self.open_bins[half] < self.bins_per_half
                and speed >= self.min_opening_speed and speed_along >= self.success_fraction * speed):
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
    :param track_xy_reward: TrackXY's task term, one of :data:`TRACK_XY_REWARDS`: ``"paper"`` (r_track-xy,
        :func:`~honeybadger_gym.rewards.track_xy_velocity`) or ``"release"`` (the released experiments'
        :func:`~honeybadger_gym.rewards.track_xy_error`).
    """

    def __init__(self, name: str, target_velocity: float = C.TARGET_VELOCITY,
                 command_range: tuple[float, float] = C.OMNI_VELOCITY_RANGE, curriculum: bool = False,
                 curriculum_kwargs: dict[str, Any] | None = None, yaw_coefficient: float | None = None,
                 track_xy_reward: str = "paper") -> None:
        if name not in TASK_IDS:
            raise ValueError(f"unknown task {name!r}; choose one of {sorted(TASK_IDS)}")
        if track_xy_reward not in TRACK_XY_REWARDS:
            raise ValueError(f"unknown track_xy_reward {track_xy_reward!r}; choose one of {list(TRACK_XY_REWARDS)}")
        if track_xy_reward != "paper" and name != "track_xy":
            raise ValueError(f"track_xy_reward={track_xy_reward!r} is only defined for the track_xy task")
        self.track_xy_reward = track_xy_reward
        target_velocity = check_number("target_velocity", target_velocity, 0.0, low_open=True, unit="m/s")
        if curriculum and name != "track_xy":
            raise ValueError("curriculum=True is only defined for the track_xy task")
        low, high = check_vector("command_range", command_range, 2, unit="m/s")
        if not low <= high:
            raise ValueError(f"command_range must be (low, high) with low <= high, got {command_range}")
        self.name, self.target_velocity, self.command_range = name, target_velocity, (low, high)
        self.curriculum = OmniCurriculum(**(curriculum_kwargs or {})) if curriculum else None
        self.yaw_coefficient = (C.REWARD_YAW[name] if yaw_coefficient is None
                                else check_number("yaw_coefficient", yaw_coefficient, 0.0))

    def command_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The (low, high) of v_x and of v_y a command may take while the policy runs.

        :return: TrackXY: the command range on both axes; TrackX: v-bar in
            :data:`~honeybadger_gym.constants.TRACK_X_COMMAND_RANGE`, v_y 0.
        :raises ValueError: for MaxX, which takes no command.
        """
        if self.name == "max_x":
            raise ValueError("the max_x task takes no velocity command (it runs as fast as it can)")
        if self.name == "track_x":
            return (float(C.TRACK_X_COMMAND_RANGE[0]), float(C.TRACK_X_COMMAND_RANGE[1])), (0.0, 0.0)
        return self.command_range, self.command_range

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
        if self.track_xy_reward == "release":
            return rewards.track_xy_error(vx, vy, command, self.target_velocity)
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
