"""What ``use_compile="auto"`` gives a mid-length ``learn()`` call once torch's cache is warm: the wall time of a whole
``learn(n)`` call (the compile's load included) with ``"auto"`` against ``use_compile=False``, each in a fresh
process, as a user's script would run it.

First one process compiles and runs the updates of the layout (``use_compile=True``), which fills torch's on-disk
cache and leaves the engine's marker of a warm cache (``UpdateEngine.cache_is_warm``). Then the two settings take
turns, each turn a new process: build the model, then time ``learn(--steps)`` (``--learning-starts`` random steps
first). The script prints each turn, the medians and their ratio, and whether ``"auto"`` compiled.

    python benchmarks/auto_compile.py                     # TrackX-JTP, 6,000 steps (5,000 updates), 3 turns each
    python benchmarks/auto_compile.py --steps 4000 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from typing import Any


def child(args: argparse.Namespace) -> dict[str, Any]:
    """One process's run: build the model, time ``learn(--steps)``.

    :param args: the command line (``--child`` is the setting: ``auto``, ``off`` or ``on``)
    :return: the seconds of ``learn()``, whether it compiled, the updates it did and whether the cache was warm
    """
    import gymnasium as gym
    import torch as th

    import honeybadger_gym  # noqa: F401  (registers the envs)
    from sb3_crossq_loco import CrossQ

    th.set_num_threads(args.threads)
    use_compile = {"auto": "auto", "off": False, "on": True}[args.child]
    model = CrossQ("MlpPolicy", gym.make(args.env), seed=0, defaults_from=None, use_compile=use_compile,
                   learning_starts=args.learning_starts, policy_kwargs=dict(net_arch=[256, 256]), batch_size=128,
                   learning_rate=5e-3, policy_delay=3)
    warm = model.engine.cache_is_warm()
    start = time.perf_counter()
    model.learn(args.steps)
    return {"seconds": time.perf_counter() - start, "compiled": model.engine.compiled,
            "updates": int(model._n_updates), "warm_before": warm}


def run_child(args: argparse.Namespace, setting: str, steps: int | None = None) -> dict[str, Any]:
    """Run :func:`child` in a fresh process.

    :param args: the command line
    :param setting: ``auto``, ``off`` or ``on``
    :param steps: the env steps (``None``: ``--steps``)
    :return: the child's figures
    """
    command = [sys.executable, __file__, "--child", setting, "--env", args.env, "--steps", str(steps or args.steps),
               "--learning-starts", str(args.learning_starts), "--threads", str(args.threads)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HoneyBadger-TrackX-JTP-v0", help="Gymnasium env id")
    parser.add_argument("--steps", type=int, default=6000, help="env steps of the timed learn() call")
    parser.add_argument("--learning-starts", type=int, default=1000, help="random steps before learning")
    parser.add_argument("--repeats", type=int, default=3, help="turns per setting")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--child", choices=["auto", "off", "on"], default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return
    warmed = run_child(args, "on", steps=args.learning_starts + 10)
    print(f"warming the cache (use_compile=True, {warmed['updates']} updates): {warmed['seconds']:.1f} s", flush=True)
    times: dict[str, list[float]] = {"auto": [], "off": []}
    for turn in range(args.repeats):
        for setting in ("auto", "off") if turn % 2 == 0 else ("off", "auto"):
            figures = run_child(args, setting)
            times[setting].append(figures["seconds"])
            print(f"turn {turn + 1}: use_compile={setting!r}: learn({args.steps}) {figures['seconds']:.1f} s, "
                  f"{figures['updates']} updates, compiled={figures['compiled']}, warm={figures['warm_before']}",
                  flush=True)
    auto, off = statistics.median(times["auto"]), statistics.median(times["off"])
    print(f"median learn({args.steps}): auto {auto:.1f} s, eager {off:.1f} s; eager / auto {off / auto:.2f}x")


if __name__ == "__main__":
    main()
