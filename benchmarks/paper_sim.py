"""The paper's simulation results, rerun: CrossQ with ``zoo_configs/crossq.yml`` on the HoneyBadger envs.

For each env and seed it trains CrossQ with the config's hyperparameters, training length and env
keywords (one torch thread by default), evaluates the deterministic policy (TrackXY: the 8 compass
directions at 0.5 m/s), keeps each run's figures in ``<out>/runs/<env>_s<seed>.json`` and writes
``<out>/sim_results.md`` (a table beside the paper's figures, over every run kept in ``<out>``, so runs made one
at a time add up), one learning-curve PNG per env, and ``sim_summary.png``: each seed's headline figure against the
paper's (``CRITERIA``). ``--pack`` then moves the run files into ``<out>/runs.jsonl.gz``, one line each: the form
the committed results keep them in (``results/runs.jsonl.gz`` for the table, ``results/studies/<study>/`` for each
study), which ``--report-only`` reads as well.

    python benchmarks/paper_sim.py                                  # all six envs, seeds 0 1 2
    python benchmarks/paper_sim.py --envs HoneyBadger-TrackX-JTP-v0 --seeds 0 --steps 5000
    python benchmarks/paper_sim.py --report-only                    # the table from the runs kept
    python benchmarks/paper_sim.py --report-only --out results/studies/symmetric   # one study's table
    python benchmarks/paper_sim.py --envs HoneyBadger-MaxX-JTP-v0 --seeds 0 --eval-every 1000  # and along the way

``--eval-every N`` also evaluates the policy every N steps of the second half of training (``--eval-from``), the
same evaluation as the final one: how much a run's figure depends on where its training stops. It changes nothing in
training (its own env, the deterministic policy), and its time is not counted as training time.

Evaluation figures per episode: mean and max forward velocity v_x (body frame), tracking error
|v_xy - command| (m/s), the yaw drift (the total heading change over the episode, unwrapped: a full circle is 360 deg),
the lateral drift (world-frame sideways displacement per metre walked along the start heading),
falls, safety triggers and the squared action-rate norm ||a_t - a_{t-1}||^2. Training figures: falls and safety
triggers (the falls also by cause, ``falls_during_training_by_cause`` in the run file: tilt, angular speed or trunk
contact) and the wall-clock time of ``learn``.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import math
import statistics
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor

import honeybadger_gym
from honeybadger_gym.constants import MAX_EPISODE_STEPS
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import entry_callbacks, json_keywords, load_entry, merge_env_kwargs, split_entry
from sb3_crossq_loco.crossq.onednn import cpu_fields
from sb3_crossq_loco.evaluation import (
    compass,
    evaluate_locomotion,
    evaluation_env_kwargs,
    plot_learning_curve,
    read_monitor,
)

#: What the paper reports for each env (its simulation results, facts sheet).
PAPER = {
    "HoneyBadger-TrackX-JTP-v0": "0.5 m/s target within ~1 min of training; eval v_x in [0.5, 1.0] m/s",
    "HoneyBadger-TrackX-CPG-v0": "eval v_x in [0.5, 1.0] m/s; no falls during training",
    "HoneyBadger-MaxX-JTP-v0": "about 1.5 m/s",
    "HoneyBadger-MaxX-CPG-v0": "about 0.75 m/s; no falls during training",
    "HoneyBadger-TrackXY-JTP-v0": "tracks x and y only with the curriculum (fails and falls up to 30x without)",
    "HoneyBadger-TrackXY-CPG-v0": "tracks both directions",
}
COMPASS = compass(0.5)


@dataclass(frozen=True)
class Criterion:
    """One of the paper's figures as a check on a run: ``low <= run[key] (+ run[k] for k in also) <= high``.

    :param label: what the figure says, for the report.
    :param key: the run summary's figure it checks.
    :param low: the least value that meets it (None: no lower bound).
    :param high: the greatest value that meets it (None: no upper bound).
    :param also: further figures of the run added to ``key``'s (e.g. safety stops to falls).
    """

    label: str
    key: str
    low: float | None = None
    high: float | None = None
    also: tuple[str, ...] = ()

    def value(self, run: dict[str, Any]) -> float | None:
        """:param run: a run's summary. :return: the figure checked; None if the run lacks any of its parts."""
        parts = [run.get(key) for key in (self.key, *self.also)]
        return None if any(part is None for part in parts) else sum(parts)

    def checked(self, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """:param runs: run summaries. :return: those that have the figure (the others are not counted either way)."""
        return [r for r in runs if self.value(r) is not None]

    def met(self, run: dict[str, Any]) -> bool | None:
        """:param run: a run's summary. :return: whether the run meets the figure; None if it lacks the figure."""
        value = self.value(run)
        if value is None:
            return None
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)


_TRACK_X = Criterion("eval v_x in 0.45 to 1.0 m/s", "mean_vx", 0.45, 1.0)
_NO_EVAL_FALL = Criterion("no eval fall", "falls", None, 0)
_NO_TRAINING_FALL = Criterion("no fall in training", "falls_during_training", None, 0)
_TRACK_XY = Criterion("mean tracking error at most 0.15 m/s", "tracking_error", None, 0.15)
#: The eval episodes a fall or a safety stop ended. TrackXY checks it beside the error: the error is per step, so a
#: command whose episode stops early weighs less in it, and tracking all 8 commands means walking each to its end.
_NO_EVAL_STOP = Criterion("no eval fall or safety stop", "falls", None, 0, also=("safety_triggers",))
#: The paper's simulation figures (issue 6 and the facts sheet) as checks; the first is each env's headline figure,
#: the one :func:`plot_summary` draws. Walking straight has no figure to check: the yaw drift is reported.
CRITERIA: dict[str, tuple[Criterion, ...]] = {
    "HoneyBadger-TrackX-JTP-v0": (_TRACK_X, _NO_EVAL_FALL),
    "HoneyBadger-TrackX-CPG-v0": (_TRACK_X, _NO_EVAL_FALL, _NO_TRAINING_FALL),
    "HoneyBadger-MaxX-JTP-v0": (Criterion("eval v_x at least 1.5 m/s", "mean_vx", 1.5),),
    "HoneyBadger-MaxX-CPG-v0": (Criterion("eval v_x at least 0.75 m/s", "mean_vx", 0.75), _NO_TRAINING_FALL),
    "HoneyBadger-TrackXY-JTP-v0": (_TRACK_XY, _NO_EVAL_STOP),
    "HoneyBadger-TrackXY-CPG-v0": (_TRACK_XY, _NO_EVAL_STOP),
}


#: The figures a checkpoint evaluation keeps (the headline ones; :func:`evaluate_locomotion` has them all).
CHECKPOINT_KEYS = ("mean_vx", "max_vx", "steady_vx", "tracking_error", "mean_velocity_error", "yaw_drift_deg", "falls",
                   "safety_triggers", "action_rate")


class CheckpointEvaluation(BaseCallback):
    """Evaluate the policy every ``every`` steps from step ``start`` on (before that step's update) with the final
    evaluation's :func:`~sb3_crossq_loco.evaluation.evaluate_locomotion`; the last step is left to the final one.

    :param env_id: the env.
    :param env_kwargs: its keywords (no curriculum).
    :param seed: the evaluation's first episode seed.
    :param commands: TrackXY's commands, or None.
    :param every: steps between two evaluations.
    :param start: the first step evaluated.
    :param total: the training length.
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], seed: int, commands: list[tuple[float, float]] | None,
                 every: int, start: int, total: int) -> None:
        super().__init__()
        if every <= 0 or start < 0:
            raise ValueError(f"checkpoint evaluations need every > 0 and start >= 0, got every={every}, start={start}")
        self.env_id, self.env_kwargs, self.seed, self.commands = env_id, env_kwargs, seed, commands
        self.every, self.start, self.total = every, start, total
        #: one dict per evaluation: ``step`` and the figures of ``CHECKPOINT_KEYS``
        self.results: list[dict[str, Any]] = []
        #: wall-clock time spent evaluating (s), to take out of the training time
        self.seconds = 0.0

    def _on_step(self) -> bool:
        step = self.num_timesteps
        if step >= self.start and step % self.every == 0 and step < self.total:
            begin = time.perf_counter()
            summary = evaluate_locomotion(self.model, self.env_id, seed=self.seed, env_kwargs=self.env_kwargs,
                                          commands=self.commands)
            self.seconds += time.perf_counter() - begin
            self.results.append({"step": step, **{key: summary[key] for key in CHECKPOINT_KEYS}})
            print(f"step {step}: eval mean v_x {summary['mean_vx']:.3f} m/s"
                  + (f", tracking error {summary['tracking_error']:.3f} m/s" if self.commands else ""), flush=True)
        return True


def merge_algo_kwargs(kwargs: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """The config's CrossQ keywords with ``overrides`` over them; ``policy_kwargs`` merged key by key.

    :param kwargs: the config's CrossQ keywords (from :func:`sb3_crossq_loco.configs.load_hyperparams`).
    :param overrides: keywords to set (e.g. ``{"target_entropy": -6.0, "policy_kwargs":
        {"renorm_warmup_steps": 1000}}``); None changes nothing.
    :return: a new dict; ``kwargs`` and its ``policy_kwargs`` are left as they were.
    """
    merged = dict(kwargs)
    for key, value in (overrides or {}).items():
        if key == "policy_kwargs":
            merged[key] = {**(merged.get(key) or {}), **(value or {})}
        else:
            merged[key] = value
    return merged


def run(env_id: str, seed: int, steps: int | None, out: Path, learning_starts: int | None = None,
        n_threads: int | None = 1, models: Path | None = None,
        env_overrides: dict[str, Any] | None = None,
        algo_overrides: dict[str, Any] | None = None, config: str | Path = "crossq",
        eval_every: int | None = None, eval_from: int | None = None) -> dict[str, Any]:
    """Train and evaluate one (env, seed); the figures are also written to ``<out>/runs``.

    :param env_id: the env.
    :param seed: the seed of CrossQ and of the training env.
    :param steps: training length; None takes the config's.
    :param out: the output folder (the Monitor CSV and the run's JSON go there).
    :param learning_starts: override of the config's random steps.
    :param n_threads: torch threads (None: torch's default).
    :param models: if given, the trained model is saved there as ``<env>_s<seed>.zip``.
    :param env_overrides: env keywords over the config's (for experiments; training and evaluation), dict values
        merged key by key (:func:`~sb3_crossq_loco.configs.merge_env_kwargs`).
    :param algo_overrides: CrossQ keywords over the config's (:func:`merge_algo_kwargs`).
    :param config: the rl_zoo3 config: a shipped one's name (``"crossq"``, ``"crossq_mirror"``) or a YAML file.
    :param eval_every: if given, also evaluate every this many steps (:class:`CheckpointEvaluation`); the run file
        keeps them as ``checkpoint_evals``.
    :param eval_from: the first step so evaluated; None: half the training length.
    :return: the run's summary (evaluation, training falls and safety triggers, wall-clock time).
    """
    entry = load_entry(env_id, config)
    kwargs, env_kwargs, config_steps = split_entry(entry)
    env_kwargs = merge_env_kwargs(env_kwargs, env_overrides)
    kwargs = merge_algo_kwargs(kwargs, algo_overrides)
    if learning_starts is not None:
        kwargs["learning_starts"] = learning_starts
    monitor = out / f"{env_id}_s{seed}"
    keywords = ("fell", "fall_cause", "safety_trigger")
    keywords += ("curriculum_open_bins",) if env_kwargs.get("curriculum") else ()
    env = Monitor(gym.make(env_id, **env_kwargs), str(monitor), info_keywords=keywords)
    kwargs.setdefault("defaults_from", config)  # what the entry leaves out is the library's, not crossq.yml's
    model = CrossQ("MlpPolicy", env, seed=seed, n_threads=n_threads, **kwargs)
    code = _code_version()  # the code this process runs (read before the run, which takes minutes)
    total = steps or config_steps
    eval_kwargs = evaluation_env_kwargs(env_kwargs)
    commands = COMPASS if "TrackXY" in env_id else None
    checkpoints = None
    if eval_every is not None:
        checkpoints = CheckpointEvaluation(env_id, eval_kwargs, 10_000 + seed, commands, eval_every,
                                           total // 2 if eval_from is None else eval_from, total)
    callbacks = [*entry_callbacks(entry), *([checkpoints] if checkpoints else [])]  # the entry's, then ours
    start = time.perf_counter()
    model.learn(total, callback=callbacks)
    seconds = time.perf_counter() - start - (checkpoints.seconds if checkpoints else 0.0)
    env.close()
    if models is not None:
        models.mkdir(parents=True, exist_ok=True)
        model.save(models / f"{env_id}_s{seed}.zip")
    episodes = read_monitor(f"{monitor}.monitor.csv")
    summary = evaluate_locomotion(model, env_id, seed=10_000 + seed, env_kwargs=eval_kwargs, commands=commands)
    summary.update(seed=seed, config=str(config), env_overrides=env_overrides or {},
                   algo_overrides=algo_overrides or {}, config_callback=entry.get("callback"),
                   train_steps=total,
                   train_seconds=seconds, compiled_updates=bool(model.engine.compiled),
                   code=code, machine=machine_description(),
                   training_episodes=len(episodes), falls_during_training=sum(bool(e.get("fell")) for e in episodes),
                   falls_during_training_by_cause=falls_by_cause(episodes),
                   safety_during_training=sum(e.get("safety_trigger") is not None for e in episodes),
                   episodes_log=episodes)
    if checkpoints is not None:
        summary["checkpoint_evals"] = checkpoints.results
        summary["checkpoint_eval_seconds"] = checkpoints.seconds
    if env_kwargs.get("curriculum"):
        summary["curriculum_opened"] = _curriculum_openings(f"{monitor}.monitor.csv")
    (out / "runs").mkdir(exist_ok=True)
    (out / "runs" / f"{env_id}_s{seed}.json").write_text(json.dumps(summary))
    return summary


def falls_by_cause(episodes: list[dict[str, Any]]) -> dict[str, int]:
    """How many training episodes ended in a fall, by the fall's cause.

    :param episodes: from :func:`~sb3_crossq_loco.evaluation.read_monitor` (``fell`` and ``fall_cause``).
    :return: cause (``"tilt"``, ``"angular_speed"``, ``"trunk_contact"``; ``"unknown"`` where the Monitor did not log
        one) to count, for the causes that occurred, most frequent first.
    """
    counts = Counter(e.get("fall_cause") or "unknown" for e in episodes if e.get("fell"))
    return dict(counts.most_common())


def machine_description(cpuinfo: str | Path = "/proc/cpuinfo") -> dict[str, Any]:
    """What a run's floats depend on besides the code: the CPU and the torch build.

    The same commit and seed give the same run figure for figure on one machine, but not across CPUs: the kernels
    torch picks for a CPU round differently, and a seed's run then settles elsewhere (2026-12-24: MaxX-JTP seed 0
    ran 1.42 m/s on the machine of the table and 1.27 on a Zen 5 one, at the same commit). Run files keep this so
    a figure can be traced to the machine that made it.

    :param cpuinfo: the file to read the CPU from (Linux's ``/proc/cpuinfo``); a missing or unreadable file leaves
        the CPU fields at None.
    :return: ``cpu`` (the model name), ``cpu_family`` and ``cpu_model`` (the vendor's numbers, as text),
        ``cpu_count``, ``torch``, ``torch_cpu_capability`` (the vector ISA torch's kernels use: ``"AVX2"``,
        ``"AVX512"``, ...) and ``python``.
    """
    import os
    import platform

    import torch

    fields = cpu_fields(cpuinfo)  # empty without the file (not Linux)
    return {
        "cpu": fields.get("model name") or platform.processor() or None,
        "cpu_family": fields.get("cpu family"),
        "cpu_model": fields.get("model"),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "python": platform.python_version(),
    }


def machine_label(machine: dict[str, Any] | None) -> str | None:
    """:param machine: a run file's ``machine`` (:func:`machine_description`), or None for a file without one.
    :return: the CPU with its family and model numbers and torch's vector ISA, e.g. ``"AMD EPYC (family 26, model 2;
        torch AVX512)"``; None for None.
    """
    if not machine:
        return None
    numbers = ", ".join(f"{name} {machine[key]}" for name, key in (("family", "cpu_family"), ("model", "cpu_model"))
                        if machine.get(key))
    capability = f"torch {machine['torch_cpu_capability']}" if machine.get("torch_cpu_capability") else ""
    detail = "; ".join(part for part in (numbers, capability) if part)
    cpu = machine.get("cpu") or "unknown CPU"
    return f"{cpu} ({detail})" if detail else cpu


def _code_version() -> str | None:
    """The checkout's commit, with ``+changes`` if its code (the packages, the benchmarks, the configs) differs
    from it; None if this file is not in a git checkout of its own.
    """
    import subprocess

    root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, check=False,
                              timeout=10)

    try:
        top = git("rev-parse", "--show-toplevel")
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != root:
            return None  # not a checkout, or the tree sits inside another repository
        commit = git("rev-parse", "--short", "HEAD").stdout.strip()
        dirty = git("diff", "--quiet", "HEAD", "--", "sb3_crossq_loco", "honeybadger_gym", "benchmarks",
                    "zoo_configs").returncode
    except (OSError, subprocess.SubprocessError):
        return None
    if not commit or dirty not in (0, 1):
        return None
    return commit + ("+changes" if dirty else "")


def _curriculum_openings(path: str) -> list[tuple[int, int, int]]:
    """When the curriculum's bins opened: ``(env step, left bins, right bins)`` at the end of each training episode
    whose count differs from the previous one's (the Monitor CSV's ``curriculum_open_bins`` column).
    """
    with open(path, encoding="utf-8") as f:
        f.readline()
        rows = list(csv.DictReader(f))
    openings, step, last = [], 0, (1, 1)
    for row in rows:
        step += int(row["l"])
        bins = tuple(int(b) for b in row["curriculum_open_bins"].strip("()[] ").split(","))
        if bins != last:
            openings.append((step, *bins))
            last = bins
    return openings


NOTES_MARKER = "<!-- notes: paper_sim.py rewrites the report above this line and keeps what follows -->"


#: Where a folder's packed runs live: one JSON line per run file, ``{"file": name, "run": summary}`` (a study's other
#: records, text files, as ``{"file": name, "text": ...}``), gzipped.
PACKED = "runs.jsonl.gz"


def read_packed(path: Path) -> dict[str, dict[str, Any]]:
    """The lines of a packed file, by their file name (a later line of the same name wins).

    :param path: a ``runs.jsonl.gz``.
    :return: each line's record (``run`` or ``text``), by ``file``.
    """
    with gzip.open(path, "rt", encoding="utf-8") as f:
        return {record["file"]: record for record in (json.loads(text) for text in f if text.strip())}


def load_runs(out: Path) -> dict[str, list[dict[str, Any]]]:
    """Every run kept in ``<out>``: the packed ones (``<out>/runs.jsonl.gz``) and the files in ``<out>/runs``, which
    win over a packed run of the same name; by env, in the order of the registered env ids.
    """
    runs: dict[str, dict[str, Any]] = {}
    if (out / PACKED).exists():
        runs.update({name: record["run"] for name, record in read_packed(out / PACKED).items() if "run" in record})
    for path in sorted((out / "runs").glob("*.json")):
        runs[path.name] = json.loads(path.read_text())
    results: dict[str, list[dict[str, Any]]] = {}
    for _, run_summary in sorted(runs.items()):
        results.setdefault(run_summary["env"], []).append(run_summary)
    order = list(honeybadger_gym.SIM_ENV_IDS)
    return {env_id: sorted(results[env_id], key=lambda r: r["seed"])
            for env_id in sorted(results, key=lambda e: order.index(e) if e in order else len(order))}


def pack_runs(out: Path) -> Path:
    """Move the run files of ``<out>/runs`` into ``<out>/runs.jsonl.gz`` (merged with what it holds; a file replaces
    a packed run of its name) and remove them: a study's record in one file.

    :param out: the results folder.
    :return: the packed file.
    """
    packed = read_packed(out / PACKED) if (out / PACKED).exists() else {}
    files = sorted((out / "runs").glob("*.json"))
    for path in files:
        packed[path.name] = {"file": path.name, "run": json.loads(path.read_text())}
    temporary = out / (PACKED + ".tmp")
    with gzip.open(temporary, "wt", encoding="utf-8") as f:
        for name in sorted(packed):
            f.write(json.dumps(packed[name]) + "\n")
    temporary.replace(out / PACKED)  # the runs are in the packed file before any of them is removed
    for path in files:
        path.unlink()
    if (out / "runs").is_dir() and not any((out / "runs").iterdir()):
        (out / "runs").rmdir()
    return out / PACKED


def write_report(results: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    """The markdown table (medians over seeds, with each seed's figure) and one learning-curve PNG per env.

    The report ends with the line ``NOTES_MARKER``; what an existing report has from that line on (the analysis
    written by hand) is kept below the new table. An existing report without the marker is copied to
    ``sim_results.md.bak`` first.
    """
    lines = ["# CrossQ on the HoneyBadger envs: simulation results", "",
             "Produced by `python benchmarks/paper_sim.py` (medians over seeds, each seed's figure in brackets; "
             "eval: deterministic policy, 3 episodes of 10 s, TrackXY: the 8 compass directions at 0.5 m/s; "
             "yaw drift: |total heading change| over an eval episode, unwrapped).", "",
             "| env | seeds | steps | eval mean v_x (m/s) | eval max v_x (m/s) | tracking error (m/s) | "
             "yaw drift (deg) | eval falls | eval safety stops | falls in training | safety triggers in training | "
             "action-rate norm | training time (s) | the paper |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for env_id, runs in results.items():
        def cell(key: str, digits: int = 2, runs: list[dict[str, Any]] = runs) -> str:
            values = [r[key] for r in runs if r.get(key) is not None]
            if not values:
                return "-"
            median = f"{statistics.median(values):.{digits}f}"
            if len(values) == 1:
                return median
            return f"{median} ({', '.join(f'{v:.{digits}f}' for v in values)})"

        lines.append(f"| `{env_id}` | {len(runs)} | {runs[0]['train_steps']} | {cell('mean_vx')} | "
                     f"{cell('max_vx')} | {cell('tracking_error')} | {cell('yaw_drift_deg', 0)} | {cell('falls', 0)} | "
                     f"{cell('safety_triggers', 0)} | "
                     f"{cell('falls_during_training', 0)} | {cell('safety_during_training', 0)} | "
                     f"{cell('action_rate')} | {cell('train_seconds', 0)} | {PAPER.get(env_id, '')} |")
        episodes = sorted((e for r in runs for e in r["episodes_log"]), key=lambda e: e["step"])
        plot_learning_curve(episodes, out / f"sim_{env_id}_curve.png", f"CrossQ on {env_id} ({len(runs)} seeds)")
        if env_id in CRITERIA and any(r.get("checkpoint_evals") for r in runs):
            plot_along_training(runs, CRITERIA[env_id][0], out / f"sim_{env_id}_along_training.png",
                                env_id.removeprefix("HoneyBadger-").removesuffix("-v0"))
    other = [f"`{env_id}` seed {r['seed']}: {r['config']}" for env_id, runs in results.items() for r in runs
             if r.get("config", "crossq") != "crossq"]
    if other:
        lines += ["", "Runs made with another config than `zoo_configs/crossq.yml`: " + "; ".join(other) + "."]
    machines = Counter(machine_label(r.get("machine")) for runs in results.values() for r in runs)
    if set(machines) != {None}:  # say which machines made the runs once any run file records one
        counts = "; ".join(f"{label or 'not recorded (run files before 2026-12-24)'}: {n} runs"
                           for label, n in machines.items())
        lines += ["", f"Machines the runs were made on (a seed's run differs from one CPU to another): {counts}."]
    lines += ["", "The paper's figures, checked on each seed (`CRITERIA` in `benchmarks/paper_sim.py`; "
                  "`sim_summary.png` draws the first of each env):", "",
              "| env | the paper's figure | seeds that meet it | the seeds' figures |", "| --- | --- | --- | --- |"]
    for env_id, runs in results.items():
        for criterion in CRITERIA.get(env_id, ()):
            checked = criterion.checked(runs)
            values, met = [criterion.value(r) for r in checked], sum(bool(criterion.met(r)) for r in checked)
            figures = ", ".join(f"{v:g}" if isinstance(v, int) else f"{v:.2f}" for v in values)
            lines.append(f"| `{env_id}` | {criterion.label} | {met} of {len(values)} | {figures} |")
    estimated = {env_id: [r for r in runs if r.get("estimate")] for env_id, runs in results.items()}
    if any(estimated.values()):  # runs with velocity_source "estimated" (or "shadow"): the truth beside the estimate
        lines += ["", "The velocity estimate in the evaluation (runs whose env estimated the velocity: the true "
                      "figures above, the ones the policy saw here; bias of (v_x, v_y) after the first second):", "",
                  "| env | seed | true v_x | estimated v_x | true tracking error | estimated tracking error | "
                  "estimate bias (v_x, v_y) |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for env_id, runs in estimated.items():
            for r in runs:
                e = r["estimate"]
                true_error = "-" if r.get("tracking_error") is None else f"{r['tracking_error']:.3f}"
                seen_error = "-" if e.get("tracking_error") is None else f"{e['tracking_error']:.3f}"
                bias = "-" if e.get("bias") is None else f"({e['bias'][0]:+.3f}, {e['bias'][1]:+.3f})"
                lines.append(f"| `{env_id}` | {r['seed']} | {r['mean_vx']:.3f} | {e['mean_vx']:.3f} | {true_error} | "
                             f"{seen_error} | {bias} |")
    plot_summary(results, out / "sim_summary.png")
    for env_id, runs in results.items():
        for r in runs:
            causes = {e["episode"]: e["cause"] for e in r.get("early_ends", ())}
            if r.get("per_command"):
                cells = ", ".join(f"({c['command'][0]:+.2f}, {c['command'][1]:+.2f}): {c['tracking_error']:.2f}"
                                  + ("" if c["steps"] == MAX_EPISODE_STEPS else f" (ended at step {c['steps']}"
                                     + (f", {causes[i]})" if i in causes else ")"))
                                  for i, c in enumerate(r["per_command"]))
                lines += ["", f"`{env_id}` seed {r['seed']}, tracking error per command (v_x, v_y) in m/s: {cells}."]
                if r.get("mean_velocity_error") is not None:  # runs since 2026-12-18 have the steady figures
                    lines += ["", f"`{env_id}` seed {r['seed']}, after the first second from standing: tracking "
                                  f"error {r['steady_tracking_error']:.3f} m/s per step, error of each episode's "
                                  f"mean velocity {r['mean_velocity_error']:.3f} m/s (the gait's ripple averaged "
                                  f"out; over the whole episodes, per step: {r['tracking_error']:.3f})."]
            if "MaxX" in env_id and r.get("steady_vx") is not None:  # the paper's "reaches": once up to speed
                lines += ["", f"`{env_id}` seed {r['seed']}, eval v_x after the first second from standing: "
                              f"{r['steady_vx']:.2f} m/s (over the whole episodes {r['mean_vx']:.2f})."]
            if causes and not r.get("per_command"):  # the forward tasks: a short eval episode shapes every figure
                ends = ", ".join(f"episode {e['episode'] + 1} at step {e['steps']} ({e['cause']})"
                                 for e in r["early_ends"])
                lines += ["", f"`{env_id}` seed {r['seed']}, eval episodes that ended early: {ends}."]
            if r.get("checkpoint_evals"):
                key, name = (("tracking_error", "tracking error") if r.get("per_command") else ("mean_vx", "mean v_x"))
                points = []
                for c in r["checkpoint_evals"]:
                    ended = _NO_EVAL_STOP.value(c)
                    points.append(f"{c['step']}: {c[key]:.2f}" + (f" ({ended} ended early)" if ended else ""))
                along = ", ".join(points)
                lines += ["", f"`{env_id}` seed {r['seed']}, eval {name} (m/s) along training: {along}; "
                              f"at the end ({r['train_steps']}): {r[key]:.2f}."]
            if "curriculum_opened" in r:
                opened = ", ".join(f"step {s}: ({left}, {right})" for s, left, right in r["curriculum_opened"])
                lines += ["", f"`{env_id}` seed {r['seed']}, curriculum bins open (left, right; 1 to 4 each) after "
                              f"training episodes: {opened or 'none beyond the first (1, 1)'}."]
    path = out / "sim_results.md"
    notes = NOTES_MARKER + "\n"
    if path.exists():  # the hand-written analysis below the marker survives a rerun
        old = path.read_text()
        if NOTES_MARKER in old:
            notes = old[old.index(NOTES_MARKER):]
        else:  # a report without the marker: nothing of it is lost
            backup = path.with_suffix(".md.bak")
            backup.write_text(old)
            print(f"{path} had no notes marker: the old report is kept as {backup}")
    path.write_text("\n".join(lines) + "\n\n" + notes)
    return path


def _criterion_axis(ax: Any, criterion: Criterion, values: list[float], band_label: str) -> None:
    """Shade the band that meets a figure and scale the y axis to it and to the values drawn.

    :param ax: the matplotlib axes.
    :param criterion: the figure.
    :param values: the values drawn on the axes.
    :param band_label: the band's legend entry.
    """
    top = max(values + [criterion.low or 0.0, criterion.high or 0.0]) * 1.15 or 1.0
    ax.axhspan(criterion.low if criterion.low is not None else 0.0,
               criterion.high if criterion.high is not None else top, color="tab:green", alpha=0.15,
               label=band_label)
    ax.set_ylim(0.0, top)
    ax.set_ylabel(criterion.key.replace("_", " ").replace("mean vx", "eval mean v_x (m/s)")
                  .replace("tracking error", "tracking error (m/s)"))


def plot_along_training(runs: list[dict[str, Any]], criterion: Criterion, path: Path, title: str
                        ) -> dict[int, list[tuple[int, float, bool]]]:
    """Each run's headline figure at its checkpoint evaluations and at the end, against the paper's figure.

    A line per seed (runs without checkpoint evaluations are left out); an evaluation in which an episode ended
    early (a fall or a safety stop) is a hollow marker, and the band that meets the figure is shaded.

    :param runs: one env's run summaries.
    :param criterion: the figure drawn (the env's headline one, ``CRITERIA[env_id][0]``).
    :param path: the PNG to write.
    :param title: the figure's title (the env).
    :return: what is drawn: per seed, (step, figure, whether an episode ended early) at each evaluation.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    drawn = {}
    for r in sorted((r for r in runs if r.get("checkpoint_evals")), key=lambda r: r["seed"]):
        points = [*r["checkpoint_evals"], {**r, "step": r["train_steps"]}]
        steps, values = [p["step"] for p in points], [p[criterion.key] for p in points]
        ended = [not _NO_EVAL_STOP.met(p) for p in points]
        (line,) = ax.plot(steps, values, linewidth=1, label=f"seed {r['seed']}")
        ax.scatter([s for s, e in zip(steps, ended) if not e], [v for v, e in zip(values, ended) if not e],
                   color=line.get_color(), s=14, zorder=3)
        ax.scatter([s for s, e in zip(steps, ended) if e], [v for v, e in zip(values, ended) if e],
                   facecolors="none", edgecolors=line.get_color(), s=30, zorder=3)
        drawn[r["seed"]] = list(zip(steps, values, ended))
    _criterion_axis(ax, criterion, [v for points in drawn.values() for _, v, _ in points],
                    f"the paper's figure: {criterion.label}")
    ax.set_xlabel("training step")
    ax.set_title(f"{title}, evaluated along training\n(hollow: an episode ended on a fall or a safety stop)",
                 fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return drawn


def plot_summary(results: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """One panel per env: each seed's headline figure (the env's first criterion) beside the paper's.

    A seed is a dot (filled where it meets the figure, hollow where not), the band that meets it is shaded, and
    the title says how many seeds meet it.

    :param results: runs by env (:func:`load_runs`).
    :param path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    panels = [(env_id, runs, CRITERIA[env_id][0]) for env_id, runs in results.items() if env_id in CRITERIA]
    if not panels:
        return
    columns = min(3, len(panels))
    rows = math.ceil(len(panels) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.0 * rows), squeeze=False)
    for ax, (env_id, runs, criterion) in zip(axes.ravel(), panels):
        checked = criterion.checked(runs)
        seeds, values = [r["seed"] for r in checked], [criterion.value(r) for r in checked]
        met = [bool(criterion.met(r)) for r in checked]
        _criterion_axis(ax, criterion, values, "the paper's figure")
        ax.scatter([s for s, m in zip(seeds, met) if m], [v for v, m in zip(values, met) if m], color="tab:blue",
                   zorder=3, label="meets it")
        ax.scatter([s for s, m in zip(seeds, met) if not m], [v for v, m in zip(values, met) if not m],
                   facecolors="none", edgecolors="tab:red", zorder=3, label="does not")
        if values:
            ax.axhline(statistics.median(values), color="gray", linestyle="--", linewidth=1, label="median")
        ax.set_xlabel("seed")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{env_id.removeprefix('HoneyBadger-').removesuffix('-v0')}: {sum(met)} of {len(met)} seeds",
                     fontsize=10)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("CrossQ after the paper's training budget, each seed against the paper's figure", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    """Parse the arguments, run everything, write the report."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(honeybadger_gym.SIM_ENV_IDS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=None, help="override the config's training length")
    parser.add_argument("--learning-starts", type=int, default=None, help="override the config's random steps")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    parser.add_argument("--models", type=Path, default=None, help="save the trained models in this folder")
    parser.add_argument("--env-kwargs", type=json_keywords, default=None,
                        help='env keywords over the config\'s, as JSON (e.g. \'{"action_filter": "none"}\'); dict '
                             'values (action_filter_kwargs, ...) merge key by key')
    parser.add_argument("--algo-kwargs", type=json_keywords, default=None,
                        help="CrossQ keywords over the config's, as JSON; policy_kwargs merge key by key "
                             '(e.g. \'{"target_entropy": -6.0, "policy_kwargs": {"renorm_warmup_steps": 1000}}\')')
    parser.add_argument("--config", default="crossq",
                        help="rl_zoo3 config: a shipped one's name (crossq, the paper's; crossq_mirror, with mirrored "
                             "replay; crossq_symmetric, with the mirror-equivariant actor too) or a YAML file "
                             "(default: crossq)")
    parser.add_argument("--eval-every", type=int, default=None,
                        help="also evaluate every N steps (of the second half of training, or from --eval-from)")
    parser.add_argument("--eval-from", type=int, default=None, help="the first step --eval-every evaluates")
    parser.add_argument("--report-only", action="store_true",
                        help="only write the report from the runs kept in <out> (runs/ and runs.jsonl.gz)")
    parser.add_argument("--pack", action="store_true",
                        help="after the report, move <out>/runs/*.json into <out>/runs.jsonl.gz")
    parser.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args()
    if args.eval_from is not None and args.eval_every is None:
        parser.error("--eval-from needs --eval-every")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        for env_id in args.envs:
            for seed in args.seeds:
                summary = run(env_id, seed, args.steps, args.out, args.learning_starts, args.threads or None,
                              args.models, args.env_kwargs, args.algo_kwargs, args.config, args.eval_every,
                              args.eval_from)
                printable = {k: v for k, v in summary.items()
                             if k not in ("episodes_log", "per_command", "checkpoint_evals")}
                print(json.dumps(printable), flush=True)
    print(f"wrote {write_report(load_runs(args.out), args.out)}")
    if args.pack:
        print(f"packed the runs into {pack_runs(args.out)}")


if __name__ == "__main__":
    main()
