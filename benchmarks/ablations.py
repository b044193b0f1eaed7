"""The paper's ablations from training runs: the return and the falls over training, side by side per variant.

Each variant is a results folder of ``benchmarks/paper_sim.py`` (its ``runs/`` files or its packed
``runs.jsonl.gz``), named ``LABEL=FOLDER`` in the order to draw. For every env the folders hold, the figure has a
column: on top the mean training-episode return over the seeds, in bins of ``--bin`` env steps; below the falls
so far (the mean over the seeds). The table printed (markdown) gives per variant and env the seeds, the falls in
training (median and range), the final deterministic policy's mean forward velocity and yaw drift (medians).

    python benchmarks/ablations.py one_euro=results/studies/ablation_filter_one_euro
        low_pass=results/studies/ablation_filter_low_pass none=results/studies/ablation_filter_none
        --out docs/_static/ablation_filters.png --title "Action filter"      (one command line)

``--seeds`` and ``--envs`` keep only those seeds and envs of every folder: the variants compared on the same seeds
when one folder holds more (a baseline study of seeds 100 to 104 beside ablations of 100 to 102).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np


def _paper_sim() -> Any:
    """``benchmarks/paper_sim.py`` as a module (its run files' reader)."""
    name = "paper_sim"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("paper_sim.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def parse_variant(text: str) -> tuple[str, Path]:
    """``LABEL=FOLDER`` as (label, folder); an error names what is wrong."""
    label, sep, folder = text.partition("=")
    if not sep or not label or not folder:
        raise argparse.ArgumentTypeError(f"expected LABEL=FOLDER, got {text!r}")
    path = Path(folder)
    if not (path / "runs").is_dir() and not (path / "runs.jsonl.gz").is_file():
        raise argparse.ArgumentTypeError(f"{folder}: no runs/ folder or runs.jsonl.gz of benchmarks/paper_sim.py")
    return label, path


def training_curves(runs: list[dict[str, Any]], total_steps: int, bin_steps: int) -> dict[str, np.ndarray]:
    """The seeds' training episodes on a common step axis.

    :param runs: one env's run summaries (each with ``episodes_log``: ``step``, ``return``, ``fell``).
    :param total_steps: the last step drawn.
    :param bin_steps: the width of a return bin.
    :return: ``bins`` (each bin's end step), ``returns`` (the mean episode return of the episodes ending in each
        bin, over all seeds; NaN where none ended), ``steps`` (1 to ``total_steps``) and ``falls`` (the falls so far
        at each step, the mean over the seeds).
    """
    edges = np.arange(bin_steps, total_steps + bin_steps, bin_steps)
    sums, counts = np.zeros(len(edges)), np.zeros(len(edges))
    steps = np.arange(1, total_steps + 1)
    falls = np.zeros(total_steps)
    for run in runs:
        fell_at = []
        for episode in run["episodes_log"]:
            index = min(int(np.searchsorted(edges, episode["step"])), len(edges) - 1)
            sums[index] += episode["return"]
            counts[index] += 1
            if episode.get("fell"):
                fell_at.append(episode["step"])
        falls += np.searchsorted(np.sort(fell_at), steps, side="right")
    with np.errstate(invalid="ignore"):
        returns = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return {"bins": edges, "returns": returns, "steps": steps, "falls": falls / max(len(runs), 1)}


def select(by_env: dict[str, list[dict[str, Any]]], seeds: list[int] | None,
           envs: list[str] | None) -> dict[str, list[dict[str, Any]]]:
    """The runs of the given seeds and envs (``None``: all), envs left with no run dropped.

    :param by_env: runs by env, as ``paper_sim.load_runs`` gives them.
    :param seeds: the seeds to keep.
    :param envs: the env ids to keep.
    :return: the kept runs, by env.
    """
    kept = {env_id: [run for run in runs if seeds is None or run["seed"] in seeds]
            for env_id, runs in by_env.items() if envs is None or env_id in envs}
    return {env_id: runs for env_id, runs in kept.items() if runs}


def table(variants: list[tuple[str, dict[str, list[dict[str, Any]]]]]) -> str:
    """The markdown table of every variant and env.

    :param variants: (label, runs by env) in order.
    :return: the table.
    """
    lines = ["| variant | env | seeds | falls in training: median (range) | mean v_x (m/s) | yaw drift |",
             "|---|---|---|---|---|---|"]
    for label, by_env in variants:
        for env_id, runs in by_env.items():
            falls = [run["falls_during_training"] for run in runs]
            drifts = [run["yaw_drift_deg"] for run in runs if run.get("yaw_drift_deg") is not None]
            drift = f"{statistics.median(drifts):.0f} deg" if drifts else "-"
            lines.append(f"| {label} | {env_id.removeprefix('HoneyBadger-').removesuffix('-v0')} | "
                         f"{', '.join(str(run['seed']) for run in runs)} | {statistics.median(falls):g} "
                         f"({min(falls)} to {max(falls)}) | {statistics.median(r['mean_vx'] for r in runs):.2f} | "
                         f"{drift} |")
    return "\n".join(lines)


def plot(variants: list[tuple[str, dict[str, list[dict[str, Any]]]]], path: Path, title: str,
         bin_steps: int) -> Path:
    """Draw the return and the falls over training of every variant, one column per env, to ``path``.

    :param variants: (label, runs by env) in order.
    :param path: the PNG.
    :param title: the figure's title.
    :param bin_steps: the width of a return bin.
    :return: ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(env for _, by_env in variants for env in by_env))
    from matplotlib.ticker import FuncFormatter

    fig, axes = plt.subplots(2, len(envs), figsize=(max(5.2 * len(envs), 7.5), 6.4), squeeze=False, sharex="col")
    for column, env_id in enumerate(envs):
        top, bottom = axes[0][column], axes[1][column]
        for label, by_env in variants:
            runs = by_env.get(env_id)
            if not runs:
                continue
            total = max(run["train_steps"] for run in runs)
            curves = training_curves(runs, total, bin_steps)
            line, = top.plot(curves["bins"], curves["returns"], lw=1.6, label=f"{label} ({len(runs)} seeds)")
            bottom.plot(curves["steps"], curves["falls"], lw=1.6, color=line.get_color(), label=label)
        top.set_title(env_id.removeprefix("HoneyBadger-").removesuffix("-v0"))
        top.set_ylabel(f"training episode return\n(mean per {bin_steps:,} steps)")
        bottom.set_ylabel("falls so far (mean over seeds)")
        bottom.set_xlabel("env steps")
        bottom.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k" if x else "0"))
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
        top.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """Read the variants' runs, print the table and draw the figure."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("variants", type=parse_variant, nargs="+", metavar="LABEL=FOLDER",
                        help="a paper_sim.py results folder per variant, in the order to draw")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    parser.add_argument("--title", default="Ablation")
    parser.add_argument("--bin", type=int, default=1000, help="env steps per return bin")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="keep only these seeds of every folder")
    parser.add_argument("--envs", nargs="+", default=None, help="keep only these env ids of every folder")
    args = parser.parse_args(argv)
    if args.bin < 1:
        parser.error(f"--bin must be at least 1, got {args.bin}")
    load_runs = _paper_sim().load_runs
    variants = [(label, select(load_runs(folder), args.seeds, args.envs)) for label, folder in args.variants]
    empty = [label for label, by_env in variants if not by_env]
    if empty:
        parser.error(f"no runs in: {', '.join(empty)}")
    print(table(variants))
    print(f"figure: {plot(variants, args.out, args.title, args.bin)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
