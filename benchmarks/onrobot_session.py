"""On-robot sessions against the digital twin: the paper's result on our stack, and a session's timing.

``--paper`` (the result): for each seed, the paper's sessions, each against a fresh twin over DDS on loopback (the
real env and the on-robot session, unchanged): 20,000 steps of TrackX-CPG and TrackX-JTP (``zoo_configs/crossq.yml``)
and 50,000 of TrackXY-CPG (``crossq_relabel.yml``). Then the learned policy is measured, deterministic:

- **on the twin**, through the real env: TrackX two 20 s episodes, TrackXY one 10 s episode per compass direction;
  the twin's truth (``info["true_velocity"]``) beside the estimate the policy saw (``info["velocity"]``);
- **in the sim env** of the same task (the robot's CPG frequency, ``velocity_source="shadow"``, the robot's sensor
  noise): TrackX three 10 s episodes, TrackXY the 8 compass directions; true velocity and tracking error, and the
  estimate's bias.

Each run is written to ``<out>/<env>_s<seed>.json``, and ``<out>/onrobot_results.md`` reports them all against the
goals: TrackX's true velocity in its band (0.45 to 1.0 m/s), |truth - estimate| of the mean forward velocity at most
0.05 m/s, TrackXY-CPG's true tracking error at most 0.15 m/s; ``<out>/onrobot_results.png`` draws each session's
training episodes (true and estimated forward velocity). ``--report-only`` rewrites both from the runs.

Without ``--paper`` (the timing): one session of ``--steps`` (1,000) with ``--learning-starts`` (200) against the twin
(``--target twin``) or the simulator paced at 40 Hz (``--target sim``), its figures printed as JSON. With
``--compile on`` the learner compiles its updates during the warm-up; after the session, the same model's compiled
``train(1)`` is timed on the learner's one thread (median of 5 blocks of 50 updates) as the baseline of the session's
``update_seconds_mean`` (the goal: at most 1.2x, ``session_over_compiled``), back to back and then at the session's
pace, one update per control tick with the thread asleep in between (``session_over_paced``: what the control loop
beside the learner costs it, apart from what the duty cycle itself costs an update).

    python benchmarks/onrobot_session.py --paper [--seeds 0 1 2] [--sessions TrackX-CPG TrackX-JTP TrackXY-CPG]
    python benchmarks/onrobot_session.py [--target twin|sim] [--steps 1000] [--learning-starts 200] [--compile on]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from honeybadger_gym import constants as C

KEYS = ("steps", "episodes", "falls", "safety_triggers", "interventions", "overruns", "timed_ticks",
        "overrun_fraction", "updates", "utd", "update_seconds_mean", "catch_ups", "catch_up_seconds", "tick_period",
        "loop_work", "elapsed", "checkpoint_write_seconds", "checkpoint_bytes", "rejected_transitions",
        "skipped_updates", "end_causes")

#: The paper's sessions: short name -> (real env id, env steps, config).
SESSIONS = {
    "TrackX-CPG": ("HoneyBadger-Real-TrackX-CPG-v0", 20_000, "crossq"),
    "TrackX-JTP": ("HoneyBadger-Real-TrackX-JTP-v0", 20_000, "crossq"),
    "TrackXY-CPG": ("HoneyBadger-Real-TrackXY-CPG-v0", 50_000, "crossq_relabel"),
}
#: The goals, as (figure, bound) checks of a run file's ``goals``.
TRACK_X_BAND = (0.45, 1.0)
ESTIMATE_GAP = 0.05
TRACK_XY_ERROR = 0.15


def _twin_evaluation(model: Any, env_id: str, domain: int, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The deterministic policy on the twin through the real env: truth and estimate of each step."""
    import gymnasium as gym

    from sb3_crossq_loco.evaluation import compass

    tracking = "TrackXY" in env_id
    plan = [{"command": c} for c in compass()] if tracking else [None, None]
    env = gym.make(env_id, max_episode_steps=400 if tracking else C.MAX_EPISODE_STEPS_ROBOT,
                   **{**env_kwargs, "operator": "auto", "transport_kwargs": {"domain_id": domain}})
    truth, seen, errors, true_errors, falls = [], [], [], [], 0
    for i, options in enumerate(plan):
        obs, _ = env.reset(seed=20_000 + i, options=options)
        done, k = False, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done, k = terminated or truncated, k + 1
            if k > C.STARTUP_STEPS and "true_velocity" in info:
                truth.append(np.asarray(info["true_velocity"][:2], dtype=float))
                seen.append(np.asarray(info["velocity"][:2], dtype=float))
                command = np.asarray(info["command"], dtype=float)
                errors.append(float(np.linalg.norm(seen[-1] - command)))
                true_errors.append(float(np.linalg.norm(truth[-1] - command)))
        falls += int(bool(info.get("fell")) or info.get("safety_trigger") is not None)
    env.close()
    truth_arr, seen_arr = np.array(truth).reshape(-1, 2), np.array(seen).reshape(-1, 2)
    return {"steps": len(truth), "episodes": len(plan), "early_ends": falls,
            "true_mean_velocity": truth_arr.mean(axis=0).tolist(),
            "estimated_mean_velocity": seen_arr.mean(axis=0).tolist(),
            "truth_minus_estimate": (truth_arr - seen_arr).mean(axis=0).tolist(),
            "true_tracking_error": float(np.mean(true_errors)) if true_errors else None,
            "estimated_tracking_error": float(np.mean(errors)) if errors else None}


def _sim_evaluation(model: Any, env_id: str, config: str) -> dict[str, Any]:
    """The deterministic policy in the sim env of the same task and control, the robot's CPG frequency."""
    from sb3_crossq_loco.configs import load_hyperparams
    from sb3_crossq_loco.evaluation import compass, evaluate_locomotion, evaluation_env_kwargs

    sim_id = env_id.replace("-Real-", "-")
    _, env_kwargs, _ = load_hyperparams(sim_id, config)
    env_kwargs = {**evaluation_env_kwargs(env_kwargs), "velocity_source": "shadow", "observation_noise": "robot"}
    if "CPG" in sim_id:
        env_kwargs["cpg_frequency"] = C.CPG_FREQUENCY_ROBOT
    commands = compass() if "TrackXY" in sim_id else None
    summary = evaluate_locomotion(model, sim_id, seed=30_000, env_kwargs=env_kwargs, commands=commands)
    keep = ("mean_vx", "steady_vx", "tracking_error", "steady_tracking_error", "yaw_drift_deg", "falls",
            "safety_triggers", "estimate", "per_command")
    return {key: summary.get(key) for key in keep}


def goals(run: dict[str, Any]) -> dict[str, bool]:
    """The goals a run meets: each name to met or not (only those that apply to its task)."""
    twin, sim = run["twin_evaluation"], run["sim_evaluation"]
    met = {"truth - estimate <= 0.05 m/s": abs(twin["truth_minus_estimate"][0]) <= ESTIMATE_GAP
           and (math.hypot(*twin["truth_minus_estimate"]) <= ESTIMATE_GAP or "TrackXY" not in run["env_id"])}
    if "TrackXY" in run["env_id"]:
        met["true tracking error <= 0.15 m/s (twin)"] = twin["true_tracking_error"] <= TRACK_XY_ERROR
        met["true tracking error <= 0.15 m/s (sim)"] = sim["tracking_error"] <= TRACK_XY_ERROR
    else:
        low, high = TRACK_X_BAND
        met["true v_x in the band (twin)"] = low <= twin["true_mean_velocity"][0] <= high
        met["true v_x in the band (sim)"] = low <= sim["mean_vx"] <= high
    return met


def paper_session(name: str, seed: int, out: Path, domain: int, steps: int | None = None,
                  learning_starts: int | None = None) -> dict[str, Any]:
    """One of the paper's sessions against a fresh twin, and the learned policy measured; the run file written.

    :param name: a key of :data:`SESSIONS`.
    :param seed: the session's seed.
    :param out: the folder of the run files.
    :param domain: the DDS domain of the twin.
    :param steps: the session's length (None: the paper's).
    :param learning_starts: the uniform steps before learning (None: the config's).
    :return: the run's figures.
    """
    from honeybadger_gym.twin import running_twin
    from sb3_crossq_loco import CrossQ
    from sb3_crossq_loco.evaluation import evaluation_env_kwargs
    from sb3_crossq_loco.onrobot import OnRobotSession

    env_id, paper_steps, config = SESSIONS[name]
    steps = paper_steps if steps is None else steps
    run_dir = Path(tempfile.mkdtemp(prefix=f"onrobot-{name}-s{seed}-"))
    started = time.perf_counter()
    with running_twin(domain, pose="crouch"):
        hyperparams = None if learning_starts is None else {"learning_starts": learning_starts}
        session = OnRobotSession(env_id, log_dir=run_dir / "run", total_steps=steps, config_file=config, seed=seed,
                                 env_kwargs={"transport_kwargs": {"domain_id": domain}, "operator": "auto"},
                                 hyperparams=hyperparams, console="plain", status_every=60.0, log_formats=("csv",))
        summary = session.run()
        model = CrossQ.load(summary["final_model"], device="cpu")
        kept = {k: v for k, v in session.env_kwargs.items() if k not in ("transport_kwargs", "operator")}
        twin = _twin_evaluation(model, env_id, domain, evaluation_env_kwargs(kept))
    sim = _sim_evaluation(model, env_id, config)
    progress = (run_dir / "run" / "progress.csv").read_text().splitlines()
    header = progress[0].split(",")
    episodes = [dict(zip(header, line.split(","))) for line in progress[1:]]
    velocities = [(float(e["onrobot/forward_velocity"]), float(e["onrobot/true_forward_velocity"]))
                  for e in episodes if e.get("onrobot/true_forward_velocity")]
    run = {"env_id": env_id, "session": name, "seed": seed, "config": config, "session_steps": steps,
           **{key: summary.get(key) for key in KEYS}, "wall_clock": time.perf_counter() - started,
           "twin_evaluation": twin, "sim_evaluation": sim,
           "training_velocity_by_episode": velocities, "load_average": os.getloadavg()}
    run["goals"] = goals(run)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{env_id}_s{seed}.json").write_text(json.dumps(run, indent=1))
    return run


def report(out: Path) -> str:
    """The Markdown report of every run file in ``out`` (also written to ``out/onrobot_results.md``)."""
    runs = [json.loads(p.read_text()) for p in sorted(out.glob("HoneyBadger-Real-*_s*.json"))]
    lines = ["# On-robot sessions against the twin", "",
             "Written by `benchmarks/onrobot_session.py --paper`: each session against a fresh twin (the real env "
             "over DDS on loopback, the robot's sensor noise), then the learned deterministic policy on the twin "
             "(truth from its odometry topic beside the estimate the policy saw) and in the sim env (the robot's CPG "
             "frequency, the estimator running beside the true velocity).", "",
             "| session | seed | wall clock | overruns | UTD | falls | safety | interventions | rejected | "
             "twin: true / estimated v_x (m/s) | twin: true tracking error | sim: v_x / tracking error | goals met |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for run in runs:
        twin, sim = run["twin_evaluation"], run["sim_evaluation"]
        met = run["goals"]
        error = twin["true_tracking_error"]
        lines.append(
            f"| {run['session']} ({run['session_steps']:,} steps) | {run['seed']} | {run['elapsed'] / 60:.1f} min | "
            f"{run['overruns']} of {run['timed_ticks']:,} | {run['utd']:.3f} | {run['falls']} | "
            f"{run['safety_triggers']} | {run['interventions']} | {run.get('rejected_transitions', 0)} | "
            f"{twin['true_mean_velocity'][0]:.2f} / {twin['estimated_mean_velocity'][0]:.2f} | "
            f"{'-' if error is None else f'{error:.3f}'} | {sim['mean_vx']:.2f} / "
            f"{'-' if sim['tracking_error'] is None else format(sim['tracking_error'], '.3f')} | "
            f"{sum(met.values())} of {len(met)} |")
    lines += ["", "Goals (each run):", ""]
    for run in runs:
        missed = [name for name, ok in run["goals"].items() if not ok]
        lines.append(f"- {run['session']} seed {run['seed']}: " + ("all met" if not missed else
                                                                   "missed: " + "; ".join(missed)))
    text = "\n".join(lines) + "\n"
    (out / "onrobot_results.md").write_text(text)
    return text


def plot(out: Path) -> Path | None:
    """Each session's training episodes, true and estimated forward velocity, drawn to ``out/onrobot_results.png``.

    :param out: the folder of the run files.
    :return: the figure's path, or None without run files.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [json.loads(p.read_text()) for p in sorted(out.glob("HoneyBadger-Real-*_s*.json"))]
    if not runs:
        return None
    names = [name for name in SESSIONS if any(run["session"] == name for run in runs)]
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names):
        for run in (r for r in runs if r["session"] == name):
            velocities = np.asarray(run["training_velocity_by_episode"], dtype=float).reshape(-1, 2)
            episodes = np.arange(1, len(velocities) + 1)
            line, = ax.plot(episodes, velocities[:, 1], lw=1.4, label=f"seed {run['seed']}: true")
            ax.plot(episodes, velocities[:, 0], lw=1.0, ls="--", color=line.get_color(), label="estimate")
        if name.startswith("TrackX-"):
            ax.axhspan(*TRACK_X_BAND, color="tab:green", alpha=0.1, label="TrackX band")
        ax.set_title(f"{name} against the twin")
        ax.set_xlabel("training episode")
        ax.set_ylabel("mean forward velocity (m/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = out / "onrobot_results.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _compiled_update_seconds(model: Any, blocks: int = 5, updates: int = 50, period: float | None = None) -> float:
    """The median seconds per update of ``model.train(1)`` on one thread, as the on-robot learner runs it.

    :param model: the session's model (compiled)
    :param blocks: blocks of ``updates`` updates; the median block counts
    :param updates: updates per block
    :param period: ``None``: the updates back to back; else one update per ``period`` seconds, the thread asleep
        in between, as the learner keeps pace with the control loop (nothing else runs in the process). An update
        that starts after a sleep finds its weights and code evicted from the caches by whatever ran meanwhile.
    :return: seconds per update
    """
    import torch as th

    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        model.train(gradient_steps=updates, batch_size=model.batch_size)  # warm: any graph still to build
        times = []
        for _ in range(blocks):
            spent = 0.0
            for _ in range(updates):
                start = time.perf_counter()
                model.train(gradient_steps=1, batch_size=model.batch_size)
                took = time.perf_counter() - start
                spent += took
                if period is not None:
                    time.sleep(max(period - took, 0.0))
            times.append(spent / updates)
    finally:
        th.set_num_threads(threads)
    return float(np.median(times))


def timing(args: argparse.Namespace) -> None:
    """One session's timing figures, printed as JSON."""
    from sb3_crossq_loco.onrobot import OnRobotSession

    use_compile = {"on": True, "off": False, "auto": "auto"}[args.compile]
    options = dict(total_steps=args.steps or 1000,
                   hyperparams={"learning_starts": args.learning_starts or 200, "use_compile": use_compile},
                   checkpoint_every=args.checkpoint_every, console="none", log_formats=("csv",), seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        if args.target == "sim":
            session = OnRobotSession("HoneyBadger-TrackX-CPG-v0", log_dir=Path(tmp) / "run", realtime=True,
                                     **options)
            summary = session.run()
        else:
            from honeybadger_gym.twin import running_twin

            with running_twin(args.domain_id, pose="crouch"):
                session = OnRobotSession(
                    "HoneyBadger-Real-TrackX-CPG-v0", log_dir=Path(tmp) / "run",
                    env_kwargs={"transport_kwargs": {"domain_id": args.domain_id}, "operator": "auto"},
                    **options)
                summary = session.run()
    figures = {key: summary.get(key) for key in KEYS + ("compiled", "compile_seconds")}
    if summary.get("compiled"):
        figures["compiled_train_seconds"] = _compiled_update_seconds(session.model)
        figures["session_over_compiled"] = summary["update_seconds_mean"] / figures["compiled_train_seconds"]
        # the same updates at the session's pace (one per control tick), alone in the process: what a 40 Hz duty
        # cycle costs an update on this machine, without the control loop beside it
        period = summary["tick_period"]["p50"] if summary.get("tick_period") else 1 / 40
        figures["compiled_train_paced_seconds"] = _compiled_update_seconds(session.model, period=period)
        figures["session_over_paced"] = summary["update_seconds_mean"] / figures["compiled_train_paced_seconds"]
    figures["load_average"] = os.getloadavg()
    print(json.dumps(figures, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--paper", action="store_true", help="the paper's sessions and their learned policies")
    parser.add_argument("--sessions", nargs="+", choices=list(SESSIONS), default=list(SESSIONS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("results/onrobot"))
    parser.add_argument("--report-only", action="store_true", help="only rewrite the report from <out>")
    parser.add_argument("--target", choices=["twin", "sim"], default="twin")
    parser.add_argument("--steps", type=int, default=None,
                        help="a session's length (default: 1,000 for the timing, the paper's with --paper)")
    parser.add_argument("--learning-starts", type=int, default=None,
                        help="uniform steps before learning (default: 200 for the timing, the config's with --paper)")
    parser.add_argument("--checkpoint-every", type=int, default=500)
    parser.add_argument("--domain-id", type=int, default=77)
    parser.add_argument("--compile", choices=["auto", "on", "off"], default="auto",
                        help="the session's use_compile (timing only)")
    args = parser.parse_args()
    os.environ.setdefault("CYCLONEDDS_URI", (C.ASSETS_DIR / "cyclonedds-loopback.xml").as_uri())  # before any DDS
    if args.report_only:
        print(report(args.out))
        plot(args.out)
        return
    if not args.paper:
        timing(args)
        return
    for seed in args.seeds:
        for name in args.sessions:
            run = paper_session(name, seed, args.out, args.domain_id, args.steps, args.learning_starts)
            twin = run["twin_evaluation"]
            print(f"{name} seed {seed}: {run['elapsed'] / 60:.1f} min, {run['overruns']} overruns, "
                  f"UTD {run['utd']:.3f}, {run['falls']} falls; twin true v_x {twin['true_mean_velocity'][0]:.3f} "
                  f"(estimate {twin['estimated_mean_velocity'][0]:.3f}); goals {run['goals']}", flush=True)
    print(report(args.out))
    plot(args.out)


if __name__ == "__main__":
    main()
