"""Sim-to-sim robustness of a trained policy: the same deterministic policy under no, the default and the hard domain
randomisation, and on the digital twin with the robot's sensor noise.

Per condition it prints and writes (``--out``, JSON) the mean and steady forward velocity, the tracking error (not
MaxX), the falls and safety stops, and the yaw drift (the twin has no heading: none there). The sim conditions run
the env of the model's config entry (``--config``, evaluation keywords: no curriculum) with
``domain_randomization`` set; each episode draws its own figures. The twin condition starts a twin on
``--domain-id`` (the robot's noise, crouching at start) and runs the real env of the same task against it: the
velocities there are the twin's truth, beside the estimate the policy saw. TrackXY runs the 8 compass directions
per condition, the others ``--episodes`` episodes.

``--label`` names how the model was trained (``"no randomisation"``, ``"default preset"``) in its JSON; ``--report``
reads many such files and prints the docs' table, per env, training and condition, over the models: the median
mean and steady forward velocity, tracking error and yaw drift, and the falls and safety stops per episode.

    python benchmarks/sim_to_sim.py MODEL.zip --env HoneyBadger-TrackX-CPG-v0
    python benchmarks/sim_to_sim.py MODEL.zip --env HoneyBadger-TrackXY-CPG-v0 --config crossq_relabel --out run.json
    python benchmarks/sim_to_sim.py --report results/sim_to_sim/*.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import honeybadger_gym
from honeybadger_gym import constants as C

#: The conditions, in the order they run.
CONDITIONS = ("none", "default", "hard", "twin")
#: The figures kept of each condition's :func:`~sb3_crossq_loco.evaluation.evaluate_locomotion` summary.
KEEP = ("episodes", "mean_vx", "steady_vx", "tracking_error", "steady_tracking_error", "falls", "safety_triggers",
        "yaw_drift_deg", "mean_episode_steps", "early_ends", "estimate")


def evaluate(model: Any, env_id: str, condition: str, config: str, episodes: int, seed: int,
             domain_id: int, episode_steps: int = C.MAX_EPISODE_STEPS) -> dict[str, Any]:
    """One condition's figures.

    :param model: the trained model.
    :param env_id: the simulated env id (the twin condition runs its ``HoneyBadger-Real-`` twin).
    :param condition: one of :data:`CONDITIONS`.
    :param config: the config whose entry gives the env keywords.
    :param episodes: episodes per condition (TrackXY: ignored, one per compass direction).
    :param seed: the first episode's seed.
    :param domain_id: the twin's DDS domain.
    :param episode_steps: the episodes' length (steps; the sim's 10 s by default, the twin's too).
    :return: the kept figures of the evaluation.
    """
    from sb3_crossq_loco.configs import load_hyperparams
    from sb3_crossq_loco.evaluation import compass, evaluate_locomotion, evaluation_env_kwargs

    commands = compass() if "TrackXY" in env_id else None
    if condition != "twin":
        _, env_kwargs, _ = load_hyperparams(env_id, config)
        env_kwargs = {**evaluation_env_kwargs(env_kwargs), "max_episode_steps": episode_steps,
                      "domain_randomization": None if condition == "none" else condition}
        summary = evaluate_locomotion(model, env_id, episodes=episodes, seed=seed, env_kwargs=env_kwargs,
                                      commands=commands)
    else:
        from honeybadger_gym.twin import running_twin

        real_id = env_id.replace("HoneyBadger-", "HoneyBadger-Real-", 1)
        _, env_kwargs, _ = load_hyperparams(real_id, config)
        env_kwargs = {**evaluation_env_kwargs(env_kwargs), "operator": "auto",
                      "transport_kwargs": {"domain_id": domain_id},
                      "max_episode_steps": episode_steps}
        with running_twin(domain_id, noise="robot", pose="crouch"):
            summary = evaluate_locomotion(model, real_id, episodes=episodes, seed=seed, env_kwargs=env_kwargs,
                                          commands=commands)
    return {key: summary.get(key) for key in KEEP}


def table(env_id: str, results: dict[str, dict[str, Any]]) -> str:
    """The printed table of every condition."""
    lines = [f"{env_id}: the deterministic policy per condition",
             f"{'condition':10s} {'mean v_x':>9s} {'steady v_x':>10s} {'track err':>9s} {'falls':>5s} "
             f"{'safety':>6s} {'yaw drift':>9s}"]
    for condition, r in results.items():
        error = "-" if r["tracking_error"] is None else f"{r['tracking_error']:.3f}"
        steady = "-" if r["steady_vx"] is None else f"{r['steady_vx']:.2f}"
        drift = "-" if r["yaw_drift_deg"] is None else f"{r['yaw_drift_deg']:.0f} deg"
        lines.append(f"{condition:10s} {r['mean_vx']:9.2f} {steady:>10s} {error:>9s} {r['falls']:5d} "
                     f"{r['safety_triggers']:6d} {drift:>9s}")
    return "\n".join(lines)


def _median(values: list[float | None]) -> float | None:
    kept = sorted(v for v in values if v is not None)
    if not kept:
        return None
    middle = len(kept) // 2
    return kept[middle] if len(kept) % 2 else (kept[middle - 1] + kept[middle]) / 2


def report(paths: list[Path]) -> str:
    """The markdown table of many models' files (``--out``), grouped by env, training (``--label``) and condition.

    :param paths: JSON files written by this script.
    :return: one table per env; each row holds the medians over that training's models and the falls and safety
        stops per evaluated episode.
    """
    groups: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for path in paths:
        run = json.loads(Path(path).read_text())
        groups.setdefault(run["env"], {}).setdefault(run.get("label") or "unlabelled", []).append(run)

    def cell(value: float | None, digits: int = 2, unit: str = "") -> str:
        return "-" if value is None else f"{value:.{digits}f}{unit}"

    blocks = []
    for env_id, trainings in sorted(groups.items()):
        lines = [f"**{env_id}** (medians over the models; falls and safety stops per episode)", "",
                 "| trained with | models | condition | mean v_x (m/s) | steady v_x | tracking error | falls | "
                 "safety stops | yaw drift |",
                 "|---|---|---|---|---|---|---|---|---|"]
        for label, runs in trainings.items():
            for condition in CONDITIONS:
                rows = [run["results"][condition] for run in runs if condition in run["results"]]
                if not rows:
                    continue
                episodes = sum(r["episodes"] for r in rows)
                lines.append(
                    f"| {label} | {len(rows)} | {condition} | {cell(_median([r['mean_vx'] for r in rows]))} | "
                    f"{cell(_median([r['steady_vx'] for r in rows]))} | "
                    f"{cell(_median([r['tracking_error'] for r in rows]), 3)} | "
                    f"{sum(r['falls'] for r in rows) / episodes:.2f} | "
                    f"{sum(r['safety_triggers'] for r in rows) / episodes:.2f} | "
                    f"{cell(_median([r['yaw_drift_deg'] for r in rows]), 0, ' deg')} |")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def main(argv: list[str] | None = None) -> int:
    """Evaluate a model in every condition asked for; print the table and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path, nargs="?", help="an SB3 zip of CrossQ (or any algorithm --algo names)")
    parser.add_argument("--env", choices=honeybadger_gym.SIM_ENV_IDS, help="the simulated env id (with a model)")
    parser.add_argument("--config", default="crossq", help="the config whose entry gives the env keywords")
    parser.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS))
    parser.add_argument("--episodes", type=int, default=5, help="episodes per condition (not TrackXY)")
    parser.add_argument("--seed", type=int, default=40_000, help="the first episode's seed")
    parser.add_argument("--domain-id", type=int, default=78, help="the twin's DDS domain")
    parser.add_argument("--algo", default="crossq", choices=["crossq", "sac", "droq", "redq", "aqe"])
    parser.add_argument("--out", type=Path, default=None, help="write the figures to this JSON file")
    parser.add_argument("--label", default=None, help="how the model was trained, kept in the JSON for --report")
    parser.add_argument("--report", type=Path, nargs="+", default=None, metavar="JSON",
                        help="print the table of these files (written by --out) instead of evaluating")
    args = parser.parse_args(argv)
    if args.report is not None:
        if args.model is not None:
            parser.error("--report reads JSON files: give no model")
        missing = [str(path) for path in args.report if not path.is_file()]
        if missing:
            parser.error(f"no such file: {', '.join(missing)}")
        print(report(args.report))
        return 0
    if args.model is None or args.env is None:
        parser.error("a model and --env are needed (or --report)")
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    if not args.model.is_file():
        parser.error(f"no model file {args.model}")

    from stable_baselines3 import SAC

    import sb3_crossq_loco

    cls = SAC if args.algo == "sac" else getattr(sb3_crossq_loco, {"crossq": "CrossQ", "droq": "DroQ",
                                                                    "redq": "REDQ", "aqe": "AQE"}[args.algo])
    model = cls.load(args.model, device="cpu")
    results = {}
    for condition in args.conditions:
        results[condition] = evaluate(model, args.env, condition, args.config, args.episodes, args.seed,
                                      args.domain_id)
        print(f"{condition}: mean v_x {results[condition]['mean_vx']:.2f} m/s, falls {results[condition]['falls']}",
              file=sys.stderr, flush=True)
    print(table(args.env, results))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"model": str(args.model), "env": args.env, "config": args.config,
                                        "label": args.label, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
