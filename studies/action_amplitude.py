"""How much of a JTP gait's speed is its amplitude: the open-loop trot held inside the box, trained policies stretched.

A tanh-squashed policy's deterministic action, tanh(mean), reaches the action box's edge only as its mean goes to
infinity, so a policy that has learnt a bang-bang trot may still stop short of the edge. This script measures what
that costs, in the evaluation's env (the config's env keywords, the default reset noise and random action delays):

- the open-loop trot (``studies.common.FAST_TROT`` by default) with its actions clipped to +-L, for each limit L;
- each trained model given, with its deterministic action a sent as clip(g a, -1, 1), for each gain g (g = 1 is
  the model as trained; g > 1 moves its bang-bang actions out to the edge and leaves its small ones nearly alone).

Each figure is the median over the episodes of the whole-episode mean forward velocity (``paper_sim.py``'s eval
mean v_x), with the share of j1 and j2 actions at the box's edge (|a| >= 0.99) and the falls.

    python -m studies.action_amplitude --models logs/MaxX-JTP_s6.zip --png amplitude.png
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym.constants import STARTUP_STEPS
from honeybadger_gym.gaits import jtp_action
from sb3_crossq_loco.configs import json_keywords, load_hyperparams
from studies.common import FAST_TROT, episode, gait_params, summary

Policy = Callable[[np.ndarray, int], np.ndarray]


def measure(env: gym.Env, policy: Policy, seeds: Sequence[int]) -> dict[str, Any]:
    """Run ``policy`` on the episodes of ``seeds``.

    :param env: the evaluation's env.
    :param policy: ``(observation, step) -> action`` (the action as sent, in [-1, 1]).
    :param seeds: the reset seeds.
    :return: ``speed`` (median whole-episode mean v_x, m/s), ``speeds`` (each episode's), ``edge`` (share of the
        j1 and j2 actions sent with |a| >= 0.99) and ``falls``.
    """
    sent: list[np.ndarray] = []

    def recorded(obs: np.ndarray, k: int) -> np.ndarray:
        action = policy(obs, k)
        sent.append(action)
        return action

    result = summary([episode(env, recorded, None, seed) for seed in seeds], STARTUP_STEPS)
    joints = np.abs(np.array(sent)).reshape(-1, 4, 3)[:, :, 1:]
    return {"speed": result["whole_median"], "speeds": result["whole"], "edge": float((joints >= 0.99).mean()),
            "falls": result["falls"]}


def clipped_trot(params: Sequence[float], limit: float, dt: float) -> Policy:
    """The open-loop trot with its actions clipped to +-``limit``.

    :param params: the trot (``open_loop_gait`` JTP family).
    :param limit: the clip, in (0, 1].
    :param dt: the control period (s).
    :return: the policy.
    """
    return lambda _obs, k: np.clip(jtp_action(params, k * dt), -limit, limit)


def stretched(predict: Callable[[np.ndarray], np.ndarray], gain: float) -> Policy:
    """A policy's deterministic action times ``gain``, clipped to [-1, 1].

    :param predict: observation -> the policy's deterministic action.
    :param gain: the stretch, > 0.
    :return: the policy.
    """
    return lambda obs, _k: np.clip(gain * predict(obs), -1.0, 1.0)


def plot(trot: dict[float, dict[str, Any]], models: dict[str, dict[float, dict[str, Any]]], path: Path) -> None:
    """Speed against the trot's limit and against each model's stretch, side by side.

    :param trot: limit -> :func:`measure` result.
    :param models: model name -> gain -> :func:`measure` result.
    :param path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    limits = sorted(trot)
    left.plot(limits, [trot[x]["speed"] for x in limits], "o-", color="k")
    left.set(xlabel="the open-loop trot's actions clipped to +-L", ylabel="eval mean v_x (m/s)",
             title="open-loop trot, held inside the box")
    for name, results in models.items():
        gains = sorted(results)
        right.plot(gains, [results[g]["speed"] for g in gains], "o-", label=name)
    right.set(xlabel="gain g on the policy's deterministic action", title="trained policies, stretched")
    if models:
        right.legend(fontsize=8)
    for ax in (left, right):
        ax.axhline(1.5, color="grey", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    left.text(limits[0], 1.5, " the paper's 1.5 m/s", va="bottom", fontsize=8, color="grey")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    """Measure the trot at each limit and each model at each gain; print, and plot if asked."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HoneyBadger-MaxX-JTP-v0")
    parser.add_argument("--gait", type=json_keywords, default=FAST_TROT, help="the JTP trot's parameters, as JSON")
    parser.add_argument("--limits", type=float, nargs="+", default=[1.0, 0.97, 0.93, 0.9, 0.85, 0.8])
    parser.add_argument("--models", type=Path, nargs="*", default=[], help="saved CrossQ models (.zip)")
    parser.add_argument("--gains", type=float, nargs="+", default=[1.0, 1.05, 1.1, 1.2, 1.5])
    parser.add_argument("--episodes", type=int, default=5, help="evaluation episodes per figure")
    parser.add_argument("--png", type=Path, default=None, help="write the plot here")
    args = parser.parse_args()
    if any(not 0 < x <= 1 for x in args.limits) or any(g <= 0 for g in args.gains) or args.episodes < 1:
        parser.error("need limits in (0, 1], positive gains and --episodes >= 1")
    missing = [str(m) for m in args.models if not m.is_file()]
    if missing:
        parser.error(f"no such model: {', '.join(missing)}")
    try:
        params = gait_params(args.gait)
    except ValueError as error:
        parser.error(f"--gait: {error}")
    th.set_num_threads(1)
    env = gym.make(args.env, **load_hyperparams(args.env)[1])
    if env.unwrapped.control != "jtp":
        parser.error(f"{args.env} is not a JTP env")
    seeds = [10_000 + i for i in range(args.episodes)]  # the evaluation's reset seeds
    dt = env.unwrapped.control_dt

    def show(label: str, result: dict[str, Any]) -> None:
        print(f"{label}: eval mean v_x median {result['speed']:.3f} m/s "
              f"({', '.join(f'{v:.2f}' for v in result['speeds'])}); j1, j2 at the edge {result['edge']:.0%}; "
              f"falls {result['falls']} of {len(seeds)}", flush=True)

    trot = {}
    for limit in args.limits:
        trot[limit] = measure(env, clipped_trot(params, limit, dt), seeds)
        show(f"open-loop trot clipped to +-{limit:g}", trot[limit])
    from sb3_crossq_loco import CrossQ

    models: dict[str, dict[float, dict[str, Any]]] = {}
    for path in args.models:
        model = CrossQ.load(path, device="cpu")

        def predict(obs: np.ndarray, model: CrossQ = model) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

        models[path.stem] = {}
        for gain in args.gains:
            models[path.stem][gain] = measure(env, stretched(predict, gain), seeds)
            show(f"{path.stem}, action x {gain:g}", models[path.stem][gain])
    if args.png is not None:
        plot(trot, models, args.png)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
