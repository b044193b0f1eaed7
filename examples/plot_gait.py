"""Run a trained policy and draw the paper's footstep pattern and commanded vs measured velocity; or draw a run's
record from ``play``.

    python examples/plot_gait.py --model logs/crossq/HoneyBadger-TrackX-CPG-v0_1/HoneyBadger-TrackX-CPG-v0.zip
    python examples/plot_gait.py --record logs/play/HoneyBadger-Real-TrackXY-CPG-v0_1.csv --out run.png

The footstep pattern shows, for each foot, when it touches the ground (the MJCF's foot contact
sensors); the velocity panel shows the body-frame (v_x, v_y) the robot reached against its command.
Without ``--model`` the zero action is used (for the CPG envs: the bare trot). ``--record`` reads the CSV that
``python -m sb3_crossq_loco.onrobot play`` writes: the commanded velocity against the one the policy saw (the estimate
on the robot) and, where known, the true one, with each episode's end marked.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C


def rollout(env_id: str, model_path: str | None, seconds: float, command: tuple[float, float] | None,
            seed: int) -> dict[str, np.ndarray]:
    """:return: time, foot contacts (T, 4), velocity (T, 2) and command (T, 2) of one episode."""
    env = gym.make(env_id)
    model = None
    if model_path is not None:
        from sb3_crossq_loco import CrossQ

        model = CrossQ.load(model_path, device="cpu")
    options = {"command": command} if command is not None else None
    obs, _ = env.reset(seed=seed, options=options)
    contacts, velocity, commands = [], [], []
    for _ in range(int(seconds * C.CONTROL_FREQUENCY)):
        action = model.predict(obs, deterministic=True)[0] if model is not None else np.zeros(C.NUM_JOINTS)
        obs, _, terminated, truncated, info = env.step(action)
        contacts.append(info["foot_contact"])
        velocity.append(info["velocity"][:2])
        commands.append(info["command"])
        if terminated or truncated:
            break
    env.close()
    t = np.arange(len(contacts)) / C.CONTROL_FREQUENCY
    return {"t": t, "contacts": np.array(contacts), "velocity": np.array(velocity), "command": np.array(commands)}


def plot(data: dict[str, np.ndarray], path: Path, title: str) -> None:
    """Footstep pattern (top) and velocities (bottom) to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (feet, vel) = plt.subplots(2, 1, figsize=(8, 5), sharex=True, gridspec_kw={"height_ratios": [1, 1.3]})
    dt = 1.0 / C.CONTROL_FREQUENCY
    for i in range(len(C.LEG_NAMES)):
        on = np.flatnonzero(data["contacts"][:, i])
        feet.broken_barh([(data["t"][k], dt) for k in on], (i - 0.4, 0.8), color="0.2")
    feet.set_yticks(range(4), [leg.upper() for leg in C.LEG_NAMES])
    feet.set_ylim(-0.6, 3.6)
    feet.invert_yaxis()
    feet.set_title(f"{title}: footstep pattern (dark = foot on the ground)")
    for j, (name, colour) in enumerate((("v_x", "tab:blue"), ("v_y", "tab:orange"))):
        vel.plot(data["t"], data["velocity"][:, j], color=colour, label=f"measured {name}")
        vel.plot(data["t"], data["command"][:, j], "--", color=colour, label=f"commanded {name}")
    vel.set_xlabel("time (s)")
    vel.set_ylabel("velocity (m/s)")
    vel.legend(loc="upper right", ncol=2, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def read_record(path: Path) -> dict[str, np.ndarray]:
    """A ``play`` run's record (``sb3_crossq_loco.onrobot.play.RECORD_COLUMNS``).

    :return: ``t``, ``command``, ``seen`` and ``true`` velocities (T, 2; ``true`` NaN where unknown) and ``ends`` (the
        times and causes of the episodes' early ends).
    """
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{path} holds no step")

    def column(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] else np.nan for r in rows])

    return {"t": column("time"), "command": np.stack([column("command_vx"), column("command_vy")], axis=1),
            "seen": np.stack([column("seen_vx"), column("seen_vy")], axis=1),
            "true": np.stack([column("true_vx"), column("true_vy")], axis=1),
            "ends": [(float(r["time"]), r["end"]) for r in rows if r["end"]]}


def plot_record(data: dict[str, np.ndarray], path: Path, title: str) -> None:
    """Commanded against measured velocity of a ``play`` run, to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for j, (ax, name) in enumerate(zip(axes, ("v_x", "v_y"))):
        ax.plot(data["t"], data["command"][:, j], "--", color="k", label=f"commanded {name}")
        ax.plot(data["t"], data["seen"][:, j], color="tab:blue", lw=1, label=f"{name} the policy saw")
        if np.isfinite(data["true"][:, j]).any():
            ax.plot(data["t"], data["true"][:, j], color="tab:green", lw=1, label=f"true {name}")
        for t, cause in data["ends"]:
            ax.axvline(t, color="tab:red", lw=0.8)
            ax.text(t, ax.get_ylim()[1], cause, color="tab:red", fontsize=6, rotation=90, va="top")
        ax.set_ylabel(f"{name} (m/s)")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[0].set_title(title)
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    """Parse the arguments, run and plot."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HoneyBadger-TrackX-CPG-v0")
    parser.add_argument("--model", default=None, help="a saved CrossQ model (.zip); default: zero action")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--command", type=float, nargs=2, default=None, help="TrackXY: v_x v_y")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--record", type=Path, default=None, help="a play run's CSV, to draw instead of a rollout")
    parser.add_argument("--out", type=Path, default=Path("gait.png"))
    args = parser.parse_args()
    if args.record is not None:
        record = read_record(args.record)
        plot_record(record, args.out, args.record.stem)
        error = np.linalg.norm(record["seen"] - record["command"], axis=1)
        print(f"{len(record['t'])} steps, mean |seen - command| {np.nanmean(error):.3f} m/s, "
              f"{len(record['ends'])} early ends; wrote {args.out}")
        return
    data = rollout(args.env, args.model, args.seconds, tuple(args.command) if args.command else None, args.seed)
    plot(data, args.out, args.env)
    duty = data["contacts"].mean(axis=0)
    print("duty factor per foot:", dict(zip(C.LEG_NAMES, np.round(duty, 2).tolist())))
    print(f"mean velocity (v_x, v_y): {np.round(data['velocity'].mean(axis=0), 3).tolist()}; wrote {args.out}")


if __name__ == "__main__":
    main()
