"""What gait a trained policy walks: its stepping frequency, how much of the action box it uses, and how fast.

A policy's figure in ``results/sim_results.md`` says how fast it walks, not why it walks no faster. This script runs a
saved model deterministically (as ``paper_sim.py``'s evaluation does) and reads its actions after the start from
standing: the dominant frequency of the gait (the peak of the actions' summed spectrum, with the period in control
steps, since a policy's limit cycle can lock to the control rate), each joint's half range and mean in units of the
action box, and how often each joint's action sits at the box's edge. Beside ``open_loop_gait.py`` (the fastest
open-loop trot the action space allows) it tells a policy that is at the env's ceiling from one that settled in a
slower gait. JTP's actions are joint offsets; the CPG's are foot offsets (x, y, z) on top of its own trot clock, whose
frequency is fixed, so for the CPG the frequency read is the offsets'.

    python benchmarks/paper_sim.py --envs HoneyBadger-MaxX-JTP-v0 --seeds 6 --models models
    python benchmarks/policy_gait.py models/HoneyBadger-MaxX-JTP-v0_s6.zip --env HoneyBadger-MaxX-JTP-v0 --png gait.png
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import load_hyperparams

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


def rollout(model: CrossQ, env: gym.Env, seed: int) -> tuple[np.ndarray, list[float]]:
    """One deterministic episode.

    :param model: the trained model.
    :param env: the env.
    :param seed: the episode's seed.
    :return: the actions ``(steps, action_dim)`` and the forward velocities (m/s, body frame), one per step.
    """
    obs, _ = env.reset(seed=seed)
    actions, vx, done = [], [], False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(np.asarray(action, dtype=float).copy())
        vx.append(float(info["velocity"][0]))
        done = terminated or truncated
    return np.array(actions), vx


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
    args = parser.parse_args()
    if not args.model.is_file():
        parser.error(f"no model file at {args.model}")

    env_kwargs = load_hyperparams(args.env)[1]
    env = gym.make(args.env, **env_kwargs)
    model = CrossQ.load(args.model, device="cpu")
    hz = C.CONTROL_FREQUENCY
    dim = env.action_space.shape[0]
    # JTP acts on the joints; the CPG on each foot's (x, y, z) offset
    per_leg = ("j0", "j1", "j2") if env.unwrapped.control == "jtp" else ("x", "y", "z")
    names = [f"{leg}_{axis}" for leg in C.LEG_NAMES for axis in per_leg]
    actions = np.zeros((0, dim))
    for seed in args.seeds:
        actions, vx = rollout(model, env, seed)
        if len(actions) <= C.STARTUP_STEPS + 4:
            print(f"seed {seed}: the episode ended after {len(actions)} steps, too short for a gait")
            continue
        g = gait_figures(actions[C.STARTUP_STEPS:], hz)
        freq = "none (the actions do not change)" if g["frequency_hz"] is None else (
            f"{g['frequency_hz']:.2f} Hz ({g['period_steps']:.1f} control steps per cycle)")
        print(f"seed {seed}: {len(actions)} steps, mean v_x after the first second {np.mean(vx[C.STARTUP_STEPS:]):.3f} "
              f"m/s; gait {freq}; actions at the box's edge {100 * g['saturated_all']:.1f} % of the time")
        for label in ("half_range", "mean", "saturated"):
            print(f"  {label:10s} " + " ".join(f"{n}={x:+.2f}" for n, x in zip(names, g[label])))
    env.close()
    if args.png is not None and len(actions):
        plot(actions, names, args.png, f"{args.env}, {args.model.name}, seed {args.seeds[-1]}", hz)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
