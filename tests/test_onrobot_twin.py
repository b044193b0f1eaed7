"""An on-robot session against the digital twin, over DDS on the loopback interface (CYCLONEDDS_URI is pinned to
``cyclonedds-loopback.xml`` by conftest before any participant exists; the twin subprocess inherits it)."""

import json

import pytest
from helpers import sigkill_mid_run_and_resume

from honeybadger_gym import twin
from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession

pytestmark = pytest.mark.realtime  # wall-clock loops: a failure says how loaded the machine was

ENV_ID = "HoneyBadger-Real-TrackX-CPG-v0"


def test_1000_steps_over_dds_never_miss_a_tick_and_keep_the_update_to_data_ratio(tmp_path, dds_domain):
    """The issue's figures: 1,000 steps through the real env and the twin with the config's networks
    (256 x 256, batch 128), fewer than 1% overrun ticks and an achieved UTD of at least 0.95. The stand-up after
    each reset is shortened to 0.5 s (the robot's is 1.5 s), so the test is quicker. On a loaded machine an update
    can take longer than a tick (38 ms was seen in CI): the learner then falls behind within an episode and the
    session waits for it between episodes, with the robot in damping (``catch_up``), never inside one."""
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


def test_sigkill_against_the_twin_loses_at_most_one_checkpoint_interval(tmp_path, dds_domain):
    """The trainer, on the real env over DDS, killed with SIGKILL mid-run, then resumed against the same twin."""
    run_dir, every = tmp_path / "killed", 200
    with twin.running_twin(dds_domain, pose="crouch"):
        command = ["-m", "sb3_crossq_loco.onrobot", "train", "--env", ENV_ID, "--steps", "5000",
                   "--domain-id", str(dds_domain), "--operator", "auto", "--checkpoint-every", str(every),
                   "--log-dir", str(run_dir), "--console", "plain", "--status-every", "0.1", "--log-formats", "csv",
                   "--seed", "0", "--env-kwargs", "stand_up_duration:0.5", "settle_duration:0.1",
                   "-params", "learning_starts:100", "batch_size:32", "policy_kwargs:dict(net_arch=[64,64])"]
        checkpoint, resumed = sigkill_mid_run_and_resume(command, run_dir, every, tmp_path, 40)
        assert resumed.model._n_updates == checkpoint.state["n_updates"]
        summary = resumed.run()  # over DDS against the same twin: the run directory kept its domain id
    assert summary["steps"] == checkpoint.step + 40
    assert summary["interventions"] > checkpoint.state["counters"]["interventions"]  # a new session, a new reset
