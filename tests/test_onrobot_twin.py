"""An on-robot session against the digital twin, over DDS on the loopback interface (CYCLONEDDS_URI is pinned to
``cyclonedds-loopback.xml`` by conftest before any participant exists; the twin subprocess inherits it)."""

import json

import pytest

pytest.importorskip("cyclonedds")
twin = pytest.importorskip("honeybadger_gym.twin")

from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession  # noqa: E402

ENV_ID = "HoneyBadger-Real-TrackX-CPG-v0"


def test_1000_steps_over_dds_never_miss_a_tick_and_keep_the_update_to_data_ratio(tmp_path, dds_domain):
    """The issue's figures: 1,000 steps through the real env and the twin with the config's networks
    (256 x 256, batch 128), fewer than 1% overrun ticks and an achieved UTD of at least 0.95. The stand-up after
    each reset is shortened to 0.5 s (the robot's is 1.5 s): the test is quicker, and the learner has less time
    to catch up during resets than on the robot."""
    with twin.running_twin(dds_domain, pose="crouch"):
        session = OnRobotSession(ENV_ID, log_dir=tmp_path / "twin", total_steps=1000,
                                 env_kwargs={"transport_kwargs": {"domain_id": dds_domain}, "operator": "auto",
                                             "stand_up_duration": 0.5, "settle_duration": 0.1},
                                 hyperparams={"learning_starts": 200}, checkpoint_every=500, console="none",
                                 log_formats=("csv",), seed=0)
        summary = session.run()
    message = json.dumps(summary, indent=1)
    assert summary["steps"] == summary["timed_ticks"] == 1000, message
    assert summary["overruns"] / summary["timed_ticks"] < 0.01, message
    assert summary["utd"] >= 0.95, message
    assert abs(summary["tick_period"]["mean"] - 0.025) < 0.001, message
    assert summary["interventions"] >= 1  # the twin put the robot down at the start (and after each fall)
    assert summary["falls"] <= summary["episodes"]  # each fall ends an episode
    assert CheckpointManager(tmp_path / "twin" / "checkpoints").latest().step == 1000
