"""Running what was learned: live commands in both envs, the command sources, the play command, the export.

The twin tests drive the real env over DDS: a scripted ``/cmd_vel`` publisher steers the policy, and Ctrl-C must leave
the twin in damping. The export must act as ``model.predict(obs, deterministic=True)`` does, and ``play`` must run an
ONNX policy in a process where torch cannot be imported.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import honeybadger_gym  # noqa: F401
from honeybadger_gym import constants as C
from honeybadger_gym import rewards
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.export import check_export, export_policy, observations_of
from sb3_crossq_loco.onnx_policy import OnnxPolicy
from sb3_crossq_loco.onrobot.commands import CmdVelCommands, FileCommands, KeyboardCommands, make_commands
from sb3_crossq_loco.onrobot.play import RECORD_COLUMNS, PolicyPlayer

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A small CrossQ that has learned for 300 steps on TrackXY-CPG (its running statistics moved), and a TrackX-JTP
    one with the symmetric actor, each exported to ONNX."""
    out = tmp_path_factory.mktemp("export")
    models = {}
    for env_id, extra in (("HoneyBadger-TrackXY-CPG-v0", {}), ("HoneyBadger-TrackX-JTP-v0", {"symmetric_actor": True})):
        model = CrossQ("MlpPolicy", gym.make(env_id), learning_starts=100, batch_size=32, seed=0,
                       policy_kwargs={"net_arch": [64, 64], **extra})
        model.learn(300)
        onnx_path = export_policy(model, out / f"{env_id}.onnx", env_id, {"reward_scale": 10.0}, source="test")
        models[env_id] = (model, onnx_path)
    return models


# ------------------------------------------------------------------------------------------------ set_command
def test_a_new_command_reaches_the_next_observation_and_reward():
    env = gym.make("HoneyBadger-TrackXY-JTP-v0").unwrapped
    env.reset(seed=0, options={"command": (0.5, 0.0)})
    obs, reward_before, *_ = env.step(np.zeros(12))
    np.testing.assert_allclose(obs[env.core.slices["command"]], [0.5, 0.0])
    assert env.set_command(0.0, -0.3).tolist() == [0.0, -0.3]
    obs, reward, _, _, info = env.step(np.zeros(12))
    np.testing.assert_allclose(obs[env.core.slices["command"]], [0.0, -0.3])
    np.testing.assert_allclose(info["command"], [0.0, -0.3])
    v = info["velocity"]
    assert info["reward_terms"]["task"] == pytest.approx(rewards.track_xy_velocity(v[0], v[1], np.array([0.0, -0.3]),
                                                                                   C.TARGET_VELOCITY))
    with pytest.warns(RuntimeWarning, match=r"outside the track_xy task's range .* clipped to \(0.5, -0.5\)"):
        assert env.set_command(2.0, -1.0).tolist() == [0.5, -0.5]
    with pytest.raises(ValueError, match="two finite numbers"):
        env.set_command(float("nan"), 0.0)


def test_track_x_takes_a_new_target_and_max_x_none():
    env = gym.make("HoneyBadger-TrackX-CPG-v0").unwrapped
    env.reset(seed=0)
    env.set_command(0.8)
    obs, _, _, _, info = env.step(np.zeros(12))
    np.testing.assert_allclose(obs[env.core.slices["command"]], [0.8, 0.0])
    assert info["reward_terms"]["task"] == pytest.approx(rewards.track_velocity(info["velocity"][0], 0.8))
    with pytest.warns(RuntimeWarning, match="v_y in \\[0, 0\\]"):
        env.set_command(0.5, 0.2)  # TrackX has no sideways command
    with pytest.raises(ValueError, match="max_x task takes no velocity command"):
        gym.make("HoneyBadger-MaxX-JTP-v0").unwrapped.set_command(1.0)
    assert env.set_command(0.0).tolist() == [0.1, 0.0]  # TrackX cannot stand still (warned once, above)
    env.step(np.zeros(12))  # (a zero v-bar would make the reward undefined)


# ------------------------------------------------------------------------------------------------ sources
def test_a_commands_file_is_a_schedule_and_a_bad_line_is_named(tmp_path):
    path = tmp_path / "commands.txt"
    path.write_text("# time vx vy\n0 0.3 0\n2.0 0 -0.2   # sideways\n\n4 0 0\n")
    commands = FileCommands(path)
    assert [commands.command(t) for t in (0.0, 1.99, 2.0, 3.0, 9.0)] == [
        (0.3, 0.0), (0.3, 0.0), (0.0, -0.2), (0.0, -0.2), (0.0, 0.0)]
    assert commands.duration == 4.0
    path.write_text("0 0.3 0\n1 fast 0\n")
    with pytest.raises(ValueError, match=r"commands.txt:2: expected 'time vx vy' \(three numbers\), got '1 fast 0'"):
        FileCommands(path)
    path.write_text("2 0.3 0\n1 0 0\n")
    with pytest.raises(ValueError, match=r":2: time 1 s comes before the previous line's 2 s"):
        FileCommands(path)
    assert make_commands("0.2,-0.1").command(5.0) == (0.2, -0.1)
    with pytest.raises(ValueError, match="none of 'keyboard', 'cmd_vel'"):
        make_commands("north")


def test_keys_step_the_command_and_q_asks_to_stop():
    shown = []
    keys = KeyboardCommands(step=0.1, stream=io.StringIO("wwa\x1b[D" + "d" * 3 + " w\x1b[Aq"), show=shown.append)
    keys._thread.join(timeout=5)
    assert shown[0].startswith("keys: w/s")
    values = [line for line in shown if line.startswith("command")]
    assert values[:6] == ["command: v_x +0.10 m/s, v_y +0.00 m/s", "command: v_x +0.20 m/s, v_y +0.00 m/s",
                          "command: v_x +0.20 m/s, v_y +0.10 m/s", "command: v_x +0.20 m/s, v_y +0.20 m/s",
                          "command: v_x +0.20 m/s, v_y +0.10 m/s", "command: v_x +0.20 m/s, v_y +0.00 m/s"]
    assert "command: v_x +0.00 m/s, v_y +0.00 m/s" in values  # space stops
    assert keys.command(0.0) == (0.2, 0.0) and keys.quit_requested  # w then up after the stop; q
    keys.begin((0.5, 0.0))  # a TrackX policy's v-bar: the keys step from there
    keys.press("s")
    assert keys.command(0.0) == (0.4, 0.0)
    with pytest.raises(ValueError, match="two finite numbers"):
        make_commands("nan,0")


def test_a_silent_cmd_vel_means_zero():
    from honeybadger_gym.real.transport import ReadingQueue, VelocityCommandReading

    class Listener:
        velocity_commands = ReadingQueue()

    listener = Listener()
    commands = CmdVelCommands(listener, timeout=0.2)
    assert commands.command(0.0) == (0.0, 0.0)  # nothing yet
    listener.velocity_commands.put(VelocityCommandReading(time.monotonic(), np.array([0.4, -0.1, 0.0]), np.zeros(3)))
    assert commands.command(0.0) == (0.4, -0.1)
    time.sleep(0.25)
    assert commands.command(0.0) == (0.0, 0.0)


# ------------------------------------------------------------------------------------------------ export
@pytest.mark.parametrize("env_id", ["HoneyBadger-TrackXY-CPG-v0", "HoneyBadger-TrackX-JTP-v0"])
def test_the_onnx_policy_acts_as_model_predict(trained, env_id):
    model, path = trained[env_id]
    obs = observations_of(model, env_id, 200, seed=5)
    policy = OnnxPolicy(path)
    reference = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(policy.predict(obs), reference, atol=1e-5)  # a batch
    np.testing.assert_allclose(policy.predict(obs[7]), reference[7], atol=1e-5)  # one observation
    with pytest.raises(ValueError, match=f"takes observations of {obs.shape[1]} values, got 10"):
        policy.predict(np.zeros(10))


def test_the_export_carries_the_env_the_layout_and_the_bounds(trained):
    _, path = trained["HoneyBadger-TrackXY-CPG-v0"]
    meta = OnnxPolicy(path).metadata
    assert meta["env_id"] == "HoneyBadger-TrackXY-CPG-v0" and meta["env_kwargs"] == {"reward_scale": 10.0}
    layout = {block["name"]: block for block in meta["observation_layout"]}
    assert (layout["command"]["start"], layout["command"]["stop"]) == (48, 50)
    assert layout["joint_vel"]["scale"] == [C.OBSERVATION_SCALES["joint_vel"]] * 12
    assert meta["observation_size"] == 55 and meta["action_low"] == [-1.0] * 12 and meta["action_high"] == [1.0] * 12


def test_torchscript_export_acts_the_same(trained, tmp_path):
    import torch

    model, _ = trained["HoneyBadger-TrackX-JTP-v0"]
    path = export_policy(model, tmp_path / "p.pt", "HoneyBadger-TrackX-JTP-v0", fmt="torchscript")
    extra = {"metadata.json": ""}
    module = torch.jit.load(str(path), _extra_files=extra)
    obs = observations_of(model, "HoneyBadger-TrackX-JTP-v0", 50)
    with torch.no_grad():
        np.testing.assert_allclose(module(torch.as_tensor(obs)).numpy(), model.predict(obs, deterministic=True)[0],
                                   atol=1e-5)
    assert json.loads(extra["metadata.json"])["env_id"] == "HoneyBadger-TrackX-JTP-v0"


def test_the_export_command_line(tmp_path, trained):
    from sb3_crossq_loco.export import main

    model, _ = trained["HoneyBadger-TrackX-JTP-v0"]
    zip_path = tmp_path / "HoneyBadger-Real-TrackX-JTP-v0.zip"  # an on-robot session's name: the env comes from it
    model.save(zip_path)
    main([str(zip_path), "--format", "onnx"])
    policy = OnnxPolicy(zip_path.with_suffix(".onnx"))
    assert check_export(model, zip_path.with_suffix(".onnx"), "HoneyBadger-TrackX-JTP-v0", 20) < 1e-5
    assert policy.env_id == "HoneyBadger-Real-TrackX-JTP-v0" and policy.env_kwargs["reward_scale"] == 10
    anonymous = tmp_path / "policy.zip"
    model.save(anonymous)
    with pytest.raises(SystemExit, match="which env was policy.zip trained for\\? Give --env"):
        main([str(anonymous)])


# ------------------------------------------------------------------------------------------------ play
def test_play_runs_an_onnx_policy_where_torch_cannot_be_imported(trained, tmp_path):
    _, path = trained["HoneyBadger-TrackXY-CPG-v0"]
    commands = tmp_path / "commands.txt"
    commands.write_text("0 0.3 0\n0.5 0 0.3\n")
    script = textwrap.dedent(f"""
        import runpy, sys

        class NoTorch:
            def find_spec(self, name, path=None, target=None):
                if name == "torch" or name.startswith("torch."):
                    raise ImportError("torch was imported")

        sys.meta_path.insert(0, NoTorch())
        sys.argv = ["play", "play", "--model", {str(path)!r}, "--steps", "40", "--commands", {str(commands)!r},
                    "--record", {str(tmp_path / "run.csv")!r}]
        runpy.run_module("sb3_crossq_loco.onrobot", run_name="__main__")
        assert not any(m == "torch" or m.startswith("torch.") for m in sys.modules), "torch is loaded"
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    assert result.returncode == 0, result.stderr[-3000:]
    assert "play completed: 40 steps" in result.stdout
    with open(tmp_path / "run.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == RECORD_COLUMNS and len(rows) == 40
    assert [(float(r["command_vx"]), float(r["command_vy"])) for r in (rows[0], rows[19], rows[20])] == [
        (0.3, 0.0), (0.3, 0.0), (0.0, 0.3)]  # the file's schedule at the run's 40 Hz time: 0.5 s is step 21
    assert rows[0]["true_vx"] == rows[0]["seen_vx"]  # the sim env: what the policy saw is the truth


def test_play_refuses_what_cannot_be_run(tmp_path, trained):
    from sb3_crossq_loco.onrobot.cli import main

    _, path = trained["HoneyBadger-TrackX-JTP-v0"]
    with pytest.raises(SystemExit, match="--model .*missing.onnx does not exist"):
        main(["play", "--model", str(tmp_path / "missing.onnx")])
    with pytest.raises(SystemExit, match="--video and --viewer render a simulated env"):
        main(["play", "--model", str(path), "--env", "HoneyBadger-Real-TrackX-JTP-v0", "--video", "x.gif"])
    with pytest.raises(SystemExit, match="takes observations of 53 values, got 55"):
        main(["play", "--model", str(path), "--env", "HoneyBadger-TrackX-CPG-v0", "--steps", "2", "--no-record"])


def test_plot_gait_draws_a_play_record(tmp_path, trained):
    model, _ = trained["HoneyBadger-TrackXY-CPG-v0"]
    env = gym.make("HoneyBadger-TrackXY-CPG-v0")
    player = PolicyPlayer(env, lambda obs: model.predict(obs, deterministic=True)[0],
                          commands=make_commands("0.2,0.1"), record=tmp_path / "run.csv", steps=30)
    summary = player.run()
    assert summary["steps"] == 30 and summary["stopped"] == "completed"
    result = subprocess.run([sys.executable, str(REPO / "examples" / "plot_gait.py"), "--record",
                             str(tmp_path / "run.csv"), "--out", str(tmp_path / "run.png")], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "30 steps" in result.stdout and (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------------------------------------------------------ the twin
@pytest.mark.realtime
def test_cmd_vel_steers_the_policy_on_the_twin_within_a_tick_and_silence_stops_it(trained, dds_domain):
    from honeybadger_gym.real import messages as M
    from honeybadger_gym.real.dds import command_qos, domain_participant, ros_topic_name
    from honeybadger_gym.twin import running_twin

    model, _ = trained["HoneyBadger-TrackXY-CPG-v0"]
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    with running_twin(dds_domain, pose="crouch"):
        env = gym.make("HoneyBadger-Real-TrackXY-CPG-v0", transport_kwargs={"domain_id": dds_domain}, operator="auto",
                       stand_up_duration=0.5, settle_duration=0.0)
        participant = domain_participant(dds_domain)
        writer = DataWriter(participant, Topic(participant, ros_topic_name(C.TOPIC_VELOCITY_COMMAND), M.Twist),
                            command_qos())
        transport = env.unwrapped.transport
        seen: list[tuple[float, np.ndarray]] = []

        def predict(obs):
            seen.append((time.monotonic(), obs[48:50].copy()))
            if len(seen) == 40:  # the teleop sends, then falls silent
                for _ in range(3):
                    writer.write(M.Twist(linear=M.Vector3(x=0.3, y=-0.2, z=0.0)))
            return model.predict(obs, deterministic=True)[0]

        player = PolicyPlayer(env, predict, commands=CmdVelCommands(transport), steps=160, record=None)
        player.run()
        received = transport.velocity_commands.latest()
        assert received is not None and received.linear[0] == pytest.approx(0.3)
        first_new = next(t for t, c in seen if np.allclose(c, [0.3, -0.2]))
        assert first_new - received.received < 1.0 / C.CONTROL_FREQUENCY + 0.012  # within one tick
        back_to_zero = next(t for t, c in seen if t > first_new and np.allclose(c, [0.0, 0.0]))
        assert back_to_zero - received.received < C.VELOCITY_COMMAND_TIMEOUT + 0.05  # silence: zero within 0.5 s
        assert back_to_zero - received.received > C.VELOCITY_COMMAND_TIMEOUT - 0.05


@pytest.mark.realtime
def test_ctrl_c_leaves_the_twin_in_damping(trained, dds_domain, tmp_path):
    from cyclonedds.core import Policy, Qos
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    from honeybadger_gym.real import messages as M
    from honeybadger_gym.real.dds import domain_participant, ros_topic_name
    from honeybadger_gym.twin import running_twin

    _, path = trained["HoneyBadger-TrackXY-CPG-v0"]
    with running_twin(dds_domain, pose="crouch"):
        participant = domain_participant(dds_domain)
        history_qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=10)), Policy.History.KeepLast(64),
                          Policy.Durability.TransientLocal)
        modes = DataReader(participant, Topic(participant, ros_topic_name(C.TOPIC_MODE), M.String), history_qos)
        play = subprocess.Popen([sys.executable, "-m", "sb3_crossq_loco.onrobot", "play", "--model", str(path),
                                 "--env", "HoneyBadger-Real-TrackXY-CPG-v0", "--domain-id", str(dds_domain),
                                 "--operator", "auto", "--commands", "0.2,0", "--no-record"], cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "PYTHONPATH": str(REPO)})
        history: list[str] = []
        deadline = time.monotonic() + 60
        while "position" not in history and time.monotonic() < deadline:  # standing up, then walking
            history += [sample.data for sample in modes.take(N=32)]
            time.sleep(0.05)
        time.sleep(1.0)
        play.send_signal(signal.SIGINT)
        output = play.communicate(timeout=30)[0]
        assert play.returncode == 0, output
        assert "play signal SIGINT" in output
        time.sleep(0.3)
        history += [sample.data for sample in modes.take(N=32)]
        last_position = max(i for i, mode in enumerate(history) if mode == "position")
        # after the last position target: the damping command (kp 0), before the twin's own time-out
        assert history[last_position + 1] == "joint_command", history
