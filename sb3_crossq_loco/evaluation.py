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

from honeybadger_gym.constants import STARTUP_STEPS
from sb3_crossq_loco.configs import load_hyperparams, merge_env_kwargs

#: The directions of :func:`compass`'s commands, from forward (+x) counter-clockwise.
COMPASS_DIRECTIONS: tuple[str, ...] = (
    "forward", "forward-left", "left", "back-left", "backward", "back-right", "right", "forward-right",
)


def compass(speed: float = 0.5) -> list[tuple[float, float]]:
    """The 8 compass commands at one speed: the omnidirectional task's evaluation (0.5 m/s in ``paper_sim.py``).

    :param speed: the commanded speed (m/s), positive.
    :return: the (v_x, v_y) commands, from forward counter-clockwise (:data:`COMPASS_DIRECTIONS`).
    """
    if not speed > 0:
        raise ValueError(f"a compass command needs a positive speed, got {speed}")
    return [(speed * math.cos(k * math.pi / 4), speed * math.sin(k * math.pi / 4)) for k in range(8)]


def evaluation_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env keywords of training as an evaluation takes them: with the curriculum off (the evaluation sets the
    commands itself; TrackXY-JTP is registered with it on).

    :param env_kwargs: the keywords the model was trained with (e.g. a zoo config's ``env_kwargs``).
    :return: a new dict of them, ``curriculum=False``.
    """
    return {**{k: v for k, v in env_kwargs.items() if k != "curriculum"}, "curriculum": False}


def config_evaluation_env_kwargs(env_id: str, config: str | Path = "crossq",
                                 overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env keywords a model trained from a zoo config is evaluated with: the config entry's, the training's
    overrides over them, the curriculum off (:func:`evaluation_env_kwargs`).

    :param env_id: the env (a real-robot id takes its simulated env's entry).
    :param config: the zoo config: a shipped one's name (``"crossq_symmetric"``) or a YAML file.
    :param overrides: env keywords the model was trained with over the config's (e.g. ``paper_sim.py
        --env-kwargs``), dict values merged key by key (:func:`~sb3_crossq_loco.configs.merge_env_kwargs`).
    :return: keywords of ``gym.make``.
    """
    return evaluation_env_kwargs(merge_env_kwargs(load_hyperparams(env_id, config)[1], overrides))


def along_across(vector: Any, direction: tuple[float, float]) -> tuple[Any, Any]:
    """A planar vector split along a direction and across it (positive across: to the direction's left).

    :param vector: an (x, y) pair, or an array of them ``(..., 2)``.
    :param direction: the direction as a unit vector (x, y), e.g. ``(cos(heading), sin(heading))``.
    :return: (along, across), each a float or an array of the vector's leading shape.
    """
    v = np.asarray(vector, dtype=float)
    ux, uy = direction
    return v[..., 0] * ux + v[..., 1] * uy, -v[..., 0] * uy + v[..., 1] * ux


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
    startup_steps: int = STARTUP_STEPS,
    trajectories: bool = False,
) -> dict[str, Any]:
    """Run the deterministic policy and measure velocity, tracking error, falls and smoothness.

    The "steady" figures leave out each episode's first ``startup_steps`` steps, the start from standing. The
    tracking error is per step, so a gait that tracks its command on average still pays its own speed ripple;
    ``mean_velocity_error`` is the error of the episode's mean velocity, with the ripple averaged out.

    :param model: a trained SB3 model (anything with ``predict``).
    :param env_id: the env to evaluate on.
    :param episodes: number of episodes (ignored when ``commands`` is given: one episode each).
    :param seed: the first episode's seed (episode i uses ``seed + i``).
    :param env_kwargs: keywords of ``gym.make``.
    :param commands: TrackXY: evaluate these commands (v_x, v_y), passed as ``reset(options=...)``.
    :param startup_steps: the steps at the start of each episode that the steady figures leave out (default: the
        first second at the envs' 40 Hz).
    :param trajectories: also keep every episode's steps (``trajectories`` in the summary).
    :return: a summary:

        - ``mean_vx``, ``mean_vy``, ``max_vx`` (m/s) over every step, ``steady_vx`` (m/s, after the start-up; None
          if no episode lasted longer);
        - ``tracking_error``: the mean per-step ``|v_xy - command|`` (m/s; None for MaxX), ``steady_tracking_error``:
          the same after the start-up, ``mean_velocity_error``: the mean over episodes of ``|mean v_xy after the
          start-up - command|`` (both None for MaxX, or if no episode outlasted the start-up);
        - ``yaw_drift_deg``: the mean ``|total heading change|`` of an episode, unwrapped (:func:`turned`); None if the
          env's ``info`` has no ``heading``, as the real robot's;
        - ``lateral_drift``: without ``commands``, the mean sideways displacement per metre walked along the start
          heading (episodes that walked more than 0.1 m; None without ``info["position"]`` and ``heading``);
        - ``falls``, ``safety_triggers``, ``action_rate`` (mean squared action-rate norm), ``mean_episode_steps``;
        - ``early_ends``: each episode a fall or a safety trigger ended (``episode``, ``steps``, ``cause``);
        - with ``commands``, ``per_command``: each command's ``tracking_error``, ``steady_tracking_error``,
          ``mean_velocity_error``, ``mean_velocity`` (the (v_x, v_y) it walked after the start-up; these three None
          if the episode ended within the start-up) and ``steps``;
        - where the env estimates the velocity (``velocity_source="estimated"``: ``info["velocity_estimate"]``
          beside the true ``info["velocity"]``; the real env against the twin: its estimate ``info["velocity"]``
          beside the twin's truth ``info["true_velocity"]``, which the other figures then read), ``estimate``:
          ``mean_vx`` and ``tracking_error`` as the policy saw them, and the estimate's ``bias`` and ``rms`` of
          (v_x, v_y) against the truth after the start-up (m/s); None otherwise;
        - with ``trajectories``, ``trajectories``: per episode ``actions`` ``(steps, action_dim)``, ``velocity``
          ``(steps, 2)`` (m/s, body frame), and, if the env's ``info`` has them, ``heading`` ``(steps + 1,)`` (rad)
          and ``position`` ``(steps + 1, 2)`` (m, world frame; both from the reset on, else None).
    """
    if startup_steps < 0:
        raise ValueError(f"startup_steps must be 0 or more, got {startup_steps}")
    env = gym.make(env_id, **(env_kwargs or {}))
    plan: list[dict[str, Any] | None] = (
        [{"command": c} for c in commands] if commands is not None else [None] * episodes
    )
    velocities, steady_vx, errors, steady_errors, mean_errors = [], [], [], [], []
    rates, lengths, per_command, drifts, laterals = [], [], [], [], []
    early_ends: list[dict[str, Any]] = []
    kept: list[dict[str, Any]] = []
    estimated, estimate_errors, estimate_residuals = [], [], []  # (where the env estimates the velocity)
    falls = safety = 0
    tracks = "MaxX" not in env_id
    for i, options in enumerate(plan):
        obs, info = env.reset(seed=seed + i, options=options)
        headings = [info["heading"]] if "heading" in info else None
        start = info["position"][:2].copy() if "position" in info and headings is not None else None
        done, steps, episode_errors, episode_velocities = False, 0, [], []
        episode_actions: list[np.ndarray] = []
        positions = [info["position"][:2].copy()] if trajectories and "position" in info else None
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done, steps = terminated or truncated, steps + 1
            if trajectories:
                episode_actions.append(np.array(action, dtype=float))
                if positions is not None:
                    positions.append(info["position"][:2].copy())
            if headings is not None:
                headings.append(info["heading"])
            # the truth: the twin's where the real env has it (its "velocity" is then the estimate), else the sim's
            velocity = np.asarray(info.get("true_velocity", info["velocity"])[:2], dtype=float)
            episode_velocities.append(velocity)
            rates.append(info["action_rate"])
            if tracks:
                episode_errors.append(float(np.linalg.norm(velocity - info["command"])))
            seen_velocity = info.get("velocity_estimate", info["velocity"] if "true_velocity" in info else None)
            if seen_velocity is not None:
                seen = np.asarray(seen_velocity[:2], dtype=float)
                estimated.append(seen)
                if tracks:
                    estimate_errors.append(float(np.linalg.norm(seen - info["command"])))
                if steps > startup_steps:
                    estimate_residuals.append(seen - velocity)
        velocities.extend(episode_velocities)
        steady = np.array(episode_velocities[startup_steps:]).reshape(-1, 2)
        steady_vx.extend(steady[:, 0].tolist())
        errors.extend(episode_errors)
        steady_error = mean_error = mean_velocity = None
        if tracks and len(steady):
            episode_steady_errors = episode_errors[startup_steps:]
            mean_velocity = steady.mean(axis=0)
            steady_error = float(np.mean(episode_steady_errors))
            mean_error = float(np.linalg.norm(mean_velocity - info["command"]))
            steady_errors.extend(episode_steady_errors)
            mean_errors.append(mean_error)
        if headings is not None:
            drifts.append(abs(math.degrees(turned(headings))))
            if start is not None:
                heading0 = headings[0]
                along, across = along_across(info["position"][:2] - start, (math.cos(heading0), math.sin(heading0)))
                if along > 0.1:
                    laterals.append(abs(across) / along)
        fell, trigger = bool(info.get("fell", False)), info.get("safety_trigger")
        falls += int(fell)
        safety += int(trigger is not None)
        if terminated:
            cause = info.get("fall_cause") or trigger
            early_ends.append({"episode": i, "steps": steps, "cause": f"fall: {cause}" if fell else f"safety: {cause}"})
        lengths.append(steps)
        if trajectories:
            kept.append({"actions": np.array(episode_actions), "velocity": np.array(episode_velocities),
                         "heading": None if headings is None else np.array(headings),
                         "position": None if positions is None else np.array(positions)})
        if options is not None:
            per_command.append({"command": [float(c) for c in options["command"]],
                                "tracking_error": float(np.mean(episode_errors)),
                                "steady_tracking_error": steady_error, "mean_velocity_error": mean_error,
                                "mean_velocity": None if mean_velocity is None else mean_velocity.tolist(),
                                "steps": steps})
    env.close()
    v = np.array(velocities)
    summary: dict[str, Any] = {
        "env": env_id,
        "episodes": len(plan),
        "mean_vx": float(v[:, 0].mean()),
        "mean_vy": float(v[:, 1].mean()),
        "max_vx": float(v[:, 0].max()),
        "steady_vx": float(np.mean(steady_vx)) if steady_vx else None,
        "tracking_error": float(np.mean(errors)) if errors else None,
        "steady_tracking_error": float(np.mean(steady_errors)) if steady_errors else None,
        "mean_velocity_error": float(np.mean(mean_errors)) if mean_errors else None,
        "yaw_drift_deg": float(np.mean(drifts)) if drifts else None,
        "lateral_drift": float(np.mean(laterals)) if laterals and commands is None else None,
        "falls": falls,
        "safety_triggers": safety,
        "action_rate": float(np.mean(rates)),
        "mean_episode_steps": float(np.mean(lengths)),
        "early_ends": early_ends,
        "estimate": None,
    }
    if estimated:
        residuals = np.array(estimate_residuals).reshape(-1, 2)
        summary["estimate"] = {
            "mean_vx": float(np.array(estimated)[:, 0].mean()),
            "tracking_error": float(np.mean(estimate_errors)) if estimate_errors else None,
            "bias": residuals.mean(axis=0).tolist() if len(residuals) else None,
            "rms": np.sqrt((residuals ** 2).mean(axis=0)).tolist() if len(residuals) else None,
        }
    if per_command:
        summary["per_command"] = per_command
    if trajectories:
        summary["trajectories"] = kept
    return summary


def read_monitor(path: str | Path) -> list[dict[str, Any]]:
    """Episodes from an SB3 ``Monitor`` CSV file (``*.monitor.csv``).

    :param path: the file.
    :return: one dict per episode: ``return``, ``length``, ``time`` (s since the start), ``step``
        (env steps at its end) and, when the Monitor logged them, ``fell``, ``fall_cause`` and ``safety_trigger``
        (the env's ``info`` at the episode's end; a cause is a string such as ``"tilt"`` or
        ``"joint_limit:fr_j1"``, or None).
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
        for cause in ("fall_cause", "safety_trigger"):
            if cause in row:
                episode[cause] = row[cause] if row[cause] not in ("", "None") else None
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
