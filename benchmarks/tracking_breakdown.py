"""What a TrackXY policy's tracking error is made of: the speed it walks along and across each command.

Evaluates saved models on the 8 compass commands at 0.5 m/s (the same episodes as ``paper_sim.py``'s evaluation,
from seed 10,000 + the model's seed) and prints, per model, three errors and, per command, the mean velocity walked
after the first second from standing, split into the part along the command and the part across it:

- the tracking error per step over the whole episodes (``paper_sim.py``'s figure, the paper's criterion);
- the same after the first second (what the start from standing adds is the difference);
- the error of each episode's mean velocity (what the gait's own speed ripple adds is the difference).

    python benchmarks/tracking_breakdown.py models/HoneyBadger-TrackXY-CPG-v0_s0.zip --config crossq_symmetric

The model's env and seed are read from its file name, ``<env>_s<seed>.zip`` (``paper_sim.py --models``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import load_hyperparams
from sb3_crossq_loco.evaluation import evaluate_locomotion

#: The 8 compass commands at 0.5 m/s, as ``paper_sim.py`` evaluates TrackXY.
COMPASS = [(0.5 * math.cos(k * math.pi / 4), 0.5 * math.sin(k * math.pi / 4)) for k in range(8)]


def along_across(command: tuple[float, float], velocity: tuple[float, float]) -> tuple[float, float]:
    """A velocity split along a command's direction and across it (positive: to the command's left).

    :param command: the commanded (v_x, v_y), not zero (m/s).
    :param velocity: the walked (v_x, v_y) (m/s).
    :return: (along, across), m/s.
    """
    speed = math.hypot(*command)
    if speed == 0:
        raise ValueError("a zero command has no direction to split a velocity along")
    ux, uy = command[0] / speed, command[1] / speed
    return velocity[0] * ux + velocity[1] * uy, -velocity[0] * uy + velocity[1] * ux


def model_name(path: Path) -> tuple[str, int]:
    """The env id and seed a ``paper_sim.py --models`` file is named after.

    :param path: ``<env>_s<seed>.zip``.
    :return: (env id, seed).
    """
    match = re.fullmatch(r"(.+)_s(\d+)\.zip", path.name)
    if match is None:
        raise ValueError(f"{path.name} is not named <env>_s<seed>.zip, as paper_sim.py --models saves a model")
    return match.group(1), int(match.group(2))


def breakdown(model_path: Path, config: str) -> dict[str, Any]:
    """Evaluate one saved model on the compass commands.

    :param model_path: the model (``<env>_s<seed>.zip``).
    :param config: the zoo config it was trained with (its env keywords are used; the curriculum is left out).
    :return: the evaluation summary (:func:`~sb3_crossq_loco.evaluation.evaluate_locomotion`) with ``seed`` and,
        per command, ``along`` and ``across`` (m/s; None for an episode that ended within the first second).
    """
    env_id, seed = model_name(model_path)
    env_kwargs = {k: v for k, v in load_hyperparams(env_id, config)[1].items() if k != "curriculum"}
    summary = evaluate_locomotion(CrossQ.load(model_path, device="cpu"), env_id, seed=10_000 + seed,
                                  env_kwargs=env_kwargs, commands=COMPASS)
    for c in summary["per_command"]:
        split = None if c["mean_velocity"] is None else along_across(c["command"], c["mean_velocity"])
        c["along"], c["across"] = split if split is not None else (None, None)
    return {**summary, "seed": seed, "config": config}


def _figure(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def main() -> None:
    """Print each model's errors and what it walked per command; optionally keep them as JSON lines."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", type=Path, nargs="+", help="saved models, <env>_s<seed>.zip")
    parser.add_argument("--config", default="crossq", help="the zoo config the models were trained with")
    parser.add_argument("--jsonl", type=Path, default=None, help="append each model's figures here")
    args = parser.parse_args()
    for path in args.models:
        if not path.is_file():
            parser.error(f"no model file at {path}")
        try:
            env_id, _ = model_name(path)
        except ValueError as error:
            parser.error(str(error))
        if "TrackXY" not in env_id:
            parser.error(f"{path.name}: only TrackXY models have commands to break down")
    for path in args.models:
        s = breakdown(path, args.config)
        walked = " ".join("ended" if c["along"] is None else f"{c['along']:+.2f}/{c['across']:+.2f}"
                          for c in s["per_command"])
        print(f"{path.name} ({args.config}): tracking error per step {_figure(s['tracking_error'])}, after the "
              f"first second {_figure(s['steady_tracking_error'])}, of the mean velocity "
              f"{_figure(s['mean_velocity_error'])} m/s; "
              f"along/across per command from (+0.5, 0) counter-clockwise: {walked}", flush=True)
        if args.jsonl is not None:
            with args.jsonl.open("a", encoding="utf-8") as f:
                f.write(json.dumps(s) + "\n")


if __name__ == "__main__":
    main()
