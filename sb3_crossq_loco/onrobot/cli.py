r"""The command line of on-robot sessions (also the ``sb3-crossq-onrobot`` command)::

    python -m sb3_crossq_loco.onrobot train --env HoneyBadger-Real-TrackX-CPG-v0
    python -m sb3_crossq_loco.onrobot train --env HoneyBadger-TrackX-CPG-v0 --realtime      # rehearsal in sim
    python -m sb3_crossq_loco.onrobot train --resume logs/onrobot/HoneyBadger-Real-TrackX-CPG-v0_1
    python -m sb3_crossq_loco.onrobot train --env HoneyBadger-Real-TrackX-CPG-v0 --init-from sim_policy.zip

Hyperparameters come from ``zoo_configs/crossq.yml`` (a real-robot id uses the entry of its simulated env);
``-params key:value`` overrides them, ``--env-kwargs key:value`` adds env keywords (values are Python
literals, as in rl_zoo3, read without ``eval``). Every option, hyperparameter and env keyword is checked before
the robot moves: a wrong one is a one-line error naming it. Ctrl-C sends the robot to damping, writes a checkpoint
and exits.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from honeybadger_gym import constants as C
from sb3_crossq_loco.configs import StoreKeywords
from sb3_crossq_loco.onrobot.checkpoint import CheckpointError

__all__ = ["main", "parser"]


def _whole(minimum: int, maximum: int | None = None) -> Any:
    """An argparse ``type=``: a whole number in [minimum, maximum]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f"at least {minimum}" if maximum is None else f"in {minimum}..{maximum}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value}")
        return value

    return parse


def _number(positive: bool) -> Any:
    """An argparse ``type=``: a finite number (seconds, a ratio), above 0 or at least 0."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            raise argparse.ArgumentTypeError(f"must be a finite number {'above' if positive else 'of at least'} 0, "
                                             f"got {text}")
        return value

    return parse


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m sb3_crossq_loco.onrobot``."""
    root = argparse.ArgumentParser(prog="python -m sb3_crossq_loco.onrobot", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = root.add_subparsers(dest="command", required=True)
    train = commands.add_parser("train", help="run (or resume) a training session")
    train.add_argument("--env", help="env id, e.g. HoneyBadger-Real-TrackX-CPG-v0 (a sim id for a rehearsal)")
    train.add_argument("-n", "--steps", type=_whole(1), default=None,
                       help="session length in env steps (default: the config's n_timesteps)")
    train.add_argument("--realtime", action="store_true",
                       help="pace a sim env at the robot's 40 Hz wall-clock (a rehearsal of a session's timing)")
    train.add_argument("--log-dir", default=None, help="run directory (default: logs/onrobot/<env>_<n>)")
    train.add_argument("--resume", nargs="?", const="", default=None, metavar="RUN_DIR",
                       help="continue a run from its newest complete checkpoint (default RUN_DIR: --log-dir, or "
                            "the newest logs/onrobot/<env>_<n>)")
    train.add_argument("--checkpoint-every", type=_whole(1), default=None,
                       help=f"env steps between checkpoints (default {C.ONROBOT_CHECKPOINT_EVERY})")
    train.add_argument("--keep-checkpoints", type=_whole(1), default=None,
                       help=f"checkpoints kept (default {C.ONROBOT_KEEP_CHECKPOINTS})")
    train.add_argument("--init-from", default=None, metavar="ZIP",
                       help="start from a CrossQ zip trained in simulation (fine-tuning)")
    train.add_argument("--utd", type=_number(positive=True), default=None,
                       help="update-to-data ratio (default: the config's, 1)")
    train.add_argument("--learning-starts", type=_whole(0), default=None,
                       help="env steps before learning (default: the config's)")
    train.add_argument("--seed", type=_whole(0), default=None)
    train.add_argument("--catch-up", type=_number(positive=False), default=None, metavar="SECONDS",
                       help="when the learner falls behind the loop, wait for it between episodes (the robot in "
                            f"damping) for at most this long (default {C.ONROBOT_CATCH_UP_LIMIT:g}; 0: never)")
    train.add_argument("-conf", "--conf-file", default=None,
                       help="rl_zoo3 config: a file, or a shipped one's name (crossq_mirror: with mirrored replay; "
                            "crossq_symmetric: with a mirror-equivariant actor) "
                            "(default: zoo_configs/crossq.yml)")
    train.add_argument("-params", "--hyperparams", nargs="+", action=StoreKeywords, default=None,
                       metavar="KEY:VALUE",
                       help="override hyperparameters, e.g. -params batch_size:128 learning_rate:0.005")
    train.add_argument("--env-kwargs", nargs="+", action=StoreKeywords, default=None, metavar="KEY:VALUE",
                       help="env keywords, e.g. --env-kwargs operator:'\"auto\"'")
    train.add_argument("--domain-id", type=_whole(0, 232), default=None,
                       help="real robot: the ROS 2 domain of the robot or the twin (default: ROS_DOMAIN_ID, "
                            "else 0; sets --env-kwargs transport_kwargs)")
    train.add_argument("--operator", choices=["console", "auto"], default=None,
                       help="real robot: who puts the robot back after a fall: a person at the console "
                            "(default) or the twin (auto)")
    train.add_argument("--console", choices=["auto", "rich", "plain", "none"], default="auto",
                       help="live panel (rich), status lines (plain) or nothing; auto: rich on a terminal")
    train.add_argument("--status-every", type=_number(positive=True), default=1.0,
                       help="seconds between plain status lines")
    train.add_argument("--log-formats", default="stdout,csv",
                       help="SB3 logger formats, comma-separated (stdout, csv, tensorboard, json, log)")
    return root


def _resume_dir(args: argparse.Namespace) -> Path:
    if args.resume:
        return Path(args.resume)
    if args.log_dir:
        return Path(args.log_dir)
    if not args.env:
        raise SystemExit("error: --resume needs a run directory, --log-dir or --env")
    root = Path("logs") / "onrobot"
    runs = [p for p in root.glob(f"{args.env}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    if not runs:
        raise SystemExit(f"error: --resume: no run of {args.env} in {root}/")
    return max(runs, key=lambda p: int(p.name.rsplit("_", 1)[1]))


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Run the ``train`` command.

    :param args: the parsed arguments
    :return: the session's summary
    """
    from sb3_crossq_loco.onrobot.session import OnRobotSession

    hyperparams = dict(args.hyperparams or {})
    if args.learning_starts is not None:
        hyperparams["learning_starts"] = args.learning_starts
    options: dict[str, Any] = {"console": args.console, "status_every": args.status_every,
                               "log_formats": tuple(f for f in args.log_formats.split(",") if f)}
    for name, value in (("total_steps", args.steps), ("checkpoint_every", args.checkpoint_every),
                        ("keep_checkpoints", args.keep_checkpoints), ("utd", args.utd), ("seed", args.seed),
                        ("catch_up", args.catch_up)):
        if value is not None:
            options[name] = value
    env_kwargs = dict(args.env_kwargs or {})
    if args.domain_id is not None:
        env_kwargs["transport_kwargs"] = {**env_kwargs.get("transport_kwargs", {}), "domain_id": args.domain_id}
    if args.operator is not None:
        env_kwargs["operator"] = args.operator
    if args.resume is not None:
        if args.init_from:
            raise SystemExit("error: --init-from starts a new session; it cannot be combined with --resume")
        if hyperparams or args.env_kwargs or args.conf_file:
            raise SystemExit("error: a resumed session keeps its hyperparameters and env keywords "
                             "(see session.json in the run directory); drop -params / --env-kwargs / -conf")
        run_dir = _resume_dir(args)
        if args.realtime:
            options["realtime"] = True
        if env_kwargs:  # --domain-id / --operator: the robot's network or operator may change between segments
            options["env_kwargs"] = env_kwargs
        # a resume of another env is refused before anything is made or written
        session = OnRobotSession.resume(run_dir, env_id=args.env, **options)
    else:
        if not args.env:
            raise SystemExit("error: train needs --env (or --resume)")
        session = OnRobotSession(args.env, log_dir=args.log_dir, hyperparams=hyperparams, env_kwargs=env_kwargs,
                                 config_file=args.conf_file, realtime=args.realtime, init_from=args.init_from,
                                 **options)
    return session.run()


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m sb3_crossq_loco.onrobot`` and ``sb3-crossq-onrobot``.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        train(args)
    except (ValueError, FileNotFoundError, CheckpointError, KeyError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        raise SystemExit(f"error: {message}") from error
