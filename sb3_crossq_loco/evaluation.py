"""Evaluation and plots of locomotion policies: the figures the paper reports, for any SB3 model.

The envs report their figures in ``info`` (``velocity``, ``command``, ``fell``, ``action_rate``);
these helpers only read them, so they work with any algorithm and any env that does the same.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm


def turned(headings: Sequence[float]) -> float:
    """The total heading change of a sequence of headings, unwrapped (a full turn is 2 pi, not 0).

    :param headings: headings (rad, each in (-pi, pi]), one per step, consecutive steps less than pi apart.
    :return: the signed sum of the step-to-step changes, rad.
    """
    return float(sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(headings, headings[1:])))


def evaluate_locomotion(
    model: BaseAlgorithm,
    env_id: str,
    episodes: int = 3,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    commands: Sequence[tuple[float, float]] | None = None,
) -> dict[str, Any]:
    """Run the deterministic policy and measure velocity, tracking error, falls and smoothness.

    :param model: a trained SB3 model (anything with ``predict``).
    :param env_id: the env to evaluate on.
    :param episodes: number of episodes (ignored when ``commands`` is given: one episode each).
    :param seed: the first episode's seed (episode i uses ``seed + i``).
    :param env_kwargs: keywords of ``gym.make``.
    :param commands: TrackXY: evaluate these commands (v_x, v_y), passed as ``reset(options=...)``.
    :return: a summary: ``mean_vx``, ``mean_vy``, ``max_vx`` (m/s), ``tracking_error`` (mean
        |v_xy - command| in m/s, None for MaxX), ``falls``, ``safety_triggers``, ``action_rate`` (mean
        squared action-rate norm), ``mean_episode_steps``, ``yaw_drift_deg`` (the mean |total heading change| of an
        episode, unwrapped, :func:`turned`; None if the env's ``info`` has no ``heading``, as the real robot's) and,
        with ``commands``, ``per_command`` errors.
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    plan: list[dict[str, Any] | None] = (
        [{"command": c} for c in commands] if commands is not None else [None] * episodes
    )
    velocities, errors, rates, lengths, per_command, drifts = [], [], [], [], [], []
    falls = safety = 0
    tracks = "MaxX" not in env_id
    for i, options in enumerate(plan):
        obs, info = env.reset(seed=seed + i, options=options)
        headings = [info["heading"]] if "heading" in info else None
        done, steps, episode_errors = False, 0, []
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done, steps = terminated or truncated, steps + 1
            if headings is not None:
                headings.append(info["heading"])
            velocities.append(info["velocity"][:2])
            rates.append(info["action_rate"])
            if tracks:
                episode_errors.append(float(np.linalg.norm(info["velocity"][:2] - info["command"])))
        if headings is not None:
            drifts.append(abs(math.degrees(turned(headings))))
        falls += int(info.get("fell", False))
        safety += int(info.get("safety_trigger") is not None)
        lengths.append(steps)
        errors.extend(episode_errors)
        if options is not None:
            per_command.append({"command": list(options["command"]), "tracking_error": float(np.mean(episode_errors))})
    env.close()
    v = np.array(velocities)
    summary: dict[str, Any] = {
        "env": env_id,
        "episodes": len(plan),
        "mean_vx": float(v[:, 0].mean()),
        "mean_vy": float(v[:, 1].mean()),
        "max_vx": float(v[:, 0].max()),
        "tracking_error": float(np.mean(errors)) if errors else None,
        "falls": falls,
        "safety_triggers": safety,
        "action_rate": float(np.mean(rates)),
        "mean_episode_steps": float(np.mean(lengths)),
        "yaw_drift_deg": float(np.mean(drifts)) if drifts else None,
    }
    if per_command:
        summary["per_command"] = per_command
    return summary


def read_monitor(path: str | Path) -> list[dict[str, float]]:
    """Episodes from an SB3 ``Monitor`` CSV file (``*.monitor.csv``).

    :param path: the file.
    :return: one dict per episode: ``return``, ``length``, ``time`` (s since the start), ``step``
        (env steps at its end) and, when the Monitor logged it, ``fell``.
    """
    with open(path, encoding="utf-8") as f:
        f.readline()  # the JSON header line
        rows = list(csv.DictReader(f))
    episodes, step = [], 0
    for row in rows:
        step += int(row["l"])
        episode = {"return": float(row["r"]), "length": int(row["l"]), "time": float(row["t"]), "step": step}
        if "fell" in row:
            episode["fell"] = row["fell"] == "True"
        episodes.append(episode)
    return episodes


def plot_learning_curve(episodes: list[dict[str, Any]], path: str | Path, title: str) -> None:
    """Episode return over env steps, with its running mean and the falls marked, to a PNG.

    :param episodes: from :func:`read_monitor` (``step``, ``return`` and optionally ``fell``).
    :param path: the PNG to write.
    :param title: the figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    if episodes:
        steps = np.array([e["step"] for e in episodes])
        returns = np.array([e["return"] for e in episodes])
        fell = np.array([bool(e.get("fell", False)) for e in episodes])
        ax.plot(steps, returns, ".", alpha=0.4, label="episode return")
        window = max(1, len(returns) // 10)
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1 :], smooth, "-", label=f"running mean of {window}")
        if fell.any():
            ax.plot(steps[fell], returns[fell], "x", color="tab:red", label=f"falls ({int(fell.sum())})")
        ax.legend(loc="lower right")
    ax.set_xlabel("env steps")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
