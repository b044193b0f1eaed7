"""Env steps per second of ``learn()``: sb3_crossq_loco.CrossQ vs sb3_contrib.CrossQ vs SB3 SAC with 20 gradient steps
per env step (SAC-20), all with 256x256 actor and critic and 2 critics, the paper's hyperparameters (CrossQ: batch
128, lr 5e-3, policy_delay 3, UTD 1; SAC-20: batch 256, lr 3e-3), in ONE process.

"crossq (ours)" is what ``learn()`` runs by default for 10,000 updates or more (``use_compile="auto"``: the updates
compiled by ``torch.compile``), "crossq (ours, eager)" what it runs for shorter calls (the same updates, eagerly).

Only the learning phase is timed: every model first collects ``--learning-starts`` random steps and does
``--warmup-steps`` updates (untimed; the compilation happens there, and its time is printed), then the
algorithms take turns (the order rotates every repetition) at ``learn(--steps, reset_num_timesteps=False)``; the
script prints the median over ``--repeats`` turns and the ratios to sb3_contrib's CrossQ, for each torch thread count
in ``--threads``. One core's 40 Hz budget is 25 ms per env step, learning included.

Usage::

    python benchmarks/crossq_speed.py                       # HoneyBadger-TrackX-JTP-v0, threads 2 and 1
    python benchmarks/crossq_speed.py --env Pendulum-v1 --steps 300 --repeats 3
    python benchmarks/crossq_speed.py --threads 2 --no-sac --sbx  # and SBX's JAX CrossQ (pip install sbx-rl jax)
    python benchmarks/crossq_speed.py --threads 2 --no-sac --mkl  # and ours without oneDNN (use_onednn=False)
"""

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import sb3_contrib
import stable_baselines3
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

import sb3_crossq_loco
from sb3_crossq_loco import CommandRelabelingReplayBuffer, CrossQ, MirrorReplayBuffer

NET = dict(net_arch=[256, 256])


def make_env(env_id: str) -> gym.Env:
    """Create the benchmark env (imports ``honeybadger_gym`` for the HoneyBadger ids).

    :param env_id: Gymnasium id
    :return: The env
    """
    if env_id.startswith("HoneyBadger"):
        import honeybadger_gym  # noqa: F401  (registers the envs)
    return gym.make(env_id)


def algorithms(
    env_id: str, learning_starts: int, policy_delay: int = 3, autograd: bool = False, sbx: bool = False,
    mirror: bool = False,
    symmetric_actor: bool = False,
    relabel: bool = False,
    mkl: bool = False,
) -> dict[str, Callable[[int], BaseAlgorithm]]:
    """Constructors of the compared algorithms (``seed -> model``).

    :param env_id: Gymnasium id
    :param learning_starts: Random steps before learning (identical for all)
    :param policy_delay: CrossQ's ``policy_delay`` (both implementations)
    :param autograd: Also benchmark ``CrossQ(use_compile=False, use_fused_critic=False, use_fused_actor=False)``
        (both updates through autograd, eagerly)
    :param sbx: Also benchmark SBX's JAX CrossQ (``pip install sbx-rl "jax[cpu]"``) with the same settings and
        networks (256x256 actor and critics, batch renormalisation in both, as ours)
    :param mirror: Also benchmark ``CrossQ(replay_buffer_class=MirrorReplayBuffer)`` (compiled updates, the env's
        mirror maps applied to half of each batch)
    :param symmetric_actor: Also benchmark the symmetric actor (``symmetric_actor=True`` in ``policy_kwargs``;
        compiled updates; the actor's pass over each observation and its mirror image)
    :param relabel: Also benchmark ``CrossQ(replay_buffer_class=CommandRelabelingReplayBuffer)`` (compiled updates;
        half of each batch given a new command and its reward; needs a TrackXY env,
        ``--env HoneyBadger-TrackXY-JTP-v0``)
    :param mkl: Also benchmark ``CrossQ(use_onednn=False)`` (compiled updates, every matrix product by torch's
        default, MKL): the baseline of the oneDNN route
    :return: Name -> constructor
    """
    crossq = dict(learning_rate=5e-3, batch_size=128, learning_starts=learning_starts, policy_delay=policy_delay)

    def ours(**options: Any) -> Callable[[int], BaseAlgorithm]:
        """Our CrossQ with the shared settings and ``options`` on top."""
        return lambda seed: CrossQ("MlpPolicy", make_env(env_id), seed=seed, **{"policy_kwargs": NET, **options},
                                   defaults_from=None, **crossq)  # sb3-contrib's settings, not the env's config

    algos: dict[str, Callable[[int], BaseAlgorithm]] = {
        # What learn() of 10,000 updates or more runs by default (use_compile="auto"): the compiled updates
        "crossq (ours)": ours(use_compile=True),
        # What shorter learn() calls run by default: the same updates, eagerly
        "crossq (ours, eager)": ours(use_compile=False),
        "sb3_contrib CrossQ": lambda seed: sb3_contrib.CrossQ(
            "MlpPolicy", make_env(env_id), policy_kwargs=NET, seed=seed, **crossq
        ),
        "SAC-20": lambda seed: stable_baselines3.SAC(
            "MlpPolicy",
            make_env(env_id),
            learning_rate=3e-3,
            batch_size=256,
            learning_starts=learning_starts,
            train_freq=1,
            gradient_steps=20,
            policy_kwargs=NET,
            seed=seed,
        ),
    }
    if sbx:
        import sbx as sbx_module  # optional: JAX

        algos["SBX CrossQ (JAX)"] = lambda seed: sbx_module.CrossQ(
            "MlpPolicy", make_env(env_id), policy_kwargs=dict(net_arch=dict(pi=[256, 256], qf=[256, 256])),
            seed=seed, **crossq
        )
    if mirror:
        algos["crossq (ours, mirrored)"] = ours(use_compile=True, replay_buffer_class=MirrorReplayBuffer)
    if symmetric_actor:
        algos["crossq (ours, symmetric actor)"] = ours(use_compile=True,
                                                       policy_kwargs={**NET, "symmetric_actor": True})
    if relabel:
        algos["crossq (ours, relabelled commands)"] = ours(use_compile=True,
                                                           replay_buffer_class=CommandRelabelingReplayBuffer)
    if mkl:
        algos["crossq (ours, MKL)"] = ours(use_compile=True, use_onednn=False)
    if autograd:
        algos["crossq (ours, autograd)"] = ours(use_compile=False, use_fused_critic=False, use_fused_actor=False)
    return algos


def bench(args: argparse.Namespace, threads: int) -> dict[str, Any]:
    """Run the alternating benchmark on ``threads`` torch threads.

    :param args: Command-line arguments
    :param threads: ``torch.set_num_threads`` value
    :return: Per algorithm: the ms/step of every turn, their median, steps/s
    """
    th.set_num_threads(threads)
    models = {}
    # JAX takes every core whatever torch's thread count: SBX only in the turns with as many threads as cores
    sbx = args.sbx and threads == (os.cpu_count() or threads)
    makers = algorithms(args.env, args.learning_starts, args.policy_delay, args.autograd, sbx, args.mirror,
                        args.symmetric_actor, args.relabel, args.mkl)
    if args.no_sac:
        makers.pop("SAC-20")
    for name, make in makers.items():
        model = make(0)
        model.learn(args.learning_starts)  # the random phase
        start = time.perf_counter()
        model.learn(args.warmup_steps, reset_num_timesteps=False)  # a few untimed updates (and the compilation)
        seconds = time.perf_counter() - start
        print(f"  [{threads} thread(s)] {name}: {args.warmup_steps} warm-up steps in {seconds:.1f} s"
              + (" (compilation included)" if getattr(model, "engine", None) and model.engine.compiled else ""),
              flush=True)
        models[name] = model
    names = list(models)
    times: dict[str, list[float]] = {name: [] for name in names}
    for rep in range(args.repeats):
        order = names[rep % len(names) :] + names[: rep % len(names)]
        for name in order:
            steps = args.sac_steps if name.startswith("SAC") else args.steps
            start = time.perf_counter()
            models[name].learn(steps, reset_num_timesteps=False)
            times[name].append((time.perf_counter() - start) / steps * 1e3)
        print(
            f"  [{threads} thread(s)] repetition {rep + 1}/{args.repeats}: "
            + ", ".join(f"{n} {times[n][-1]:.2f} ms" for n in names),
            flush=True,
        )
    results = {}
    for name in names:
        median = statistics.median(times[name])
        results[name] = {"ms_per_step": median, "steps_per_s": 1e3 / median, "all_ms": times[name]}
    return results


def main() -> None:
    """Parse the arguments, run the benchmark for every thread count, print (and optionally save) the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HoneyBadger-TrackX-JTP-v0", help="Gymnasium env id")
    parser.add_argument("--steps", type=int, default=1000, help="timed env steps per turn (CrossQ variants)")
    parser.add_argument("--sac-steps", type=int, default=None, help="timed env steps per turn of SAC-20 (steps/10)")
    parser.add_argument("--repeats", type=int, default=5, help="turns per algorithm")
    parser.add_argument("--threads", default="2,1", help="comma-separated torch thread counts")
    parser.add_argument("--learning-starts", type=int, default=1000, help="random steps before learning (untimed)")
    parser.add_argument("--warmup-steps", type=int, default=50, help="untimed learning steps before the first turn")
    parser.add_argument(
        "--autograd",
        action="store_true",
        help="also time CrossQ(use_fused_critic=False, use_fused_actor=False): both updates by autograd",
    )
    parser.add_argument("--policy-delay", type=int, default=3, help="CrossQ policy_delay (3: sb3_contrib's default)")
    parser.add_argument("--no-sac", action="store_true", help="skip SAC-20 (slow)")
    parser.add_argument("--mirror", action="store_true", help="also time CrossQ with MirrorReplayBuffer")
    parser.add_argument("--mkl", action="store_true",
                        help="also time CrossQ with use_onednn=False (every product by MKL)")
    parser.add_argument("--symmetric-actor", action="store_true", help="also time CrossQ with the symmetric actor")
    parser.add_argument("--relabel", action="store_true",
                        help="also time CrossQ with CommandRelabelingReplayBuffer (a TrackXY --env)")
    parser.add_argument("--sbx", action="store_true",
                        help="also time SBX's JAX CrossQ (needs sbx-rl and jax; only with as many threads as cores)")
    parser.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args()
    if args.sac_steps is None:
        args.sac_steps = max(args.steps // 10, 10)

    print(
        f"torch {th.__version__}, SB3 {stable_baselines3.__version__}, sb3_contrib {sb3_contrib.__version__}, "
        f"sb3_crossq_loco {sb3_crossq_loco.__version__}; env {args.env}; {args.steps} steps x {args.repeats} turns "
        f"(SAC-20: {args.sac_steps}) after {args.learning_starts} random steps; CrossQ policy_delay {args.policy_delay}"
    )
    all_results = {}
    for threads in [int(t) for t in args.threads.split(",")]:
        results = bench(args, threads)
        all_results[threads] = results
        ref = results["sb3_contrib CrossQ"]["ms_per_step"]
        print(f"\n{threads} torch thread(s): median of {args.repeats} turns")
        print(f"{'algorithm':26s} {'ms/step':>9s} {'steps/s':>9s} {'speed vs sb3_contrib':>21s} {'<25 ms':>7s}")
        for name, res in results.items():
            ms = res["ms_per_step"]
            print(f"{name:26s} {ms:9.2f} {res['steps_per_s']:9.1f} {ref / ms:20.2f}x {'yes' if ms < 25 else 'no':>7s}")
        print()
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"args": vars(args), "results": all_results}, f, indent=2)


if __name__ == "__main__":
    main()
