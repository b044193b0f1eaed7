"""Can a policy of the paper's form walk an open-loop trot? Behaviour cloning of a JTP gait into a memoryless MLP.

``open_loop_gait.py`` finds the fastest periodic trot of an env's action space, but that trot keeps time with a
clock. The paper's JTP policy sees only the observation: no clock, no history. So the open-loop trot's speed is an
upper bound for the trained policies only if a policy of that form can walk it. This script asks that directly: it
records the trot in the evaluation's env (the config's env keywords, the default reset noise and random action
delays), clones it into an MLP of the actor's shape (two hidden layers of 256, ReLU, tanh onto the action box) by
supervised regression on the observations, and runs the clone deterministically, closed loop, on the same
episodes as the trot itself (the baseline, measured in the same run).

While recording, a share of the steps (``--perturb``) sends the trot's action plus Gaussian noise instead of the
trot's action, so that the clone also sees states just off the trot; the label is always the trot's own action.
With ``--dagger N``, N rounds follow in which the clone drives and every state it visits is labelled with the
trot's action at that time of the episode; the clone is then retrained on everything recorded.

    python -m studies.clone_gait                       # the 5 Hz MaxX-JTP trot of results/notebook.md
    python -m studies.clone_gait --gait '{"f": 4.0, "a1": 1.5, "a2": 2.0, "phi": 0.3, "b1": 0, "b2": 0,
                                             "a0": 0, "p0": 0}'
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch as th

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C
from honeybadger_gym.gaits import jtp_action
from sb3_crossq_loco.configs import json_keywords, load_hyperparams
from studies.common import FAST_TROT, episode, gait_params, summary


def make_mlp(n_obs: int, n_act: int, hidden: Sequence[int] = (256, 256)) -> th.nn.Sequential:
    """An MLP of the actor's shape: ReLU hidden layers, tanh onto the action box.

    :param n_obs: observation size.
    :param n_act: action size.
    :param hidden: hidden layer widths.
    :return: the network.
    """
    layers: list[th.nn.Module] = []
    width = n_obs
    for h in hidden:
        layers += [th.nn.Linear(width, h), th.nn.ReLU()]
        width = h
    return th.nn.Sequential(*layers, th.nn.Linear(width, n_act), th.nn.Tanh())


def fit(net: th.nn.Module, observations: np.ndarray, labels: np.ndarray, updates: int, seed: int,
        batch_size: int = 256, lr: float = 1e-3) -> float:
    """Regress ``net`` onto the labels (mean squared error), in place.

    :param net: the network.
    :param observations: inputs, one row per step.
    :param labels: the actions to imitate, in [-1, 1].
    :param updates: gradient steps.
    :param seed: seeds the minibatches.
    :param batch_size: minibatch size.
    :param lr: Adam's learning rate.
    :return: the mean squared error over all the data after training.
    """
    x, y = th.as_tensor(observations, dtype=th.float32), th.as_tensor(labels, dtype=th.float32)
    optimiser = th.optim.Adam(net.parameters(), lr=lr)
    generator = th.Generator().manual_seed(seed)
    for _ in range(updates):
        index = th.randint(len(x), (min(batch_size, len(x)),), generator=generator)
        loss = th.nn.functional.mse_loss(net(x[index]), y[index])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with th.no_grad():
        return float(th.nn.functional.mse_loss(net(x), y))


def main() -> None:
    """Record the trot, clone it, and run the clone against the trot on the same evaluation episodes."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HoneyBadger-MaxX-JTP-v0")
    parser.add_argument("--gait", type=json_keywords, default=FAST_TROT,
                        help="the JTP trot's eight parameters, as JSON (default: the 5 Hz MaxX-JTP trot)")
    parser.add_argument("--episodes", type=int, default=20, help="recorded episodes of the trot")
    parser.add_argument("--perturb", type=float, default=0.2, help="share of recorded steps given action noise")
    parser.add_argument("--noise", type=float, default=0.3, help="that noise's standard deviation (action box units)")
    parser.add_argument("--dagger", type=int, default=0, help="rounds in which the clone drives and is relabelled")
    parser.add_argument("--updates", type=int, default=5000, help="gradient steps per fit")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not 0 <= args.perturb <= 1 or args.noise < 0 or args.episodes < 1 or args.eval_episodes < 1:
        parser.error("need 0 <= --perturb <= 1, --noise >= 0, --episodes >= 1 and --eval-episodes >= 1")
    try:
        params = gait_params(args.gait)
    except ValueError as error:
        parser.error(f"--gait: {error}")
    th.manual_seed(args.seed)
    th.set_num_threads(1)
    env = gym.make(args.env, **load_hyperparams(args.env)[1])
    if env.unwrapped.control != "jtp":
        parser.error(f"{args.env} is not a JTP env: the clone imitates a trot of joint targets")
    rng = np.random.default_rng(args.seed)
    dt = env.unwrapped.control_dt

    def trot(_obs: np.ndarray, k: int) -> np.ndarray:
        return jtp_action(params, k * dt)

    recorded = [episode(env, trot, params, args.seed * 1000 + i, args.perturb, args.noise, rng)
                for i in range(args.episodes)]
    obs = np.concatenate([r["observations"] for r in recorded])
    labels = np.concatenate([r["labels"] for r in recorded])
    net = make_mlp(obs.shape[1], labels.shape[1])

    def clone(o: np.ndarray, _k: int) -> np.ndarray:
        with th.no_grad():
            return net(th.as_tensor(o, dtype=th.float32)).numpy().astype(np.float64)

    print(f"{args.env}: cloning the trot {json.dumps(args.gait)} from {len(obs)} recorded steps "
          f"({args.perturb:.0%} of them with action noise of {args.noise:g})", flush=True)
    error = fit(net, obs, labels, args.updates, args.seed)
    print(f"fit: mean squared error {error:.4f} (action box units)", flush=True)
    for round_ in range(args.dagger):
        driven = [episode(env, clone, params, args.seed * 1000 + 500 + round_ * args.episodes + i)
                  for i in range(args.episodes)]
        obs = np.concatenate([obs, *[r["observations"] for r in driven]])
        labels = np.concatenate([labels, *[r["labels"] for r in driven]])
        error = fit(net, obs, labels, args.updates, args.seed + round_ + 1)
        speeds = ", ".join(f"{r['vx'].mean():.2f}" for r in driven)
        print(f"DAgger round {round_ + 1}: the clone drove at {speeds} m/s; refit on {len(obs)} steps, "
              f"mean squared error {error:.4f}", flush=True)
    seeds = [10_000 + i for i in range(args.eval_episodes)]  # the evaluation's reset seeds
    for label, policy in (("open-loop trot (baseline)", trot), ("its memoryless clone", clone)):
        result = summary([episode(env, policy, None, s) for s in seeds], C.STARTUP_STEPS)
        print(f"{label}: whole-episode mean v_x median {result['whole_median']:.3f} m/s "
              f"({', '.join(f'{v:.2f}' for v in result['whole'])}); after the first second "
              f"{result['steady_median']:.3f}; falls {result['falls']} of {len(seeds)}", flush=True)


if __name__ == "__main__":
    main()
