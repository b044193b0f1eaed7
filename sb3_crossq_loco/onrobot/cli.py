r"""The command line of on-robot sessions (also the ``sb3-crossq-onrobot`` command)::

    python -m sb3_crossq_loco.onrobot train --env HoneyBadger-Real-TrackX-CPG-v0
    python -m sb3_crossq_loco.onrobot train --env HoneyBadger-TrackX-CPG-v0 --realtime      # rehearsal in sim
    python -m sb3_crossq_loco.onrobot train --resume logs/onrobot/HoneyBadger-Real-TrackX-CPG-v0_1
    python -m sb3_crossq_loco.onrobot train --env HoneyBadger-Real-TrackX-CPG-v0 --init-from sim_policy.zip
    python -m sb3_crossq_loco.onrobot play --model policy.onnx --env HoneyBadger-Real-TrackXY-CPG-v0 --commands cmd_vel
    python -m sb3_crossq_loco.onrobot play --model model.zip --env HoneyBadger-TrackXY-CPG-v0 --commands keyboard

``play`` runs a trained policy with no learning (:mod:`sb3_crossq_loco.onrobot.play`): on the robot, the twin or in
simulation, with velocity commands from the keyboard, ``/cmd_vel``, a file of ``time vx vy`` lines or a fixed
``VX,VY``; an ``.onnx`` policy runs without torch.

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
    play = commands.add_parser("play", help="run a trained policy (no learning) with live velocity commands")
    play.add_argument("--model", required=True, type=Path,
                      help="an exported .onnx (no torch needed) or .pt, or an SB3 CrossQ .zip")
    play.add_argument("--env", default=None,
                      help="env id (default: the one the exported policy names); a HoneyBadger-Real-... id runs the "
                           "robot or the twin, a sim id MuJoCo")
    play.add_argument("--commands", default=None, metavar="SOURCE",
                      help="velocity commands: keyboard, cmd_vel (geometry_msgs/Twist on /cmd_vel; silent 0.5 s: "
                           "zero), VX,VY (fixed), or a file of 'time vx vy' lines (default: the task's own)")
    play.add_argument("--step", type=_number(positive=True), default=0.1,
                      help="the keyboard's step per key (m/s)")
    play.add_argument("-n", "--steps", type=_whole(1), default=None, help="stop after this many steps")
    play.add_argument("--seconds", type=_number(positive=True), default=None, help="stop after this long")
    play.add_argument("--seed", type=_whole(0), default=0)
    play.add_argument("--record", type=Path, default=None,
                      help="the run's CSV (default: logs/play/<env>_<n>.csv); --no-record for none")
    play.add_argument("--no-record", action="store_true")
    play.add_argument("--video", type=Path, default=None, help="render a sim env offscreen to a .gif or .mp4")
    play.add_argument("--viewer", action="store_true", help="show a sim env in MuJoCo's viewer (paced at 40 Hz)")
    play.add_argument("--realtime", action="store_true", help="pace a headless sim env at 40 Hz")
    play.add_argument("-conf", "--conf-file", default="crossq",
                      help="for a .zip: the config whose entry's env keywords the policy was trained with")
    play.add_argument("--env-kwargs", nargs="+", action=StoreKeywords, default=None, metavar="KEY:VALUE",
                      help="env keywords over the policy's")
    play.add_argument("--transport", choices=["dds", "ros2"], default=None,
                      help="real robot: the ROS 2 transport (default: the env's, dds)")
    play.add_argument("--domain-id", type=_whole(0, 232), default=None,
                      help="real robot: the ROS 2 domain (default: ROS_DOMAIN_ID, else 0)")
    play.add_argument("--operator", choices=["console", "auto"], default=None,
                      help="real robot: who puts the robot back after a fall (default: console)")
    return root


def play(args: argparse.Namespace) -> dict[str, Any]:
    """Run the ``play`` command (no torch unless the model is a .zip or .pt).

    :param args: the parsed arguments
    :return: the run's summary
    """
    import os

    if args.video is not None:  # offscreen: MuJoCo reads it when first imported (below)
        os.environ.setdefault("MUJOCO_GL", "egl")
    import honeybadger_gym
    from sb3_crossq_loco.onrobot.commands import make_commands
    from sb3_crossq_loco.onrobot.play import PolicyPlayer, load_policy, make_play_env

    predict, file_env_id, file_env_kwargs = load_policy(args.model)
    env_id = args.env or file_env_id
    if env_id is None:
        raise ValueError(f"which env does {args.model.name} run in? Give --env")
    env_kwargs = dict(file_env_kwargs) if file_env_kwargs is not None else None
    if env_kwargs is None:  # a .zip: the config entry's keywords, as it trained
        from sb3_crossq_loco.configs import load_hyperparams

        env_kwargs = load_hyperparams(env_id, args.conf_file)[1]
    env_kwargs["curriculum"] = False  # the commands come from the user (or the task, uniformly)
    env_kwargs.update(args.env_kwargs or {})
    real = env_id in honeybadger_gym.REAL_ENV_IDS
    if real:
        transport_kwargs = dict(env_kwargs.get("transport_kwargs", {}))
        if args.domain_id is not None:
            transport_kwargs["domain_id"] = args.domain_id
        env_kwargs["transport_kwargs"] = transport_kwargs
        if args.transport is not None:
            env_kwargs["transport"] = args.transport
        if args.operator is not None:
            env_kwargs["operator"] = args.operator
    env = make_play_env(env_id, env_kwargs, video=args.video is not None, viewer=args.viewer)
    listener = None
    try:
        transport = getattr(env.unwrapped, "transport", None)
        if args.commands == "cmd_vel" and transport is None:  # a sim env: a transport only to read /cmd_vel
            from honeybadger_gym.real import make_transport

            listener = transport = make_transport(args.transport or "dds", domain_id=args.domain_id)
        commands = make_commands(args.commands, transport, args.step)
    except BaseException:
        env.close()
        raise
    record = None
    if not args.no_record:
        record = args.record
        if record is None:
            root = Path("logs") / "play"
            numbers = [int(p.stem.rsplit("_", 1)[1]) for p in root.glob(f"{env_id}_*.csv")
                       if p.stem.rsplit("_", 1)[1].isdigit()]
            record = root / f"{env_id}_{max(numbers, default=0) + 1}.csv"
    player = PolicyPlayer(env, predict, commands=commands, record=record, steps=args.steps, seconds=args.seconds,
                          seed=args.seed, video=args.video, realtime=args.viewer or args.realtime)
    try:
        summary = player.run()
    finally:
        if listener is not None:
            listener.close()
    print(f"play {summary['stopped']}: {summary['steps']} steps, {summary['episodes']} episodes ended, "
          f"{summary['falls']} falls, {summary['safety_triggers']} safety triggers in {summary['seconds']:.1f} s"
          + (f"; record {summary['record']}" if summary["record"] else ""))
    return summary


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
        if args.command == "play":
            play(args)
        else:
            train(args)
    except (ValueError, FileNotFoundError, CheckpointError, KeyError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        raise SystemExit(f"error: {message}") from error
