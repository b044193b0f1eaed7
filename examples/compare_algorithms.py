"""The algorithm comparison of Gait in Eight: CrossQ, SAC, SAC at UTD 20, DroQ, REDQ and AQE on one env.

    python examples/compare_algorithms.py --env HoneyBadger-TrackX-JTP-v0 --steps 20000 --seeds 0 1 2
    python examples/compare_algorithms.py --algos crossq droq --steps 5000 --seeds 0

Every run trains with the project's rl_zoo3 hyperparameters for the env (``zoo_configs/<algo>.yml``;
``sac20`` is ``sac.yml`` with ``gradient_steps=20``) and logs through SB3's logger to
``<out>/<algo>_s<seed>/progress.csv`` (return, falls, action-rate norm via
:class:`sb3_crossq_loco.callbacks.LocomotionMetricsCallback`, and ``time/wall_clock_s``), plus the Monitor's
``monitor.csv``. Then it draws the paper's four panels to ``<out>/comparison.png`` (return over env steps,
return over wall-clock time, falls during training, squared action-rate norm; mean over seeds, band: min to
max) and writes a table (time per env step, final return, falls) to ``<out>/comparison.md`` and stdout.

The wall-clock figures are those of this machine, with ``--threads`` torch threads (default 1). The time per
env step is the whole ``learn()`` call (env, updates, logging, the random warm-up) divided by its env steps;
"after warm-up" counts only the steps after ``learning_starts`` (env step plus the updates).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import AQE, REDQ, CrossQ, DroQ
from sb3_crossq_loco.callbacks import LocomotionMetricsCallback
from sb3_crossq_loco.configs import load_callbacks, load_hyperparams

#: name -> (algorithm class, zoo config file, hyperparameter overrides)
ALGORITHMS: dict[str, tuple[type[BaseAlgorithm], str, dict[str, Any]]] = {
    "crossq": (CrossQ, "crossq", {}),
    "sac": (SAC, "sac", {}),
    "sac20": (SAC, "sac", {"gradient_steps": 20}),
    "droq": (DroQ, "droq", {}),
    "redq": (REDQ, "redq", {}),
    "aqe": (AQE, "aqe", {}),
}
LABELS = {"crossq": "CrossQ", "sac": "SAC", "sac20": "SAC (UTD 20)", "droq": "DroQ", "redq": "REDQ", "aqe": "AQE"}


class WallClockCallback(BaseCallback):
    """Record ``time/wall_clock_s``, the seconds since training started (float, unlike SB3's integer
    ``time/time_elapsed``), at every step so that each log dump carries it; remember when the random warm-up
    (``learning_starts``) ended, to time the learning phase alone.
    """

    def _on_training_start(self) -> None:
        self.start = time.perf_counter()
        self.cpu_start = time.process_time()
        self.learning_start: float | None = None
        self.learning_start_step = 0

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if self.learning_start is None and self.num_timesteps >= getattr(self.model, "learning_starts", 0):
            self.learning_start, self.learning_start_step = now, self.num_timesteps
        self.logger.record("time/wall_clock_s", now - self.start)
        # the process's CPU time: on a shared machine, what the run would take on a core of its own
        self.logger.record("time/cpu_s", time.process_time() - self.cpu_start)
        return True


def hyperparameters(algo: str, env_id: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The constructor keywords and env keywords of ``algo`` on ``env_id`` from the project's zoo configs.

    :param algo: A key of :data:`ALGORITHMS`
    :param env_id: The env id
    :return: (algorithm keywords, env keywords)
    """
    _, config, overrides = ALGORITHMS[algo]
    kwargs, env_kwargs, _ = load_hyperparams(env_id, algo=config)
    kwargs.update(overrides)
    return kwargs, env_kwargs


#: Each run's settings, written into its folder when it starts.
RUN_SETTINGS = "run.json"


def recorded_learning_starts(run_dir: Path) -> int | None:
    """The random warm-up steps a run recorded in its :data:`RUN_SETTINGS` (None for a run without the file).

    :param run_dir: The run's folder
    :return: The warm-up steps, or None
    :raises ValueError: If the file is there but unreadable or has no ``learning_starts``
    """
    path = run_dir / RUN_SETTINGS
    if not path.is_file():
        return None
    try:
        return int(json.loads(path.read_text())["learning_starts"])
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path} does not hold a run's settings with learning_starts: {error!r}") from error


def train_one(
    algo: str, env_id: str, seed: int, steps: int, out: Path, learning_starts: int | None = None,
    episode_steps: int | None = None,
) -> dict:
    """Train one algorithm with one seed, logging to ``out``.

    :param algo: A key of :data:`ALGORITHMS`
    :param env_id: The env id
    :param seed: The seed
    :param steps: Env steps of training
    :param out: The run's folder
    :param learning_starts: Overrides the config's random warm-up steps (``None``: keep it)
    :param episode_steps: Overrides the env's episode length (``None``: the registered 400 steps)
    :return: The run's summary (seconds, seconds per step, falls, final return)
    """
    cls = ALGORITHMS[algo][0]
    kwargs, env_kwargs = hyperparameters(algo, env_id)
    if learning_starts is not None:
        kwargs["learning_starts"] = learning_starts
    out.mkdir(parents=True, exist_ok=True)
    if episode_steps is not None:
        env_kwargs["max_episode_steps"] = episode_steps
    env = Monitor(gym.make(env_id, **env_kwargs), str(out / "train"), info_keywords=("fell",))
    # a short return window so that the curve follows learning (SB3's default averages 100 episodes)
    model = cls("MlpPolicy", env, seed=seed, device="cpu", stats_window_size=5, **kwargs)
    model.set_logger(configure(str(out), ["csv"]))
    # what --report-only needs to read the logs back as this run made them
    settings = {"algo": algo, "env": env_id, "seed": seed, "steps": steps,
                "learning_starts": int(model.learning_starts), "episode_steps": episode_steps}
    (out / RUN_SETTINGS).write_text(json.dumps(settings, indent=1) + "\n")
    metrics, clock = LocomotionMetricsCallback(), WallClockCallback()
    start, cpu_start = time.perf_counter(), time.process_time()
    config_callbacks = load_callbacks(env_id, algo=ALGORITHMS[algo][1])  # the config entry's own, as rl_zoo3
    model.learn(steps, callback=[*config_callbacks, metrics, clock], log_interval=1)
    end, cpu_seconds = time.perf_counter(), time.process_time() - cpu_start
    seconds = end - start
    learning_steps = steps - clock.learning_start_step
    if clock.learning_start is not None and learning_steps > 0:
        ms_learning = 1e3 * (end - clock.learning_start) / learning_steps
    else:
        ms_learning = float("nan")
    returns = env.get_episode_rewards()
    env.close()
    return {
        "algo": algo,
        "seed": seed,
        "seconds": seconds,
        "ms_per_step": 1e3 * seconds / steps,
        "cpu_ms_per_step": 1e3 * cpu_seconds / steps,
        "steps": steps,
        "ms_per_learning_step": ms_learning,
        "falls": metrics.falls,
        "episodes": len(returns),
        "final_return": float(np.mean(returns[-5:])) if returns else float("nan"),
        "gradient_steps": kwargs.get("gradient_steps", 1),
    }


def read_progress(path: Path) -> dict[str, np.ndarray]:
    """The columns of an SB3 ``progress.csv`` that the panels need, rows without a return left out.

    :param path: The CSV file
    :return: ``steps``, ``wall``, ``cpu``, ``ret``, ``falls``, ``action_rate`` arrays (NaN where not logged)
    """
    columns = {"steps": "time/total_timesteps", "wall": "time/wall_clock_s", "cpu": "time/cpu_s",
               "ret": "rollout/ep_rew_mean",
               "falls": "locomotion/falls", "action_rate": "locomotion/action_rate"}
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("rollout/ep_rew_mean")]
    return {k: np.array([float(r[c]) if r.get(c) else np.nan for r in rows]) for k, c in columns.items()}


def _on_grid(runs: list[dict[str, np.ndarray]], key: str, grid: np.ndarray) -> np.ndarray:
    """Each run's ``key`` interpolated over env steps onto ``grid`` (seeds x grid)."""
    rows = []
    for run in runs:
        ok = ~np.isnan(run[key])
        rows.append(np.interp(grid, run["steps"][ok], run[key][ok]) if ok.any() else np.full_like(grid, np.nan))
    return np.array(rows)


def plot(curves: dict[str, list[dict[str, np.ndarray]]], steps: int, env_id: str, path: Path,
         clock: str = "wall") -> None:
    """Draw the four panels (mean over seeds, band from min to max) to ``path``.

    :param curves: For each algorithm, its runs' progress columns
    :param steps: Training length (env steps)
    :param env_id: The env id, for the title
    :param path: The PNG file
    :param clock: ``"wall"`` (wall-clock seconds) or ``"cpu"`` (the process's CPU seconds) for panel 2
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    for algo, runs in curves.items():
        runs = [r for r in runs if len(r["steps"])]
        if not runs:
            continue
        # up to the last log dump that every seed reached (no flat extension past the data)
        grid = np.linspace(max(r["steps"][0] for r in runs), min(r["steps"][-1] for r in runs), 100)
        wall = np.nanmean(_on_grid(runs, clock, grid), axis=0)
        for ax, key, x in ((axes[0], "ret", grid), (axes[1], "ret", wall), (axes[2], "falls", grid),
                           (axes[3], "action_rate", grid)):
            values = _on_grid(runs, key, grid)
            (line,) = ax.plot(x, np.nanmean(values, axis=0), label=LABELS[algo])
            if len(runs) > 1:
                ax.fill_between(x, np.nanmin(values, axis=0), np.nanmax(values, axis=0), alpha=0.2,
                                color=line.get_color())
    time_label = "wall-clock time (s)" if clock == "wall" else "CPU time (s, one thread)"
    for ax, xlabel, ylabel in zip(axes, ("env steps", time_label, "env steps", "env steps"),
                                  ("return (mean of 5 episodes)", "return", "falls during training",
                                   "squared action-rate norm")):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    if axes[0].lines:
        axes[0].legend()
    seeds = max(len(r) for r in curves.values())
    fig.suptitle(f"{env_id}: up to {steps} env steps, {seeds} seed(s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(results: list[dict]) -> str:
    """The markdown table of the runs, one row per algorithm (mean over seeds, ± the std when several).

    :param results: The runs' summaries
    :return: The table
    """
    lines = ["| algorithm | UTD | seeds | env steps | CPU ms per env step | ms per env step | ms per env step after "
             "warm-up | training time (s) | final return (last 5 ep.) | falls |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def cell(values: list[float], fmt: str) -> str:
        text = format(float(np.mean(values)), fmt)
        return text + (f" ± {format(float(np.std(values)), fmt)}" if len(values) > 1 else "")

    for algo in dict.fromkeys(r["algo"] for r in results):
        runs = [r for r in results if r["algo"] == algo]
        lines.append(f"| {LABELS[algo]} | {runs[0]['gradient_steps']} | {len(runs)} | "
                     f"{cell([r['steps'] for r in runs], '.0f')} | "
                     f"{cell([r['cpu_ms_per_step'] for r in runs], '.1f')} | "
                     f"{cell([r['ms_per_step'] for r in runs], '.1f')} | "
                     f"{cell([r['ms_per_learning_step'] for r in runs], '.1f')} | "
                     f"{cell([r['seconds'] for r in runs], '.0f')} | "
                     f"{cell([r['final_return'] for r in runs], '.1f')} | {cell([r['falls'] for r in runs], '.1f')} |")
    return "\n".join(lines)


def summary_from_progress(algo: str, env_id: str, seed: int, progress: dict[str, np.ndarray],
                          monitor: Path | None = None, learning_starts: int | None = None) -> dict:
    """A run's summary read back from its logs (for ``--report-only``: runs stopped early count too).

    :param algo: A key of :data:`ALGORITHMS`
    :param env_id: The env id (for the algorithm's update-to-data ratio)
    :param seed: The seed
    :param progress: The run's :func:`read_progress` columns
    :param monitor: The run's ``train.monitor.csv`` (its last 5 episodes give the final return), if any
    :param learning_starts: The run's random warm-up steps (``None``: the config's). The time per step after it is
        taken from the first log dump at or after it (dumps come at episode ends), so it is approximate
    :return: The run's summary, as :func:`train_one` gives it
    """
    steps = float(progress["steps"][-1]) if len(progress["steps"]) else float("nan")
    seconds = float(progress["wall"][-1]) if len(progress["wall"]) else float("nan")
    final = float(progress["ret"][-1]) if len(progress["ret"]) else float("nan")
    if monitor is not None and monitor.is_file():
        with open(monitor, newline="") as f:
            rewards = [float(r["r"]) for r in csv.DictReader(line for line in f if not line.startswith("#"))]
        if rewards:
            final = float(np.mean(rewards[-5:]))
    falls = progress["falls"][~np.isnan(progress["falls"])]
    cpu = progress["cpu"][~np.isnan(progress["cpu"])]
    kwargs = hyperparameters(algo, env_id)[0]
    if learning_starts is None:
        learning_starts = int(kwargs.get("learning_starts", 100))
    ms_learning = float("nan")
    after = np.flatnonzero((progress["steps"] >= learning_starts) & ~np.isnan(progress["wall"]))
    if len(after) > 1:  # from the first dump after the warm-up to the last one with a wall-clock time
        first, last = after[0], after[-1]
        ms_learning = 1e3 * float(progress["wall"][last] - progress["wall"][first]) / float(
            progress["steps"][last] - progress["steps"][first])
    return {"algo": algo, "seed": seed, "seconds": seconds, "ms_per_step": 1e3 * seconds / steps,
            "ms_per_learning_step": ms_learning, "falls": float(falls[-1]) if len(falls) else float("nan"),
            "episodes": 0, "final_return": final, "steps": steps,
            "cpu_ms_per_step": 1e3 * float(cpu[-1]) / steps if len(cpu) else float("nan"),
            "gradient_steps": kwargs.get("gradient_steps", 1)}


def time_to_reach(curves: dict[str, list[dict[str, np.ndarray]]], threshold: float,
                  clock: str = "wall") -> dict[str, list[float]]:
    """When each run's return first reached ``threshold``.

    :param curves: For each algorithm, its runs' progress columns
    :param threshold: The return to reach
    :param clock: ``"wall"`` or ``"cpu"`` seconds
    :return: For each algorithm, each run's seconds to the threshold (NaN if it never got there)
    """
    out: dict[str, list[float]] = {}
    for algo, runs in curves.items():
        for run in runs:
            hit = np.flatnonzero(run["ret"] >= threshold)
            out.setdefault(algo, []).append(float(run[clock][hit[0]]) if len(hit) else float("nan"))
    return out


def main() -> None:
    """Parse the arguments and run."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGORITHMS), choices=list(ALGORITHMS))
    parser.add_argument("--env", default="HoneyBadger-TrackX-JTP-v0")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=20_000, help="env steps of training per run")
    parser.add_argument("--learning-starts", type=int, default=None,
                        help="random steps first (default: the config's; with --report-only, each run's recorded one)")
    parser.add_argument("--episode-steps", type=int, default=None, help="episode length (default: the env's 400)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the wall-clock figures depend on it)")
    parser.add_argument("--algo-steps", nargs="*", default=[], metavar="ALGO=STEPS",
                        help="per-algorithm training length, e.g. droq=8000 (the costly ones in a budget)")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="time axis of panel 2: wall-clock, or the process's CPU time (fair on a shared machine)")
    parser.add_argument("--out", type=Path, default=Path("logs/compare"))
    parser.add_argument("--report-only", action="store_true",
                        help="train nothing: redraw the panels and the tables from the runs already in --out")
    args = parser.parse_args()
    algo_steps = {}
    for item in args.algo_steps:
        name, _, value = item.partition("=")
        if name not in ALGORITHMS or not value.isdigit():
            parser.error(f"--algo-steps takes ALGO=STEPS with ALGO one of {list(ALGORITHMS)}, got {item!r}")
        algo_steps[name] = int(value)

    th.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    results, curves = [], {}
    for algo in args.algos:
        for seed in args.seeds:
            run_dir = args.out / f"{algo}_s{seed}"
            if args.report_only:
                if not (run_dir / "progress.csv").is_file():
                    print(f"{algo} seed {seed}: no run in {run_dir}, left out")
                    continue
                progress = read_progress(run_dir / "progress.csv")
                if not len(progress["steps"]):
                    print(f"{algo} seed {seed}: no finished episode logged yet, left out")
                    continue
                learning_starts = args.learning_starts
                if learning_starts is None:  # the run's own, else the config's
                    learning_starts = recorded_learning_starts(run_dir)
                results.append(summary_from_progress(algo, args.env, seed, progress, run_dir / "train.monitor.csv",
                                                     learning_starts))
                curves.setdefault(algo, []).append(progress)
                continue
            result = train_one(algo, args.env, seed, algo_steps.get(algo, args.steps), run_dir,
                               args.learning_starts, args.episode_steps)
            print(f"{algo} seed {seed}: {result['seconds']:.0f} s ({result['ms_per_step']:.1f} ms per env step), "
                  f"return {result['final_return']:.1f}, {result['falls']} falls", flush=True)
            results.append(result)
            curves.setdefault(algo, []).append(read_progress(run_dir / "progress.csv"))
    plot(curves, max([args.steps, *algo_steps.values()]), args.env, args.out / "comparison.png", args.clock)
    text = (f"{args.env}, {args.steps} env steps per run ({algo_steps or 'all alike'}), seeds {args.seeds}, "
            f"{args.threads} torch thread(s)\n\n" + table(results) + "\n")
    if "crossq" in curves:
        # the paper's claim is about the time to reach CrossQ's performance: take 90 % of its final return
        finals = [r["final_return"] for r in results if r["algo"] == "crossq"]
        threshold = 0.9 * float(np.mean(finals))
        reach = time_to_reach(curves, threshold, args.clock)
        base = np.nanmean(reach["crossq"])
        text += f"\nTime ({args.clock}) to a return of {threshold:.1f} (90 % of CrossQ's final):\n\n"
        for algo, seconds in reach.items():
            got = [s for s in seconds if np.isfinite(s)]
            text += (f"- {LABELS[algo]}: " + (f"{np.mean(got):.0f} s ({np.mean(got) / base:.1f}x CrossQ)"
                     if got else "not reached") + f" in {len(got)} of {len(seconds)} run(s)\n")
    (args.out / "comparison.md").write_text(text)
    print(text)
    print(f"wrote {args.out / 'comparison.png'} and {args.out / 'comparison.md'}")


if __name__ == "__main__":
    main()
