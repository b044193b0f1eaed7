"""The paper's reward table at its breakpoints, the commands of each task and the curriculum."""

import math

import numpy as np
import pytest

from honeybadger_gym import constants as C
from honeybadger_gym import rewards
from honeybadger_gym.tasks import OmniCurriculum, Task

VBAR = 0.5


@pytest.mark.parametrize("v, expected", [
    (-1.0, 0.0), (-VBAR, 0.0), (-0.25, 0.25), (0.0, 0.5), (0.25, 0.75), (VBAR, 1.0), (0.75, 1.0), (2 * VBAR, 1.0),
    (1.0 + 1e-9, 0.5), (1.25, 0.25), (3 * VBAR, 0.0), (1.75, -0.25), (4 * VBAR, 0.0), (5.0, 0.0),
])
def test_track_velocity_at_its_breakpoints(v, expected):
    assert rewards.track_velocity(v, VBAR) == pytest.approx(expected, abs=1e-8)


def test_track_velocity_needs_a_positive_target():
    with pytest.raises(ValueError):
        rewards.track_velocity(0.3, 0.0)


def test_max_velocity_and_track_xy():
    assert rewards.max_velocity(1.5, 0.0) == pytest.approx(3.0)
    assert rewards.max_velocity(1.0, -0.5) == pytest.approx(1.0)
    command = np.array([0.0, 0.4])  # walk left at 0.4 m/s
    assert rewards.track_xy_velocity(0.0, 0.4, command) == pytest.approx(1.0)
    assert rewards.track_xy_velocity(0.0, 0.0, command) == pytest.approx(0.5)  # as r_track: standing pays 0.5
    # drifting forward while walking left: penalised by the cross-track speed / v-bar
    assert rewards.track_xy_velocity(0.2, 0.4, command) == pytest.approx(1.0 - 0.2 / VBAR)
    # the same in any direction: rotate the whole picture by 135 deg
    c, s = math.cos(2.356), math.sin(2.356)
    rot = np.array([[c, -s], [s, c]])
    v = rot @ [0.2, 0.4]
    assert rewards.track_xy_velocity(v[0], v[1], rot @ command) == pytest.approx(1.0 - 0.2 / VBAR)
    assert rewards.track_xy_velocity(0.1, 0.0, np.zeros(2)) == pytest.approx(1 - 0.1 / VBAR)


def test_the_release_track_xy_term_pays_nothing_for_standing_and_falls_with_the_error_norm():
    command = np.array([-0.3, 0.4])  # 0.5 m/s back-left
    assert rewards.track_xy_error(-0.3, 0.4, command) == pytest.approx(1.0)
    assert rewards.track_xy_error(0.0, 0.0, command) == pytest.approx(0.0)  # the paper's term pays 0.5 here
    assert rewards.track_xy_error(-0.15, 0.2, command) == pytest.approx(0.5)  # halfway there: half the term
    assert rewards.track_xy_error(-0.3 + 0.1, 0.4, command) == pytest.approx(0.8)  # 0.1 m/s off in any direction
    assert rewards.track_xy_error(-0.3, 0.4 - 0.1, command) == pytest.approx(0.8)
    assert rewards.track_xy_error(0.3, -0.4, command) == 0.0  # never negative
    task = Task("track_xy", track_xy_reward="release")
    assert task.task_reward(0.0, 0.0, command) == 0.0
    assert Task("track_xy").task_reward(0.0, 0.0, command) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="track_xy_reward"):
        Task("track_xy", track_xy_reward="norm")
    with pytest.raises(ValueError, match="only defined for the track_xy task"):
        Task("track_x", track_xy_reward="release")


def test_penalties_and_the_clip():
    assert rewards.yaw_penalty(-2.0, 0.1) == pytest.approx(-0.2)
    assert rewards.upright_penalty(0.1, -0.2) == pytest.approx(-10 * 0.05)
    assert rewards.energy_penalty(np.full(12, 2.0)) == pytest.approx(-3e-4 * 48)
    assert rewards.total_reward({"task": 0.5, "yaw": -0.1}) == pytest.approx(0.4)
    assert rewards.total_reward({"task": 0.0, "yaw": -0.1}) == 0.0
    assert rewards.total_reward({"task": 0.5, "yaw": -0.1}, scale=10) == pytest.approx(4.0)


def test_task_commands():
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(Task("track_x").sample_command(rng), [0.5, 0.0])
    np.testing.assert_allclose(Task("track_x", target_velocity=0.8).sample_command(rng), [0.8, 0.0])
    np.testing.assert_allclose(Task("max_x").sample_command(rng), [0.0, 0.0])
    omni = Task("track_xy")
    commands = np.array([omni.sample_command(rng) for _ in range(2000)])
    assert commands.min() >= -0.5 and commands.max() <= 0.5
    assert commands.min() < -0.49 and commands.max() > 0.49  # uniform over the whole range
    np.testing.assert_allclose(omni.sample_command(rng, (0.1, -0.3)), [0.1, -0.3])
    with pytest.raises(ValueError, match="two finite numbers"):
        omni.sample_command(rng, (0.1, np.nan))
    with pytest.raises(ValueError, match="only track_xy"):
        Task("track_x").sample_command(rng, (0.1, 0.0))
    with pytest.raises(ValueError, match="unknown task"):
        Task("jump")
    with pytest.raises(ValueError, match="curriculum"):
        Task("track_x", curriculum=True)
    assert Task("track_xy").yaw_coefficient == C.REWARD_YAW["track_xy"]


def test_curriculum_starts_backward_and_opens_bins_towards_forward():
    cur = OmniCurriculum(bins_per_half=4, speed=0.5)
    rng = np.random.default_rng(0)
    for _ in range(200):
        c = cur.sample(rng)
        angle = math.atan2(c[1], c[0])
        assert abs(abs(angle) - math.pi) <= math.pi / 4 + 1e-9  # only the backward bins are open
        assert np.linalg.norm(c) == pytest.approx(0.5)
        cur.update(0.0, 400)  # failures open nothing
    assert cur.open_bins == {"left": 1, "right": 1}
    # a success in the left half's newest bin opens the next left bin, not a right one
    while True:
        cur.sample(rng)
        if cur.last[0] == "left":
            break
    assert cur.update(0.95 * 0.5, 400) is True
    assert cur.open_bins == {"left": 2, "right": 1}
    # short episodes and successes in an older bin open nothing
    cur.last = ("left", 1, 0.5)
    assert cur.update(0.5, 10) is False
    cur.last = ("left", 0, 0.5)
    assert cur.update(0.5, 400) is False
    low, high = cur.bin_range("left", 1)
    assert (low, high) == pytest.approx((math.pi / 2, 3 * math.pi / 4))
    assert cur.bin_range("right", 0) == pytest.approx((-math.pi, -3 * math.pi / 4))


def test_square_speed_sampling_draws_the_tasks_command_sizes_inside_the_open_bins():
    """``speed_sampling="square"``: directions stay in the open bins, and the command's size is that of a uniform
    point of the square [-0.5, 0.5]^2 along that direction (so its mean is 2/3 of the ray's length to the square's
    edge, the edge is never passed, and about a quarter of the commands are slower than half the ray)."""
    cur = OmniCurriculum(bins_per_half=4, speed=0.5, speed_sampling="square")
    assert cur.min_opening_speed == 0.25
    rng = np.random.default_rng(0)
    fractions = []
    for _ in range(4000):
        c = cur.sample(rng)
        angle = math.atan2(c[1], c[0])
        assert abs(abs(angle) - math.pi) <= math.pi / 4 + 1e-9
        assert np.all(np.abs(c) <= 0.5 + 1e-12)
        edge = 0.5 / max(abs(math.cos(angle)), abs(math.sin(angle)))
        fractions.append(np.linalg.norm(c) / edge)
        assert cur.last[2] == pytest.approx(np.linalg.norm(c))
        cur.last = None
    assert np.mean(fractions) == pytest.approx(2 / 3, abs=0.02)
    assert np.mean(np.array(fractions) < 0.5) == pytest.approx(0.25, abs=0.03)
    # an episode opens a bin by reaching 95 % of its own command, and only if that command is at least 0.25 m/s
    cur.last = ("left", 0, 0.2)
    assert cur.update(0.2, 400) is False
    cur.last = ("left", 0, 0.3)
    assert cur.update(0.29, 400) is True and cur.open_bins["left"] == 2
    with pytest.raises(ValueError, match="speed_sampling"):
        OmniCurriculum(speed_sampling="uniform")
    with pytest.raises(ValueError, match="min_opening_speed"):
        OmniCurriculum(speed=0.5, min_opening_speed=0.6)


def test_frontier_probability_gives_the_newest_bin_its_share_of_the_episodes():
    """With three bins open in each half, the newest gets 1/3 of a half's episodes by default and p + (1 - p) / 3
    with ``frontier_probability=p``; p = 1 trains only the newest bins."""
    def newest_share(p):
        cur = OmniCurriculum(bins_per_half=4, frontier_probability=p)
        cur.open_bins = {"left": 3, "right": 3}
        rng = np.random.default_rng(0)
        picks = []
        for _ in range(6000):
            cur.sample(rng)
            picks.append(cur.last[1] == 2)
        return np.mean(picks)

    assert newest_share(None) == pytest.approx(1 / 3, abs=0.02)
    assert newest_share(0.8) == pytest.approx(0.8 + 0.2 / 3, abs=0.02)
    assert newest_share(1.0) == 1.0
    with pytest.raises(ValueError, match="frontier_probability"):
        OmniCurriculum(frontier_probability=1.5)


def test_task_end_episode_feeds_the_curriculum_the_episodes_best_speed_along_the_command():
    task = Task("track_xy", curriculum=True)
    rng = np.random.default_rng(1)
    task.sample_command(rng)
    task.end_episode(-math.inf, 400)  # shorter than the window: nothing to judge
    assert sum(task.curriculum.open_bins.values()) == 2
    task.sample_command(rng)
    task.end_episode(0.96 * 0.5, 400)  # reached 96 % of the command
    assert sum(task.curriculum.open_bins.values()) == 3
    Task("track_x").end_episode(0.5, 400)  # no curriculum: a no-op
