"""Env steps per second of every HoneyBadger env, against the raw MuJoCo rate of the same model.

The raw rate is the loop a MuJoCo user would write for the same physics: set the 12 joint targets
and ``mj_step`` the same number of substeps, on the env's own model and data, replaying the very
targets the env sent (recorded in an untimed pass with the same seed), so both simulate the same
motion. The actions are random around the nominal pose (uniform in +-``--action-scale``), a policy
exploring early in training. Both are measured in the same run, alternating, and the medians of
``--repeats`` runs are printed with their ratio (the goal: the env reaches at least 0.6 of the raw
rate). ``--domain-randomization default`` (or ``hard``) also times the env with that preset on the same actions,
alternating with the plain one, and prints the cost as the ratio of the two rates.

    python benchmarks/env_speed.py [--steps 2000] [--repeats 5] [--envs HoneyBadger-TrackX-JTP-v0 ...]
    python benchmarks/env_speed.py --domain-randomization default
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

import honeybadger_gym
from honeybadger_gym import constants as C


def env_rate(env: gym.Env, actions: np.ndarray, seed: int) -> float:
    """:return: env steps per second of ``env.step`` over ``actions`` (resets included)."""
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def recorded_targets(env: gym.Env, actions: np.ndarray, seed: int) -> np.ndarray:
    """:return: the joint targets the env's drives ended each step with (an untimed pass)."""
    env.reset(seed=seed)
    targets = []
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        targets.append(env.unwrapped.data.ctrl.copy())
        if terminated or truncated:
            env.reset()
    return np.array(targets)


def raw_rate(env: gym.Env, targets: np.ndarray, seed: int) -> float:
    """:return: steps per second of setting ``targets`` and ``mj_step`` with the env's model and substeps."""
    inner = env.unwrapped
    inner.reset(seed=seed)
    model, data, substeps = inner.model, inner.data, inner.n_substeps
    start = time.perf_counter()
    for target in targets:
        data.ctrl[:] = target
        mujoco.mj_step(model, data, nstep=substeps)
    return len(targets) / (time.perf_counter() - start)


def main() -> None:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="measurements per env (medians are printed)")
    parser.add_argument("--envs", nargs="+", default=list(honeybadger_gym.SIM_ENV_IDS), help="env ids")
    parser.add_argument("--action-scale", type=float, default=0.3, help="actions are uniform in +- this")
    parser.add_argument("--domain-randomization", choices=sorted(C.DOMAIN_RANDOMIZATION), default=None,
                        help="also time the env with this randomisation preset")
    args = parser.parse_args()

    preset = args.domain_randomization
    extra = f" {preset + ' DR steps/s':>20s} {'DR / plain':>10s}" if preset else ""
    print(f"{'env':28s} {'env steps/s':>12s} {'raw steps/s':>12s} {'ratio':>6s}{extra}   (medians of {args.repeats})")
    for env_id in args.envs:
        env = gym.make(env_id)
        randomised = gym.make(env_id, domain_randomization=preset) if preset else None
        shape = (args.steps, C.NUM_JOINTS)
        actions = np.random.default_rng(0).uniform(-args.action_scale, args.action_scale, shape).astype(np.float32)
        env_rates, raw_rates, dr_rates = [], [], []
        env_rate(env, actions[:100], seed=0)  # warm-up
        for repeat in range(args.repeats):
            targets = recorded_targets(env, actions, seed=repeat)
            env_rates.append(env_rate(env, actions, seed=repeat))
            raw_rates.append(raw_rate(env, targets, seed=repeat))
            if randomised is not None:
                dr_rates.append(env_rate(randomised, actions, seed=repeat))
        ratios = [e / r for e, r in zip(env_rates, raw_rates)]
        line = (f"{env_id:28s} {statistics.median(env_rates):12.0f} {statistics.median(raw_rates):12.0f} "
                f"{statistics.median(ratios):6.2f}")
        if randomised is not None:
            costs = [d / e for d, e in zip(dr_rates, env_rates)]
            line += f" {statistics.median(dr_rates):20.0f} {statistics.median(costs):10.2f}"
            randomised.close()
        print(line)
        env.close()


if __name__ == "__main__":
    main()
