"""Quickstart: make an env, train CrossQ, evaluate, save, reload, and plot the learning curve.

    python examples/quickstart.py --steps 20000

Writes the model and its learning curve to ``--out`` (default ``logs/quickstart``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.evaluation import plot_learning_curve, read_monitor


def main() -> None:
    """Run the quickstart."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HoneyBadger-TrackX-CPG-v0")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--learning-starts", type=int, default=1_000)
    parser.add_argument("--out", type=Path, default=Path("logs/quickstart"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    # 1. an env, with a Monitor so the episodes are logged
    env = Monitor(gym.make(args.env), str(args.out / "train"))
    # 2. CrossQ: the keywords not given are the shipped zoo_configs/crossq.yml's for this env
    model = CrossQ("MlpPolicy", env, learning_starts=args.learning_starts, seed=0)
    model.learn(args.steps)
    # 3. evaluate the deterministic policy
    mean_return, std_return = evaluate_policy(model, gym.make(args.env), n_eval_episodes=2, deterministic=True)
    print(f"evaluation return: {mean_return:.1f} +- {std_return:.1f}")
    # 4. save, reload, and check the reloaded policy acts the same
    model.save(args.out / "crossq")
    reloaded = CrossQ.load(args.out / "crossq")
    obs, _ = gym.make(args.env).reset(seed=0)
    same = np.allclose(model.predict(obs, deterministic=True)[0], reloaded.predict(obs, deterministic=True)[0])
    print(f"reloaded policy acts the same: {same}")
    # 5. the learning curve
    env.close()
    plot_learning_curve(read_monitor(args.out / "train.monitor.csv"), args.out / "learning_curve.png",
                        f"CrossQ on {args.env}")
    print(f"saved {args.out / 'crossq.zip'} and {args.out / 'learning_curve.png'}")


if __name__ == "__main__":
    main()
