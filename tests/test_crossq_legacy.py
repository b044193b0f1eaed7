"""Models and replay buffers saved by version 0.1.0, before mirrored replay, command relabelling and the symmetric
actor became a replay buffer class and a policy keyword: they load, act as they did and keep their transitions.

The files in ``tests/data`` were written by 0.1.0's CrossQ (``mirror_augmentation=True, symmetric_actor=True,
command_relabeling=0.5`` on TrackXY-CPG, an 8 x 8 net, a 200-transition buffer, 150 steps), with its deterministic
actions on five stored observations.
"""

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import AugmentedReplayBuffer, CrossQ
from sb3_crossq_loco.crossq.buffers import TensorReplayBuffer

DATA = Path(__file__).resolve().parent / "data"
OLD = DATA / "crossq_0.1.0_mirror_symmetric_relabel"


@pytest.fixture
def old_model():
    return CrossQ.load(f"{OLD}.zip", device="cpu")  # no env: the maps and the relabelling come from the file


def test_an_old_model_acts_as_it_did(old_model):
    saved = np.load(f"{OLD}_actions.npz")
    actions = old_model.predict(saved["obs"], deterministic=True)[0]
    np.testing.assert_allclose(actions, saved["actions"], atol=1e-6)
    assert old_model.actor.mirror is not None and old_model.policy_kwargs["symmetric_actor"]
    for name in ("mirror_augmentation", "symmetric_actor", "command_relabeling", "mirror_arrays", "relabel_spec"):
        assert name not in vars(old_model)  # taken over, not kept beside the new form


def test_an_old_model_keeps_mirroring_and_relabelling(old_model):
    buffer = old_model.replay_buffer
    assert type(buffer) is AugmentedReplayBuffer and buffer.mirror and buffer.command_relabeling == 0.5
    assert "extra_info_key" not in old_model.replay_buffer_kwargs  # 0.1.0's own bookkeeping is dropped


def test_an_old_replay_buffer_is_taken_over_with_its_transitions(old_model):
    with open(f"{OLD}_buffer.pkl", "rb") as stream:  # what the pickle holds, read without the model
        raw = pickle.load(stream)
    assert type(raw) is TensorReplayBuffer and raw.pos == 150
    old_model.load_replay_buffer(f"{OLD}_buffer.pkl")
    buffer = old_model.replay_buffer
    assert type(buffer) is AugmentedReplayBuffer and buffer.pos == 150
    np.testing.assert_array_equal(buffer.observations[:150], raw.observations[:150])
    th.manual_seed(0)
    obs, _, next_obs, _, _ = buffer.sample_tensors(400)
    stored = raw.observations[:150, 0]
    as_stored = sum(bool(np.any(np.all(np.isclose(stored, o.numpy(), atol=1e-6), axis=1))) for o in obs)
    assert 60 <= as_stored <= 160  # mirrored half the time, relabelled half the time: about 400 / 4 as stored
    old_model.set_logger(configure(None, []))
    old_model.train(2, batch_size=16)  # and it trains on them
    assert old_model.skipped_updates == 0
