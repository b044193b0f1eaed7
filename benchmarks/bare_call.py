"""The bare call against the shipped config: ``CrossQ("MlpPolicy", gym.make(env_id), seed=s).learn(n)``, as the
README writes it, trained and evaluated as ``benchmarks/paper_sim.py`` evaluates its runs, then set beside a
``paper_sim.py`` run file of the same env and seed (the config's keywords, its env keywords and its callbacks, passed
by hand). The two must agree to the last digit: the bare call is the recommended setting.

    python benchmarks/paper_sim.py --envs HoneyBadger-TrackX-JTP-v0 --seeds 100 --out results/studies/heldout_trackx
    python benchmarks/bare_call.py --env HoneyBadger-TrackX-JTP-v0 --seed 100 --against results/studies/heldout_trackx

Both at one torch thread: another thread count sums in another order, and a run then ends elsewhere.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch as th

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import load_hyperparams
from sb3_crossq_loco.evaluation import evaluate_locomotion, evaluation_env_kwargs

sys.path.insert(0, str(Path(__file__).resolve().parent))  # paper_sim.py beside this file, however this one is run
import paper_sim  # noqa: E402  (its run files' reader and its evaluation commands)

#: The figures compared with the config's run.
FIGURES = ("mean_vx", "max_vx", "tracking_error", "yaw_drift_deg", "falls", "action_rate")


def config_run(folder: Path, env_id: str, seed: int) -> dict | None:
    """The ``paper_sim.py`` run of an env and seed in a results folder (a run file, or the packed runs).

    :param folder: the ``--out`` folder of ``paper_sim.py``
    :param env_id: the env
    :param seed: the seed
    :return: the run's summary, or None if the folder has none
    """
    return next((run for run in paper_sim.load_runs(folder).get(env_id, []) if run["seed"] == seed), None)


def main() -> None:
    """Parse the arguments, train, evaluate and compare."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HoneyBadger-TrackX-JTP-v0")
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--against", type=Path, required=True, help="a paper_sim.py results folder")
    args = parser.parse_args()
    theirs = config_run(args.against, args.env, args.seed)
    if theirs is None:
        parser.error(f"{args.against} holds no run of {args.env} with seed {args.seed}")
    th.set_num_threads(1)
    steps = load_hyperparams(args.env)[2]
    start = time.perf_counter()
    model = CrossQ("MlpPolicy", gym.make(args.env), seed=args.seed)  # the bare call
    model.learn(steps)
    seconds = time.perf_counter() - start
    commands = paper_sim.COMPASS if "TrackXY" in args.env else None
    ours = evaluate_locomotion(model, args.env, seed=10_000 + args.seed,
                               env_kwargs=evaluation_env_kwargs(load_hyperparams(args.env)[1]), commands=commands)
    print(f"{args.env}, seed {args.seed}, {steps} steps: the bare call trained in {seconds:.0f} s")
    print(f"{'figure':16s} {'bare call':>12s} {'config':>12s}")
    same = True
    for key in FIGURES:
        a, b = ours.get(key), theirs.get(key)
        same &= a == b
        print(f"{key:16s} {a!s:>12.10s} {b!s:>12.10s}")
    print("the same to the last digit" if same else "they differ")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
