"""What the studies share: the fast MaxX-JTP trot, and episodes driven by a policy with the trot's labels."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from honeybadger_gym.gaits import FAMILIES, jtp_action

#: The fastest MaxX-JTP trot found at 5 Hz (``python -m studies.open_loop_gait --fix f=5.0``, search seed 1).
FAST_TROT: dict[str, float] = {"f": 5.0, "a1": 1.427, "a2": 2.5, "phi": 0.433, "b1": 0.048, "b2": -0.022,
                               "a0": 0.024, "p0": 0.1}

Policy = Callable[[np.ndarray, int], np.ndarray]


def gait_params(gait: dict[str, float]) -> list[float]:
    """The JTP family's parameters in ``honeybadger_gym.gaits.FAMILIES["jtp"]`` order.

    :param gait: the parameters by name (all eight).
    :return: their values, in order.
    :raises ValueError: a name missing or unknown.
    """
    names = FAMILIES["jtp"]["names"]
    if set(gait) != set(names):
        raise ValueError(f"a JTP gait needs exactly the parameters {', '.join(names)}; got {', '.join(gait)}")
    return [float(gait[name]) for name in names]


def episode(env: gym.Env, policy: Policy, params: Sequence[float] | None, seed: int,
            perturb: float = 0.0, noise: float = 0.0, rng: np.random.Generator | None = None) -> dict[str, Any]:
    """One episode driven by ``policy``, each step labelled with the open-loop trot's action at that time.

    :param env: the env (wrapped as ``gym.make`` gives it, so its time limit ends the episode).
    :param policy: ``(observation, step) -> action``.
    :param params: the trot the labels come from; None: no labels (``labels`` is empty).
    :param seed: the reset's seed.
    :param perturb: the share of steps whose action gets Gaussian noise (recording only).
    :param noise: that noise's standard deviation, in units of the action box.
    :param rng: the noise's generator (needed when ``perturb`` > 0).
    :return: ``observations`` and ``labels`` (arrays), ``vx`` (each step's forward velocity), ``fell``.
    """
    obs, _ = env.reset(seed=seed)
    dt = env.unwrapped.control_dt
    observations, labels, vx, fell, k = [], [], [], False, 0
    while True:
        action = policy(obs, k)
        if perturb and rng is not None and rng.random() < perturb:
            action = np.clip(action + noise * rng.standard_normal(action.shape), -1.0, 1.0)
        observations.append(obs)
        if params is not None:
            labels.append(jtp_action(params, k * dt))
        obs, _, terminated, truncated, info = env.step(action)
        vx.append(float(info["velocity"][0]))
        k += 1
        if terminated or truncated:
            fell = bool(info.get("fell"))
            break
    return {"observations": np.array(observations), "labels": np.array(labels), "vx": np.array(vx), "fell": fell}


def summary(runs: Sequence[dict[str, Any]], startup_steps: int) -> dict[str, Any]:
    """Speed figures of evaluation episodes.

    :param runs: :func:`episode` results.
    :param startup_steps: the steps of the start from standing that the steady speed leaves out.
    :return: each episode's whole-episode mean v_x (``whole``, as ``paper_sim.py``'s eval mean v_x), steady mean
        (``steady``), their medians and the falls.
    """
    whole = [float(r["vx"].mean()) for r in runs]
    steady = [float(r["vx"][startup_steps:].mean()) if len(r["vx"]) > startup_steps else 0.0 for r in runs]
    return {"whole": whole, "steady": steady, "whole_median": float(np.median(whole)),
            "steady_median": float(np.median(steady)), "falls": int(sum(r["fell"] for r in runs))}
