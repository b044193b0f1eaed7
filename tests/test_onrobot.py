"""On-robot sessions on the simulator: pacing, checkpoints, resume, SIGINT / SIGKILL, fine-tuning, the CLI."""

import bisect
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from helpers import sigkill_mid_run_and_resume

import honeybadger_gym  # noqa: F401
from sb3_crossq_loco import CommandRelabelingReplayBuffer, CrossQ
from sb3_crossq_loco.onrobot import CheckpointManager, OnRobotSession, RealtimePacer, ThreadSafeReplayBuffer
from sb3_crossq_loco.onrobot import checkpoint as checkpoint_module
from sb3_crossq_loco.onrobot.cli import main
from sb3_crossq_loco.onrobot.learner import ActingActor

REPO = Path(__file__).resolve().parents[1]
ENV_ID = "HoneyBadger-TrackX-CPG-v0"
#: small networks where the test is not about timing: fast updates
SMALL = {"learning_starts": 100, "batch_size": 32, "policy_kwargs": {"net_arch": [64, 64]}}
SUBPROCESS_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": f"{REPO}{os.pathsep}"
                  f"{os.environ.get('PYTHONPATH', '')}"}


def session(tmp_path, name="run", **kwargs):
    options = {"total_steps": 300, "hyperparams": SMALL, "checkpoint_every": 100, "console": "none",
               "log_formats": ("csv",), "seed": 0}
    options.update(kwargs)
    return OnRobotSession(ENV_ID, log_dir=tmp_path / name, **options)


def state_of(model):
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert th.equal(a[key], b[key]), key


# ------------------------------------------------------------------------------------------------ pacing
class FakeClock:
    def __init__(self):
        self.now = 100.0
        self.slept = []

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.slept.append(seconds)
        self.now += seconds


class CostlyEnv(gym.Wrapper):
    """Advances the fake clock by a given cost per step."""

    def __init__(self, env, clock, costs):
        super().__init__(env)
        self.clock, self.costs = clock, list(costs)

    def step(self, action):
        self.clock.now += self.costs.pop(0)
        return self.env.step(action)


def test_pacer_keeps_a_40_hz_clock_and_counts_late_ticks():
    clock = FakeClock()
    env = RealtimePacer(CostlyEnv(gym.make(ENV_ID), clock, [0.005, 0.030, 0.010, 0.004]), clock=clock,
                        sleep=clock.sleep, reset_seconds=1.5)
    env.reset(seed=0)
    assert clock.slept == [pytest.approx(1.5)]  # the stand-up the robot's reset takes
    timings = [env.step(np.zeros(12))[4]["timing"] for _ in range(4)]
    assert [t["overrun"] for t in timings] == [False, True, False, False]
    assert timings[-1]["overruns"] == 1
    # the late tick is not made up by a short one only when a whole period behind; here 5 ms late
    assert [t["period"] for t in timings] == pytest.approx([0.025, 0.030, 0.020, 0.025])
    assert timings[1]["env_time"] == pytest.approx(0.030) and timings[1]["late"] == pytest.approx(0.005)
    env.close()


# ------------------------------------------------------------------------------------------------ checkpoints
def _write(manager, step, rows_from, state=None):
    rows = np.arange(rows_from * 4, step * 4, dtype=np.float32).reshape(-1, 4)

    def save_model(path):
        path.write_bytes(b"model at %d" % step)
        return {"n_updates": step}

    return manager.write(step, rows, 10_000, {"counters": {"steps": step}, **(state or {})}, save_model)


def test_checkpoints_are_incremental_pruned_and_verified(tmp_path):
    manager = CheckpointManager(tmp_path, keep=2)
    for step in (100, 200, 300):
        _write(manager, step, manager.buffered_until)
    assert [p.name for p in manager.complete()] == ["step_000000200-u000000200", "step_000000300-u000000300"]
    latest = manager.latest()
    assert latest.step == 300 and latest.state["n_updates"] == 300
    rows = np.concatenate([r for _, r in latest.buffer_rows()])
    np.testing.assert_array_equal(rows, np.arange(300 * 4, dtype=np.float32).reshape(-1, 4))
    # each checkpoint wrote only its own interval; the chunks of the pruned one are still needed and kept
    assert sorted(f.name for f in (tmp_path / "buffer").iterdir()) == [
        "transitions_000000000-000000100.npy", "transitions_000000100-000000200.npy",
        "transitions_000000200-000000300.npy"]
    # a damaged chunk: the newest checkpoint is set aside, the previous one is used
    chunk = tmp_path / "buffer/transitions_000000200-000000300.npy"
    data = bytearray(chunk.read_bytes())
    data[-1] ^= 0xFF
    chunk.write_bytes(bytes(data))
    assert manager.latest().step == 200
    assert any(p.name.startswith("broken-step_000000300-u000000300") for p in tmp_path.iterdir())


def test_a_crash_mid_write_leaves_the_previous_checkpoint_complete(tmp_path, monkeypatch):
    manager = CheckpointManager(tmp_path, keep=3)
    _write(manager, 100, 0)
    real_replace = os.replace

    def crash_on_directory(src, dst):
        if Path(dst).name.startswith("step_"):
            raise KeyboardInterrupt("power cut")  # dies between writing the files and renaming the directory
        real_replace(src, dst)

    monkeypatch.setattr(checkpoint_module.os, "replace", crash_on_directory)
    with pytest.raises(KeyboardInterrupt):
        _write(manager, 200, 100)
    monkeypatch.setattr(checkpoint_module.os, "replace", real_replace)
    fresh = CheckpointManager(tmp_path)
    assert fresh.latest().step == 100
    fresh.clean_temporaries()
    assert not list(tmp_path.glob(".tmp-*"))


# ------------------------------------------------------------------------------------------------ sessions
def test_a_compiled_session_compiles_during_the_warm_up(tmp_path):
    """With ``use_compile=True`` the learner compiles the updates while the warm-up steps are collected; the
    session then runs them compiled and reports how long compiling took."""
    run = session(tmp_path, total_steps=160, checkpoint_every=160, hyperparams={**SMALL, "use_compile": True})
    assert run.compiles
    summary = run.run()
    assert summary["steps"] == 160 and summary["updates"] == 60
    assert summary["compiled"] is True and summary["compile_seconds"] > 0.0
    assert run.model.engine.compiled and not run.model.engine.broken


def test_an_auto_session_compiles_sooner_once_the_learners_cache_is_warm(tmp_path, monkeypatch):
    """``use_compile="auto"``: a session owing fewer than ``COMPILE_AUTO_MIN_UPDATES`` updates compiles when
    torch's cache holds its updates compiled with the learner's wrapper, as ``learn()`` would; the other wrapper's
    code in the cache is not the learner's."""
    from sb3_crossq_loco.crossq import engine
    from sb3_crossq_loco.onrobot.learner import Learner

    monkeypatch.setattr(engine, "COMPILE_AUTO_MIN_UPDATES", 1000)
    monkeypatch.setattr(engine, "COMPILE_AUTO_MIN_UPDATES_WARM", 150)
    run = session(tmp_path)  # 200 updates owed
    assert not run.compiles
    model_engine = run.model.engine
    marker = model_engine._warm_marker(cpp_wrapper=not Learner.cpp_wrapper)
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.touch()
    assert not run.compiles
    model_engine._warm_marker(cpp_wrapper=Learner.cpp_wrapper).touch()
    assert run.compiles


def test_session_checkpoints_and_resumes_with_the_same_buffer_counters_and_model(tmp_path):
    first = session(tmp_path)
    calls = []
    first.env.unwrapped.damp = lambda: calls.append("damp")  # the real env's safe stop
    summary = first.run()
    assert calls == ["damp"]
    assert summary["steps"] == 300 and summary["last_checkpoint_step"] == 300
    # unpaced simulation runs in lock-step with the learner: exactly one update per step after learning_starts
    assert summary["updates"] == 200 and summary["utd"] == 1.0
    # 200 updates owed: "auto" leaves them eager, as learn() would
    assert summary["compiled"] is False and summary["compile_seconds"] == 0.0
    assert (tmp_path / "run" / f"{ENV_ID}.zip").is_file()
    progress = (tmp_path / "run" / "progress.csv").read_text().splitlines()
    header = progress[0].split(",")
    for name in ("onrobot/falls", "onrobot/utd", "onrobot/overruns", "onrobot/steps", "train/critic_loss"):
        assert name in header
    checkpoint = CheckpointManager(tmp_path / "run" / "checkpoints").latest()
    stored = first.model.replay_buffer.observations[:300].copy()

    resumed = OnRobotSession.resume(tmp_path / "run", total_steps=400, console="none", log_formats=("csv",))
    buffer = resumed.model.replay_buffer
    assert buffer.pos == 300 and not buffer.full
    np.testing.assert_array_equal(buffer._storage[:300], first.model.replay_buffer._storage[:300])
    np.testing.assert_array_equal(buffer.observations[:300], stored)
    assert resumed.counters == checkpoint.state["counters"]
    assert resumed.model._n_updates == checkpoint.state["n_updates"] == 200
    assert_same_weights(state_of(resumed.model), state_of(first.model))
    for name in ("actor", "critic"):  # optimiser moments too
        ours = getattr(resumed.model, name).optimizer.state_dict()["state"]
        theirs = getattr(first.model, name).optimizer.state_dict()["state"]
        for key in ours:
            for field in ("exp_avg", "exp_avg_sq", "step"):
                assert th.equal(ours[key][field], theirs[key][field])
    summary = resumed.run()
    assert summary["steps"] == 400 and summary["updates"] == 300
    assert summary["resumed_from"]["step"] == 300
    np.testing.assert_array_equal(resumed.model.replay_buffer._storage[:300], first.model.replay_buffer._storage[:300])
    assert (tmp_path / "run" / "progress_resume1.csv").is_file()


SCHEDULED_CONFIG = """
HoneyBadger-TrackX-CPG-v0:
  n_timesteps: 300
  policy: MlpPolicy
  target_entropy: -2.0
  callback:
    - sb3_crossq_loco.callbacks.TargetEntropySchedule:
        start: -2.0
        end: -8.0
        start_step: 150
        end_step: 250
"""


def test_a_session_applies_its_configs_entropy_schedule_at_the_step_of_each_update_and_after_a_resume(tmp_path,
                                                                                                       monkeypatch):
    """The learner sets the target of the steps collected so far, which in an unpaced rehearsal (lock-step) is the
    step each update belongs to (update u: step learning_starts + u at UTD 1, as in ``learn``), and a resumed session
    picks the schedule up from the config again."""
    config = tmp_path / "scheduled.yml"
    config.write_text(SCHEDULED_CONFIG)
    seen = []
    train = CrossQ.train

    def train_and_note(model, *args, **kwargs):
        seen.append((model._n_updates + 1, float(model.target_entropy)))
        return train(model, *args, **kwargs)

    monkeypatch.setattr(CrossQ, "train", train_and_note)  # on the class: a saved model must not carry it
    first = session(tmp_path, total_steps=200, config_file=config)
    (schedule,) = first.entropy_schedules
    assert first.run()["updates"] == 100
    resumed = OnRobotSession.resume(tmp_path / "run", total_steps=300, console="none", log_formats=("csv",))
    assert resumed.run()["updates"] == 200
    assert [update for update, _ in seen] == list(range(1, 201))
    assert [target for _, target in seen] == [schedule.value(100 + update) for update in range(1, 201)]
    assert seen[49][1] == -2.0 and seen[99][1] == pytest.approx(-5.0) and seen[-1][1] == -8.0


def test_a_resumed_session_keeps_the_env_keywords_it_saved_when_the_config_changed_since(tmp_path):
    """A config edited between two segments (here: the filter's start added) must not change the robot's env
    mid-session; an env keyword given to the resume still merges into the saved ones key by key."""
    config = tmp_path / "entry.yml"
    config.write_text(f"{ENV_ID}:\n  n_timesteps: 300\n  policy: MlpPolicy\n  env_kwargs:\n    reward_scale: 10\n")
    first = session(tmp_path, total_steps=150, config_file=config)
    assert first.env_kwargs == {"reward_scale": 10} and first.env.unwrapped.core.controller.filter.start == "first"
    first.run()
    config.write_text(config.read_text() + "    action_filter_kwargs:\n      start: zero\n")
    resumed = OnRobotSession.resume(tmp_path / "run", total_steps=200, console="none", log_formats=("csv",),
                                    env_kwargs={"action_filter_kwargs": {"beta": 0.2}})
    assert resumed.env_kwargs == {"reward_scale": 10, "action_filter_kwargs": {"beta": 0.2}}
    assert resumed.env.unwrapped.core.controller.filter.start == "first"
    assert resumed.run()["steps"] == 200
    # a new session from the edited config takes it, and an override merges into its filter keywords
    fresh = session(tmp_path, name="fresh", total_steps=50, config_file=config,
                    env_kwargs={"action_filter_kwargs": {"beta": 0.2}})
    assert fresh.env_kwargs["action_filter_kwargs"] == {"start": "zero", "beta": 0.2}
    fresh.env.close()


@pytest.mark.parametrize(("callback", "hyperparams", "named"), [
    ("sb3_crossq_loco.callbacks.LocomotionMetricsCallback", {}, "LocomotionMetricsCallback"),
    (None, {"ent_coef": 0.1}, "fixed entropy coefficient"),
])
def test_a_session_refuses_callbacks_it_cannot_run_and_a_schedule_without_tuning(tmp_path, callback, hyperparams,
                                                                                  named):
    text = SCHEDULED_CONFIG if callback is None else SCHEDULED_CONFIG.split("  callback:")[0] + (
        f"  callback: {callback}\n")
    config = tmp_path / "config.yml"
    config.write_text(text)
    with pytest.raises(ValueError, match=named):
        session(tmp_path, config_file=config, hyperparams={**SMALL, **hyperparams})


def test_a_session_from_the_mirror_config_mirrors_with_the_envs_maps_and_resumes_so(tmp_path):
    """The model is built on a spaces-only env; it carries the session env's mirror maps, so ``-conf crossq_mirror``
    works on the robot as in simulation, and a resumed session mirrors with the same maps."""
    first = session(tmp_path, total_steps=150, config_file="crossq_mirror")
    maps = first.env.unwrapped.mirror_maps
    names = ("observation_perm", "observation_sign", "action_perm", "action_sign")
    assert first.model.replay_buffer.mirror is True
    for stored, name in zip(first.model.replay_buffer.mirror_maps, names):
        np.testing.assert_array_equal(stored, getattr(maps, name))
    assert first.run()["updates"] == 50
    resumed = OnRobotSession.resume(tmp_path / "run", total_steps=200, console="none", log_formats=("csv",))
    assert resumed.model.replay_buffer.mirror is True
    for stored, name in zip(resumed.model.replay_buffer.mirror_maps, names):
        np.testing.assert_array_equal(stored, getattr(maps, name))
    assert resumed.run()["updates"] == 100


def test_a_session_relabels_commands_with_the_envs_relabelling_and_resumes_so(tmp_path):
    """Command relabelling on the robot: the spaces-only env carries the session env's relabelling, the control
    loop stores what the reward is recomputed from, and a resumed session has the same rows and goes on."""
    first = OnRobotSession("HoneyBadger-TrackXY-CPG-v0", log_dir=tmp_path / "run", total_steps=150,
                           hyperparams={**SMALL, "replay_buffer_class": CommandRelabelingReplayBuffer},
                           checkpoint_every=100, console="none", log_formats=("csv",), seed=0)
    spec = first.env.unwrapped.command_relabeling
    assert first.model.replay_buffer.command_relabeling == 0.5 and first.model.replay_buffer.relabel_spec == spec
    assert first.run()["updates"] == 50
    buffer = first.model.replay_buffer
    stored = buffer.extras[:150, 0].astype(np.float64)
    assert np.ptp(stored[:, 0]) > 0  # velocities stored, not zeros
    np.testing.assert_allclose(spec.rewards(stored, buffer.observations[:150, 0][:, [48, 49]]),
                               buffer.rewards[:150, 0], atol=1e-5)
    resumed = OnRobotSession.resume(tmp_path / "run", total_steps=200, console="none", log_formats=("csv",))
    assert resumed.model.replay_buffer.command_relabeling == 0.5
    np.testing.assert_array_equal(resumed.model.replay_buffer.extras[:150], buffer.extras[:150])
    assert resumed.run()["updates"] == 100


def test_a_session_from_the_symmetric_config_acts_by_the_mirror_and_resumes_so(tmp_path):
    """``-conf crossq_symmetric`` on the robot: the actor built on the spaces-only env is mirror-equivariant with the
    session env's maps, before and after a resume."""
    no_net = {key: value for key, value in SMALL.items() if key != "policy_kwargs"}  # keep the config's policy keys
    first = session(tmp_path, total_steps=150, config_file="crossq_symmetric", hyperparams=no_net)
    maps = first.env.unwrapped.mirror_maps
    obs = np.random.default_rng(0).normal(size=(8, first.env.observation_space.shape[0])).astype(np.float32)
    assert first.model.actor.mirror is not None and first.run()["updates"] == 50
    resumed = OnRobotSession.resume(tmp_path / "run", total_steps=200, console="none", log_formats=("csv",))
    for model in (first.model, resumed.model):
        actions = model.predict(obs, deterministic=True)[0]
        mirrored = model.predict(maps.observation(obs).astype(np.float32), deterministic=True)[0]
        np.testing.assert_allclose(mirrored, maps.action(actions), atol=1e-5)
    for acting in (first.acting.actor, resumed.acting.actor):  # and the copies the control loop acts with
        with th.no_grad():
            actions = acting(th.as_tensor(obs), deterministic=True).numpy()
            mirrored = acting(th.as_tensor(maps.observation(obs).astype(np.float32)), deterministic=True).numpy()
        np.testing.assert_allclose(mirrored, maps.action(actions), atol=1e-5)


@pytest.mark.realtime
def test_sigkill_mid_run_loses_at_most_one_checkpoint_interval(tmp_path):
    run_dir, every = tmp_path / "killed", 200
    command = ["-m", "sb3_crossq_loco.onrobot", "train", "--env", ENV_ID, "--steps", "5000",
               "--checkpoint-every", str(every), "--log-dir", str(run_dir), "--console", "plain", "--status-every",
               "0.1", "--log-formats", "csv", "--seed", "0", "-params", "learning_starts:100", "batch_size:32",
               "policy_kwargs:dict(net_arch=[64,64])"]
    checkpoint, resumed = sigkill_mid_run_and_resume(command, run_dir, every, tmp_path, 50)
    assert resumed.model.replay_buffer.pos == checkpoint.step
    assert resumed.model.num_timesteps == checkpoint.step
    assert resumed.model._n_updates == checkpoint.state["n_updates"] >= checkpoint.step - 100 - 1
    summary = resumed.run()
    assert summary["steps"] == checkpoint.step + 50
    assert summary["falls"] >= checkpoint.state["counters"]["falls"]


@pytest.mark.realtime
def test_sigint_damps_saves_and_exits_cleanly(tmp_path):
    run_dir = tmp_path / "interrupted"
    command = [sys.executable, "-m", "sb3_crossq_loco.onrobot", "train", "--env", ENV_ID, "--steps", "5000",
               "--checkpoint-every", "1000", "--log-dir", str(run_dir), "--console", "plain", "--status-every",
               "0.1", "--log-formats", "csv", "--realtime", "-params", "learning_starts:100", "batch_size:32",
               "policy_kwargs:dict(net_arch=[64,64])"]
    process = subprocess.Popen(command, cwd=tmp_path, env=SUBPROCESS_ENV, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    output = []
    for line in process.stdout:
        output.append(line)
        if " step=" in line and int(line.split(" step=")[1].split("/")[0]) >= 60:
            process.send_signal(signal.SIGINT)
            break
    rest, _ = process.communicate(timeout=60)
    assert process.returncode == 0, "".join(output) + rest
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["stopped"] == "signal SIGINT" and summary["error"] is None
    assert 60 <= summary["steps"] < 5000 and summary["last_checkpoint_step"] == summary["steps"]
    assert CheckpointManager(run_dir / "checkpoints").latest().step == summary["steps"]


# ------------------------------------------------------------------------------------------------ fine-tuning
@pytest.fixture(scope="module")
def sim_policy(tmp_path_factory):
    """A CrossQ trained briefly in simulation with the robot's velocity estimate (as the session's networks)."""
    path = tmp_path_factory.mktemp("sim") / "sim_policy.zip"
    env = gym.make(ENV_ID, velocity_source="estimated")
    model = CrossQ("MlpPolicy", env, learning_starts=50, batch_size=32, policy_kwargs={"net_arch": [64, 64]},
                   policy_delay=1, seed=1, device="cpu")
    model.learn(120)
    model.save(path)
    env.close()
    return path


def test_init_from_starts_from_the_sim_policy(tmp_path, sim_policy):
    source = CrossQ.load(sim_policy, device="cpu")
    tuned = session(tmp_path, "tuned", init_from=sim_policy, total_steps=1)
    fresh = session(tmp_path, "fresh", total_steps=1)
    for name in ("actor", "critic"):
        ours, theirs, new = (getattr(m.policy, name).state_dict() for m in (tuned.model, source, fresh.model))
        assert_same_weights(ours, theirs)
        assert any(not th.equal(ours[k], new[k]) for k in ours if ours[k].is_floating_point())
    assert th.equal(tuned.model.log_ent_coef.detach(), source.log_ent_coef.detach())
    assert_same_weights(tuned.acting.actor.state_dict(), source.actor.state_dict())  # the loop acts with it
    for s in (tuned, fresh):
        s.env.close()


def test_init_from_a_policy_of_other_spaces_is_refused(tmp_path, sim_policy):
    with pytest.raises(ValueError, match="observation space"):
        OnRobotSession("HoneyBadger-TrackX-JTP-v0", log_dir=tmp_path / "x", init_from=sim_policy, hyperparams=SMALL,
                       console="none")


# ------------------------------------------------------------------------------------------------ command line
def test_cli_names_the_problem(tmp_path, capsys):
    with pytest.raises(SystemExit, match="unknown env id 'HoneyBadger-Nope-v0'"):
        main(["train", "--env", "HoneyBadger-Nope-v0", "--log-dir", str(tmp_path / "a")])
    with pytest.raises(SystemExit, match="cannot resume: .*session.json does not exist"):
        main(["train", "--resume", str(tmp_path / "missing")])
    with pytest.raises(SystemExit, match="does not exist"):
        main(["train", "--env", ENV_ID, "--init-from", str(tmp_path / "none.zip"), "--log-dir", str(tmp_path / "b")])
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "session.json").write_text(json.dumps({"env_id": ENV_ID}))
    (tmp_path / "c" / "checkpoints").mkdir()
    with pytest.raises(SystemExit, match="no complete checkpoint"):
        main(["train", "--resume", str(tmp_path / "c")])


@pytest.mark.realtime
def test_the_acting_copy_draws_its_noise_from_a_generator_of_its_own():
    """The loop's exploration noise neither takes from nor depends on torch's global generator (which the learner's
    compiler puts back around each trace, so draws from it would repeat); a seed repeats it; it is the actor's
    sample ``tanh(mean + std * noise)``, the mirror-equivariant actor's included."""
    model = CrossQ("MlpPolicy", gym.make(ENV_ID), learning_starts=100, batch_size=32,
                   policy_kwargs={"net_arch": [64, 64], "symmetric_actor": True})
    assert model.actor.mirror is not None
    obs = model.observation_space.sample()
    acting = ActingActor(model.actor, seed=3)
    th.manual_seed(0)
    first = [acting.act(obs) for _ in range(2)]
    after = th.rand(4)
    th.manual_seed(0)
    assert th.equal(after, th.rand(4))  # the global generator was not drawn from
    th.manual_seed(0)  # as the compiler puts it back: the loop's draws go on, not over again
    assert not np.allclose(acting.act(obs), first[0])
    assert not np.allclose(first[0], first[1])
    again = ActingActor(model.actor, seed=3)
    assert np.array_equal(again.act(obs), first[0])
    noise = th.randn((1, model.action_space.shape[0]), generator=th.Generator().manual_seed(3))
    with th.no_grad():
        model.actor.set_training_mode(False)
        mean, log_std, _ = model.actor.get_action_dist_params(th.as_tensor(obs).reshape(1, -1))
    np.testing.assert_allclose(first[0], th.tanh(mean + noise * log_std.exp()).numpy()[0], rtol=1e-6, atol=1e-6)


def test_learner_never_sees_a_half_written_row():
    """Inserts and samples from two threads into a small ring (rows are overwritten all the time): every sampled
    transition is one that was inserted whole."""
    space = gym.spaces.Box(-np.inf, np.inf, (200,), np.float64)
    buffer = ThreadSafeReplayBuffer(16, space, gym.spaces.Box(-1, 1, (12,), np.float32), device="cpu")
    stop, bad, samples = threading.Event(), [], [0]

    def sample():
        while not stop.is_set():
            if buffer.pos or buffer.full:
                obs, actions, next_obs, rewards, _ = buffer.sample_tensors(64)
                samples[0] += 1
                if not (th.all(obs == rewards) and th.all(next_obs == rewards)):
                    bad.append(1)

    thread = threading.Thread(target=sample)
    thread.start()
    # insert until the sampler has had its share of turns (how often it runs is up to the scheduler and the GIL)
    i, deadline = 0, time.monotonic() + 20.0
    while (i < 20_000 or samples[0] <= 100) and time.monotonic() < deadline:
        row = np.full((1, 200), float(i % 997))
        buffer.add(row, row, np.zeros((1, 12), np.float32), np.array([float(i % 997)]), np.array([False]), [{}])
        i += 1
    stop.set()
    thread.join()
    assert samples[0] > 100 and not bad


def test_the_live_console_shows_what_the_operator_needs():
    from rich.console import Console as RichTerminal

    from sb3_crossq_loco.onrobot.console import RichConsole, status_line

    figures = {"status": "learning", "steps": 1234, "total_steps": 20000, "episodes": 7, "elapsed": 75.0,
               "falls": 5, "safety_triggers": 1, "interventions": 6, "overruns": 2, "timed_ticks": 1234,
               "overrun_fraction": 2 / 1234, "velocity": 0.31, "period_mean": 0.025, "period_max": 0.031,
               "updates": 230, "utd": 0.98, "last_checkpoint": 1000, "ep_rew_mean": 123.4}
    terminal = RichTerminal(record=True, width=100)
    terminal.print(RichConsole(lambda: figures)._render())
    text = terminal.export_text()
    for expected in ("01:15", "1,234 / 20,000", "+0.31 m/s", "falls", "5", "safety triggers 1", "interventions 6",
                     "2 (0.16%)", "25.0 ms", "UTD 0.980", "step 1,000", "Ctrl-C"):
        assert expected in text, expected
    assert "step=1234/20000" in status_line(figures) and "falls=5" in status_line(figures)


def test_the_learner_keeps_a_compiled_models_cpp_wrapper(monkeypatch):
    """From torch 2.4 on, the compiled updates' C++ wrapper releases the GIL for the call, so the on-robot learner
    runs the model's compiled updates as they are: no second compile."""
    from sb3_crossq_loco.crossq.engine import FUSED_COMPILE_OPTIONS
    from sb3_crossq_loco.onrobot.learner import Learner

    assert Learner.cpp_wrapper  # torch >= 2.4 is what the tests run on
    options = []
    monkeypatch.setattr(th, "compile", lambda fn, **kwargs: options.append(kwargs.get("options")) or fn)
    model = CrossQ("MlpPolicy", gym.make(ENV_ID), use_compile=True, **SMALL)
    assert model.engine.compiled and model.engine.cpp_wrapper
    assert options == [FUSED_COMPILE_OPTIONS, FUSED_COMPILE_OPTIONS]  # the critic's update and the actor's
    model.learn(110)
    options.clear()
    Learner(model, ActingActor(model.actor, seed=0), utd=1.0, learning_starts=100, batch_size=32)
    assert model.engine.compiled and model.engine.cpp_wrapper
    assert options == []


def test_a_learner_of_python_s_wrapper_recompiles_a_model_and_marks_that_wrapper(monkeypatch):
    """Where the learner takes Python's wrapper (torch 2.3, whose C++ wrapper held the GIL through a whole
    update), it rebuilds a compiled model's updates with it, and the cache's marker then names that wrapper."""
    from sb3_crossq_loco.crossq.engine import FUSED_COMPILE_OPTIONS
    from sb3_crossq_loco.onrobot.learner import Learner

    monkeypatch.setattr(Learner, "cpp_wrapper", False)
    options = []
    monkeypatch.setattr(th, "compile", lambda fn, **kwargs: options.append(kwargs.get("options")) or fn)
    model = CrossQ("MlpPolicy", gym.make(ENV_ID), use_compile=True, **SMALL)
    assert options == [FUSED_COMPILE_OPTIONS, FUSED_COMPILE_OPTIONS]
    model.learn(110)  # both compiled updates run: the C++ wrapper's code is in the cache
    assert model.engine.cache_is_warm(cpp_wrapper=True) and not model.engine.cache_is_warm(cpp_wrapper=False)
    options.clear()
    Learner(model, ActingActor(model.actor, seed=0), utd=1.0, learning_starts=100, batch_size=32)
    assert model.engine.compiled and not model.engine.cpp_wrapper
    assert options == [None, None]
    model.learn(10, reset_num_timesteps=False)  # the rebuilt updates run: now Python's wrapper's code is too
    assert model.engine.cache_is_warm(cpp_wrapper=False)


def _share_of_call_time_another_thread_ran(call, calls: int) -> float:
    """Run ``call`` ``calls`` times in a thread (one torch thread, as the learner) while this thread spins, and
    return the share of the calls' wall time in which this thread ran: the sum of its loop's gaps shorter than
    0.2 ms (a gap this long is the GIL or the CPU taken away) inside the calls, over the calls' time."""
    spans, stamps, done = [], [], threading.Event()

    def worker():
        th.set_num_threads(1)
        for _ in range(calls):
            start = time.perf_counter()
            call()
            spans.append((start, time.perf_counter()))
        done.set()

    thread = threading.Thread(target=worker)
    thread.start()
    while not done.is_set():
        stamps.append(time.perf_counter())
    thread.join()
    ran = 0.0
    for start, end in spans:
        inside = stamps[bisect.bisect_left(stamps, start) : bisect.bisect_right(stamps, end)]
        ran += sum(b - a for a, b in zip(inside, inside[1:]) if b - a < 2e-4)
    return ran / sum(end - start for start, end in spans)


@pytest.mark.realtime
def test_the_learners_compiled_update_hands_the_gil_to_the_control_loop():
    """The learner's compiled update, with the learner's wrapper, lets the control loop's thread run for most of
    its duration (a C call that keeps the GIL, ``sorted`` here, lets it run for almost none)."""
    from sb3_crossq_loco.onrobot.learner import Learner

    previous = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # the session's
    try:
        long_list = list(range(2_000_000))[::-1]
        assert _share_of_call_time_another_thread_ran(lambda: sorted(long_list), 5) < 0.3
        model = CrossQ("MlpPolicy", gym.make(ENV_ID), use_compile=True, **SMALL)
        model.learn(105)
        Learner(model, ActingActor(model.actor, seed=0), utd=1.0, learning_starts=100, batch_size=32)
        assert model.engine.compiled and model.engine.cpp_wrapper == Learner.cpp_wrapper
        model.train(3, 32)
        assert _share_of_call_time_another_thread_ran(lambda: model.train(1, 32), 20) > 0.7
        assert model.engine.compiled
    finally:
        sys.setswitchinterval(previous)


def test_a_learner_stopped_while_it_compiles_starts_no_further_compile(monkeypatch):
    """A stop asked while the learner compiles before its first update (a session ended during the warm-up) waits
    for the compile under way only: the next ones are not started, and the model stays eager."""
    from sb3_crossq_loco.onrobot.learner import Learner

    compiling, compiled = threading.Event(), []

    def slow_compile(fn, **kwargs):
        def run(*args, **kw):  # the first call of a compiled function compiles it: here it takes a second
            if not compiled or compiled[-1] is not fn:
                compiled.append(fn)
                compiling.set()
                time.sleep(1.0)
            return fn(*args, **kw)

        return run

    monkeypatch.setattr(th, "compile", slow_compile)
    model = CrossQ("MlpPolicy", gym.make(ENV_ID), **SMALL)
    learner = Learner(model, ActingActor(model.actor, seed=0), utd=1.0, learning_starts=100, batch_size=32,
                      precompile=True)
    learner.start()
    assert compiling.wait(60)
    learner.stop(timeout=60)
    assert not learner.is_alive() and learner.error is None
    assert len(compiled) == 1  # the critic's update; the actor's was never started
    assert not model.engine.compiled and model._n_updates == 0
