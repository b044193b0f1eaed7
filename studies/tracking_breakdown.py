"""What a TrackXY policy's tracking error is made of: the speed it walks along and across each command.

Evaluates saved models on the 8 compass commands (at 0.5 m/s, as ``paper_sim.py``; ``--speeds`` adds others), the
same episodes as ``paper_sim.py``'s evaluation (from seed 10,000 + the model's seed), and prints, per model and
speed, three errors and, per command, the mean velocity walked after the first second from standing, split into the
part along the command and the part across it:

- the tracking error per step over the whole episodes (``paper_sim.py``'s figure, the paper's criterion);
- the same after the first second (what the start from standing adds is the difference);
- the error of each episode's mean velocity (what the gait's own speed ripple adds is the difference).

``--png`` draws the speed walked along the command against the speed commanded, one line per direction, over the
paper's r_track full-reward band (the commanded speed to twice it).

    python -m studies.tracking_breakdown models/HoneyBadger-TrackXY-CPG-v0_s0.zip --config crossq_symmetric
    python -m studies.tracking_breakdown models/*TrackXY-CPG*.zip --speeds 0.1 0.2 0.3 0.4 0.5 --png speeds.png

The model's env and seed are read from its file name, ``<env>_s<seed>.zip`` (``paper_sim.py --models``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import json_keywords
from sb3_crossq_loco.evaluation import (
    COMPASS_DIRECTIONS,
    along_across,
    compass,
    config_evaluation_env_kwargs,
    evaluate_locomotion,
)


def command_split(command: tuple[float, float], velocity: tuple[float, float]) -> tuple[float, float]:
    """A walked velocity split along its command's direction and across it (positive: to the command's left).

    :param command: the commanded (v_x, v_y), not zero (m/s).
    :param velocity: the walked (v_x, v_y) (m/s).
    :return: (along, across), m/s.
    """
    speed = math.hypot(*command)
    if speed == 0:
        raise ValueError("a zero command has no direction to split a velocity along")
    along, across = along_across(velocity, (command[0] / speed, command[1] / speed))
    return float(along), float(across)


def model_name(path: Path) -> tuple[str, int]:
    """The env id and seed a ``paper_sim.py --models`` file is named after.

    :param path: ``<env>_s<seed>.zip``.
    :return: (env id, seed).
    """
    match = re.fullmatch(r"(.+)_s(\d+)\.zip", path.name)
    if match is None:
        raise ValueError(f"{path.name} is not named <env>_s<seed>.zip, as paper_sim.py --models saves a model")
    return match.group(1), int(match.group(2))


def breakdown(model: Any, env_id: str, seed: int, env_kwargs: dict[str, Any], speed: float = 0.5) -> dict[str, Any]:
    """Evaluate one model on the compass commands at one speed.

    :param model: the model (anything with ``predict``).
    :param env_id: its env.
    :param seed: its training seed (the episodes start from seed 10,000 + seed, as ``paper_sim.py``'s).
    :param env_kwargs: the env keywords to evaluate with
        (:func:`~sb3_crossq_loco.evaluation.config_evaluation_env_kwargs`).
    :param speed: the commanded speed (m/s).
    :return: the evaluation summary (:func:`~sb3_crossq_loco.evaluation.evaluate_locomotion`) with ``seed``,
        ``speed`` and, per command, ``along`` and ``across`` (m/s; None for an episode that ended within the first
        second).
    """
    summary = evaluate_locomotion(model, env_id, seed=10_000 + seed, env_kwargs=env_kwargs, commands=compass(speed))
    for c in summary["per_command"]:
        split = None if c["mean_velocity"] is None else command_split(c["command"], c["mean_velocity"])
        c["along"], c["across"] = split if split is not None else (None, None)
    return {**summary, "seed": seed, "speed": speed}


def plot_speeds(results: list[dict[str, Any]], path: Path, title: str) -> None:
    """The speed walked along each command against the speed commanded, over r_track's full-reward band.

    :param results: :func:`breakdown` summaries (any models, any speeds).
    :param path: the PNG to write.
    :param title: the figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    top = max(r["speed"] for r in results)
    grid = np.array([0.0, top * 1.05])
    ax.fill_between(grid, grid, 2 * grid, color="tab:green", alpha=0.12, label="r_track pays in full")
    ax.plot(grid, grid, "k--", lw=0.8, label="walked = commanded")
    colours = plt.get_cmap("tab10")
    for k, direction in enumerate(COMPASS_DIRECTIONS):
        points = sorted((r["speed"], r["per_command"][k]["along"]) for r in results
                        if r["per_command"][k]["along"] is not None)
        if points:
            xs, ys = zip(*points)
            ax.plot(xs, ys, "o", ms=3, alpha=0.6, color=colours(k), label=direction)
    ax.set_xlabel("commanded speed (m/s)")
    ax.set_ylabel("walked along the command (m/s)")
    ax.set_xlim(0, top * 1.05)
    ax.set_ylim(min(0.0, *(c["along"] for r in results for c in r["per_command"] if c["along"] is not None)),
                top * 1.3)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _figure(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def main() -> None:
    """Print each model's errors and what it walked per command; optionally keep them as JSON lines and draw them."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", type=Path, nargs="+", help="saved models, <env>_s<seed>.zip")
    parser.add_argument("--config", default="crossq", help="the zoo config the models were trained with")
    parser.add_argument("--env-kwargs", type=json_keywords, default={},
                        help="env keywords the models were trained with over the config's, as JSON (e.g. "
                             "'{\"action_filter\": \"none\"}')")
    parser.add_argument("--speeds", type=float, nargs="+", default=[0.5], help="commanded speeds (m/s)")
    parser.add_argument("--jsonl", type=Path, default=None, help="append each evaluation's figures here")
    parser.add_argument("--png", type=Path, default=None, help="draw walked against commanded speed here")
    args = parser.parse_args()
    if any(not s > 0 for s in args.speeds):
        parser.error(f"--speeds must be positive, got {args.speeds}")
    for path in args.models:
        if not path.is_file():
            parser.error(f"no model file at {path}")
        try:
            env_id, _ = model_name(path)
        except ValueError as error:
            parser.error(str(error))
        if "TrackXY" not in env_id:
            parser.error(f"{path.name}: only TrackXY models have commands to break down")
    results = []
    for path in args.models:
        env_id, seed = model_name(path)
        model = CrossQ.load(path, device="cpu")
        env_kwargs = config_evaluation_env_kwargs(env_id, args.config, args.env_kwargs)
        for speed in args.speeds:
            s = {**breakdown(model, env_id, seed, env_kwargs, speed), "config": args.config,
                 "env_overrides": args.env_kwargs}
            results.append(s)
            walked = " ".join("ended" if c["along"] is None else f"{c['along']:+.2f}/{c['across']:+.2f}"
                              for c in s["per_command"])
            print(f"{path.name} ({args.config}) at {speed:g} m/s: tracking error per step "
                  f"{_figure(s['tracking_error'])}, after the first second {_figure(s['steady_tracking_error'])}, "
                  f"of the mean velocity {_figure(s['mean_velocity_error'])} m/s; along/across per command from "
                  f"forward counter-clockwise: {walked}", flush=True)
            if args.jsonl is not None:
                with args.jsonl.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(s) + "\n")
    if args.png is not None:
        plot_speeds(results, args.png, f"{len(args.models)} model(s), {args.config}: speed walked per direction")
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
