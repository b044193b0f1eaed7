"""SB3's logging contract: after each ``train()`` the logger holds CrossQ's current losses, so any dump writes them."""

import csv

import numpy as np
import pytest
import torch as th
from helpers import SpacesOnly, fixed_batches
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger, configure

from sb3_crossq_loco import CrossQ

OBS_DIM, ACT_DIM, BATCH = 9, 4, 32
TRAIN_KEYS = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss")


def make_model():
    model = CrossQ("MlpPolicy", SpacesOnly(OBS_DIM, ACT_DIM), batch_size=BATCH, learning_starts=0, policy_delay=1,
                   seed=0, policy_kwargs=dict(net_arch=[32, 32]))
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def feed(model, batch, seed):
    obs, actions, next_obs, dones, rewards = batch
    model._sample_batch = lambda batch_size: (obs, actions, next_obs, rewards, 1.0 - dones, model.gamma)
    th.manual_seed(seed)
    model.train(gradient_steps=1, batch_size=BATCH)


def test_each_train_call_leaves_the_losses_in_the_logger():
    model = make_model()
    assert not any(key in model.logger.name_to_value for key in TRAIN_KEYS)
    feed(model, fixed_batches(1, BATCH, OBS_DIM, ACT_DIM, 0)[0], 100)
    values = model.logger.name_to_value
    for key in TRAIN_KEYS:
        assert key in values and np.isfinite(values[key]), key
    assert values["train/n_updates"] == 1
    assert values["train/ent_coef"] == pytest.approx(1.0, rel=1e-2)  # ent_coef "auto" starts at 1, one step taken


def test_the_logged_loss_is_the_mean_since_the_last_dump_whoever_dumped():
    """Two updates without a dump log the mean of both; a foreign dump (an EvalCallback's) starts a new mean."""
    batches = fixed_batches(2, BATCH, OBS_DIM, ACT_DIM, 0)
    dumped, undumped = make_model(), make_model()
    undumped.policy.load_state_dict(dumped.policy.state_dict())
    feed(dumped, batches[0], 100)
    first = dumped.logger.name_to_value["train/critic_loss"]
    dumped.logger.dump(1)  # not CrossQ's dump_logs: as a callback or a user would
    feed(dumped, batches[1], 101)
    second = dumped.logger.name_to_value["train/critic_loss"]
    feed(undumped, batches[0], 100)
    assert undumped.logger.name_to_value["train/critic_loss"] == pytest.approx(first, rel=1e-6)
    feed(undumped, batches[1], 101)
    assert undumped.logger.name_to_value["train/critic_loss"] == pytest.approx((first + second) / 2, rel=1e-5)
    assert first != pytest.approx(second, rel=1e-3)  # else the mean could not tell the two apart


def test_an_eval_callbacks_dumps_carry_the_losses(tmp_path):
    """The issue's recipe: vectorised Pendulum, an EvalCallback every 100 steps; every row after learning starts
    carries the losses, as SAC's and sb3-contrib's CrossQ's do.
    """
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = CrossQ("MlpPolicy", env, learning_starts=50, batch_size=64, seed=0,
                   policy_kwargs=dict(net_arch=[32, 32]))
    model.set_logger(configure(str(tmp_path), ["csv"]))
    eval_env = make_vec_env("Pendulum-v1", n_envs=1, seed=1)
    model.learn(400, callback=EvalCallback(eval_env, eval_freq=100, n_eval_episodes=1, verbose=0))
    with open(tmp_path / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    eval_rows = [row for row in rows if row.get("eval/mean_reward")]
    assert len(eval_rows) >= 2
    for row in eval_rows:
        for key in TRAIN_KEYS:
            assert row.get(key) and np.isfinite(float(row[key])), (key, row)


def test_train_stats_are_the_means_since_the_last_reset():
    """``TrainStats``: each mean is over the steps added since the last reset; a pair with no step is not written,
    and the temperature's loss only when the coefficient is tuned."""
    from sb3_crossq_loco.crossq.logs import TrainStats

    stats, logger = TrainStats(), Logger(folder=None, output_formats=[])
    stats.add_critic(th.tensor(1.0), th.tensor([0.5]))
    stats.add_critic(th.tensor(3.0), th.tensor([0.25]))
    stats.record(logger, tuned=True)
    assert logger.name_to_value["train/critic_loss"] == pytest.approx(2.0)
    assert logger.name_to_value["train/ent_coef"] == pytest.approx(0.375)
    assert "train/actor_loss" not in logger.name_to_value and "train/ent_coef_loss" not in logger.name_to_value
    stats.reset()
    stats.add_critic(th.tensor(5.0), th.tensor([0.1]))
    stats.add_actor(th.tensor(-2.0), th.tensor(0.4))
    stats.record(logger, tuned=False)
    assert logger.name_to_value["train/critic_loss"] == pytest.approx(5.0)
    assert logger.name_to_value["train/actor_loss"] == pytest.approx(-2.0)
    assert "train/ent_coef_loss" not in logger.name_to_value
    stats.record(logger, tuned=True)
    assert logger.name_to_value["train/ent_coef_loss"] == pytest.approx(0.4)
