"""What gait a trained policy walks: its stepping frequency, how much of the action box it uses, and how fast.

A policy's figure in ``results/notebook.md`` says how fast it walks, not why it walks no faster. This script runs a
saved model deterministically (as ``paper_sim.py``'s evaluation does) and reads its actions after the start from
standing: the dominant frequency of the gait (the peak of the actions' summed spectrum, with the period in control
steps, since a policy's limit cycle can lock to the control rate), each joint's half range and mean in units of the
action box, and how often each joint's action sits at the box's edge. Beside ``open_loop_gait.py`` (the fastest
open-loop trot the action space allows) it tells a policy that is at the env's ceiling from one that settled in a
slower gait. JTP's actions are joint offsets; the CPG's are foot offsets (x, y, z) on top of its own trot clock, whose
frequency is fixed, so for the CPG the frequency read is the offsets'. A TrackXY model is run at the command given
with ``--command VX VY`` (m/s, body frame; required for TrackXY, refused by the forward tasks), with the training's
curriculum left out as in ``paper_sim.py``'s evaluation.

    python benchmarks/paper_sim.py --envs HoneyBadger-MaxX-JTP-v0 --seeds 6 --models models
    python -m studies.policy_gait models/HoneyBadger-MaxX-JTP-v0_s6.zip --env HoneyBadger-MaxX-JTP-v0 --png gait.png
    python -m studies.policy_gait models/HoneyBadger-TrackXY-CPG-v0_s0.zip --env HoneyBadger-TrackXY-CPG-v0 \
        --command 0 0.5 --path-png path.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import json_keywords
from sb3_crossq_loco.evaluation import along_across, config_evaluation_env_kwargs, evaluate_locomotion

#: An action at least this far out (of the box's [-1, 1]) counts as at the box's edge.
SATURATED = 0.95


def gait_figures(actions: np.ndarray, control_hz: float = C.CONTROL_FREQUENCY) -> dict[str, Any]:
    """The gait figures of a sequence of actions.

    :param actions: ``(steps, action_dim)`` actions in [-1, 1], one per control step (the start already left out).
    :param control_hz: the control frequency (Hz).
    :return: ``frequency_hz`` (the peak of the summed amplitude spectrum of the mean-free actions, the zero
        frequency excluded; None for actions that never change), ``period_steps`` (control steps per gait cycle at
        that frequency), ``half_range`` and ``mean`` per action (half the 5 to 95 % range, and the mean, in units of
        the box) and ``saturated`` per action and ``saturated_all`` (the fraction of steps at ``|a| >= SATURATED``).
    """
    a = np.asarray(actions, dtype=float)
    if a.ndim != 2 or a.shape[0] < 4:
        raise ValueError(f"gait_figures needs (steps >= 4, action_dim) actions, got shape {a.shape}")
    spectrum = np.abs(np.fft.rfft(a - a.mean(axis=0), axis=0)).sum(axis=1)
    freqs = np.fft.rfftfreq(a.shape[0], d=1.0 / control_hz)
    frequency = None
    if spectrum[1:].max() > 1e-9 * a.shape[0]:
        frequency = float(freqs[1 + int(np.argmax(spectrum[1:]))])
    saturated = np.abs(a) >= SATURATED
    return {
        "frequency_hz": frequency,
        "period_steps": control_hz / frequency if frequency else None,
        "half_range": ((np.percentile(a, 95, axis=0) - np.percentile(a, 5, axis=0)) / 2).tolist(),
        "mean": a.mean(axis=0).tolist(),
        "saturated": saturated.mean(axis=0).tolist(),
        "saturated_all": float(saturated.mean()),
    }


def mirror_figures(actions: np.ndarray, action_perm: np.ndarray, action_sign: np.ndarray,
                   max_lag: int | None = None) -> dict[str, Any]:
    """How a sequence of actions relates to its left-right mirror image ``M a = sign * a[perm]``.

    A symmetric gait that moves both sides together (a bound, a pronk) has ``a(t) = M a(t)``; a trot whose second
    half-cycle mirrors the first has ``a(t + T/2) = M a(t)``, so its yaw in one half is undone in the other. A turning
    gait has neither.

    :param actions: ``(steps, action_dim)`` actions in [-1, 1] (the start already left out).
    :param action_perm: the action mirror's permutation.
    :param action_sign: the action mirror's signs.
    :param max_lag: the longest lag tried (control steps; default: half the sequence).
    :return: ``residual_at_0`` (mean |a(t) - M a(t)|, in units of the box), ``mirror_lag_steps`` (the lag k >= 1
        with the smallest mean |a(t + k) - M a(t)|) and ``mirror_residual`` (that mean).
    """
    a = np.asarray(actions, dtype=float)
    perm, sign = np.asarray(action_perm), np.asarray(action_sign, dtype=float)
    if a.ndim != 2 or a.shape[0] < 4 or perm.shape != (a.shape[1],) or sign.shape != (a.shape[1],):
        raise ValueError(f"mirror_figures needs (steps >= 4, action_dim) actions and action_dim-long maps, got "
                         f"actions {a.shape}, perm {perm.shape}, sign {sign.shape}")
    mirrored = a[:, perm] * sign
    max_lag = min(max_lag or a.shape[0] // 2, a.shape[0] - 2)
    residuals = [float(np.abs(a[k:] - mirrored[:a.shape[0] - k]).mean()) for k in range(max_lag + 1)]
    lag = 1 + int(np.argmin(residuals[1:]))
    return {"residual_at_0": residuals[0], "mirror_lag_steps": lag, "mirror_residual": residuals[lag]}


def rollout(model: CrossQ, env_id: str, env_kwargs: dict[str, Any], seed: int,
            command: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """One deterministic episode, through :func:`~sb3_crossq_loco.evaluation.evaluate_locomotion`.

    :param model: the trained model.
    :param env_id: the env.
    :param env_kwargs: its keywords.
    :param seed: the episode's seed.
    :param command: TrackXY: the episode's command (v_x, v_y) (m/s, body frame); None for the forward tasks.
    :return: the actions ``(steps, action_dim)``, the planar velocities ``(steps, 2)`` (m/s, body frame), the
        yaw drift (deg, the |total heading change| of the episode, unwrapped) and the trunk's path on the ground
        ``(steps + 1, 2)`` (m), from the start and in the start's heading frame (x ahead, y to the left).
    """
    summary = evaluate_locomotion(model, env_id, episodes=1, seed=seed, env_kwargs=env_kwargs, trajectories=True,
                                  commands=None if command is None else [command])
    episode = summary["trajectories"][0]
    heading0, positions = episode["heading"][0], episode["position"]
    path = np.stack(along_across(positions - positions[0], (math.cos(heading0), math.sin(heading0))), axis=-1)
    return episode["actions"], episode["velocity"], summary["yaw_drift_deg"], path


def plot_paths(paths: list[np.ndarray], labels: list[str], path: Path, title: str) -> None:
    """Draw each episode's path on the ground, from the start, in the start's heading frame (equal axes).

    :param paths: ``(steps + 1, 2)`` per episode (:func:`rollout`).
    :param labels: one label per episode.
    :param path: the PNG to write.
    :param title: the figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.4))
    for xy, label in zip(paths, labels):
        ax.plot(xy[:, 0], xy[:, 1], label=label)
    ax.plot(0, 0, "ko", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x along the start heading (m)")
    ax.set_ylabel("y to its left (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=60)
    plt.close(fig)


def plot(actions: np.ndarray, names: list[str], path: Path, title: str, control_hz: float) -> None:
    """Draw two seconds of a leg's worth of actions per panel (the last two seconds of the episode).

    :param actions: ``(steps, action_dim)``.
    :param names: one name per action.
    :param path: the PNG to write.
    :param title: the figure's title.
    :param control_hz: the control frequency (Hz).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window = actions[-int(2 * control_hz):]
    t = np.arange(len(window)) / control_hz
    legs = [names[i:i + 3] for i in range(0, len(names), 3)]
    fig, axes = plt.subplots(len(legs), 1, figsize=(7, 1.4 * len(legs)), sharex=True)
    for k, (ax, leg) in enumerate(zip(np.atleast_1d(axes), legs)):
        for j, name in enumerate(leg):
            ax.plot(t, window[:, 3 * k + j], marker=".", label=name)
        ax.axhline(1.0, color="grey", lw=0.5)
        ax.axhline(-1.0, color="grey", lw=0.5)
        ax.set_ylim(-1.1, 1.1)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    np.atleast_1d(axes)[-1].set_xlabel("time (s), the episode's last 2 s")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=60)
    plt.close(fig)


def main() -> None:
    """Run the model, print its gait figures per episode, optionally draw the last one."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", type=Path, help="a saved CrossQ model (.zip)")
    parser.add_argument("--env", default="HoneyBadger-MaxX-JTP-v0")
    parser.add_argument("--seeds", type=int, nargs="+", default=[10_000], help="episode seeds")
    parser.add_argument("--png", type=Path, default=None, help="draw the last episode's actions here")
    parser.add_argument("--path-png", type=Path, default=None, help="draw every episode's path on the ground here")
    parser.add_argument("--command", type=float, nargs=2, default=None, metavar=("VX", "VY"),
                        help="TrackXY: the command (v_x, v_y) to walk, m/s, body frame (required for TrackXY)")
    parser.add_argument("--config", default="crossq",
                        help="the zoo config the model was trained with (a shipped one's name or a YAML file): "
                             "its env keywords, without the curriculum")
    parser.add_argument("--env-kwargs", type=json_keywords, default={},
                        help="env keywords over the config's, as JSON (e.g. '{\"observation_noise\": \"robot\"}')")
    args = parser.parse_args()
    if not args.model.is_file():
        parser.error(f"no model file at {args.model}")
    try:
        env_kwargs = config_evaluation_env_kwargs(args.env, args.config, args.env_kwargs)
    except (FileNotFoundError, KeyError, ValueError) as error:
        parser.error(f"--config {args.config}: {error}")
    env = gym.make(args.env, **env_kwargs)
    omni = env.unwrapped.task_name == "track_xy"
    if omni and args.command is None:
        parser.error(f"{args.env} tracks a command: give it with --command VX VY (m/s), e.g. --command 0 0.5")
    if not omni and args.command is not None:
        parser.error(f"{args.env} takes no command (only the TrackXY envs do); leave out --command")
    maps = env.unwrapped.mirror_maps
    model = CrossQ.load(args.model, device="cpu")
    hz = C.CONTROL_FREQUENCY
    dim = env.action_space.shape[0]
    # JTP acts on the joints; the CPG on each foot's (x, y, z) offset
    per_leg = ("j0", "j1", "j2") if env.unwrapped.control == "jtp" else ("x", "y", "z")
    names = [f"{leg}_{axis}" for leg in C.LEG_NAMES for axis in per_leg]
    actions = np.zeros((0, dim))
    paths, labels = [], []
    for seed in args.seeds:
        actions, velocity, drift, xy = rollout(model, args.env, env_kwargs, seed,
                                               None if args.command is None else tuple(args.command))
        paths.append(xy)
        labels.append(f"seed {seed}: {drift:.0f} deg turned")
        if len(actions) <= C.STARTUP_STEPS + 4:
            print(f"seed {seed}: the episode ended after {len(actions)} steps, too short for a gait")
            continue
        steady = actions[C.STARTUP_STEPS:]  # the envs act in [-1, 1]: units of the box
        g = gait_figures(steady, hz)
        m = mirror_figures(steady, maps.action_perm, maps.action_sign, max_lag=int(hz))
        freq = "none (the actions do not change)" if g["frequency_hz"] is None else (
            f"{g['frequency_hz']:.2f} Hz ({g['period_steps']:.1f} control steps per cycle)")
        v = velocity[C.STARTUP_STEPS:].mean(axis=0)
        walked = (f"mean (v_x, v_y) after the first second ({v[0]:+.3f}, {v[1]:+.3f}) m/s for the command "
                  f"({args.command[0]:+.2f}, {args.command[1]:+.2f})" if omni
                  else f"mean v_x after the first second {v[0]:.3f} m/s")
        print(f"seed {seed}: {len(actions)} steps, {walked}; yaw drift {drift:.1f} deg; gait {freq}; actions at the "
              f"box's edge {100 * g['saturated_all']:.1f} % of the time")
        print(f"  mirror     |a(t) - M a(t)| {m['residual_at_0']:.3f}; a(t + k) = M a(t) closest at k = "
              f"{m['mirror_lag_steps']} control steps, |a(t + k) - M a(t)| {m['mirror_residual']:.3f}")
        for label in ("half_range", "mean", "saturated"):
            print(f"  {label:10s} " + " ".join(f"{n}={x:+.2f}" for n, x in zip(names, g[label])))
    env.close()
    if args.png is not None and len(actions):
        plot(actions, names, args.png, f"{args.env}, {args.model.name}, seed {args.seeds[-1]}", hz)
        print(f"wrote {args.png}")
    if args.path_png is not None and paths:
        walked = "" if args.command is None else f" at the command ({args.command[0]:+.2f}, {args.command[1]:+.2f})"
        plot_paths(paths, labels, args.path_png, f"{args.env}, {args.model.name}: the trunk's path{walked}")
        print(f"wrote {args.path_png}")


if __name__ == "__main__":
    main()
