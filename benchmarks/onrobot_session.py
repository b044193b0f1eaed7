"""The timing of an on-robot session: tick overruns, tick period, achieved update-to-data ratio, checkpoint cost.

Runs a session of ``--steps`` env steps with the config's networks (256 x 256, batch 128, the paper's
settings from ``zoo_configs/crossq.yml``; learning after ``--learning-starts`` uniform steps) against the
digital twin over DDS on the loopback interface (``--target twin``: the real env, unchanged) or against the
simulator paced at 40 Hz wall-clock (``--target sim``), and prints the session's figures as JSON.

    python benchmarks/onrobot_session.py [--target twin|sim] [--steps 1000] [--learning-starts 200]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from honeybadger_gym import constants as C

KEYS = ("steps", "episodes", "falls", "safety_triggers", "interventions", "overruns", "timed_ticks",
        "overrun_fraction", "updates", "utd", "update_seconds_mean", "catch_ups", "catch_up_seconds", "tick_period",
        "loop_work", "elapsed", "checkpoint_write_seconds", "checkpoint_bytes")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target", choices=["twin", "sim"], default="twin")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--learning-starts", type=int, default=200)
    parser.add_argument("--checkpoint-every", type=int, default=500)
    parser.add_argument("--domain-id", type=int, default=77)
    args = parser.parse_args()
    os.environ.setdefault("CYCLONEDDS_URI", (C.ASSETS_DIR / "cyclonedds-loopback.xml").as_uri())  # before any DDS

    from sb3_crossq_loco.onrobot import OnRobotSession

    options = dict(total_steps=args.steps, hyperparams={"learning_starts": args.learning_starts},
                   checkpoint_every=args.checkpoint_every, console="none", log_formats=("csv",), seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        if args.target == "sim":
            summary = OnRobotSession("HoneyBadger-TrackX-CPG-v0", log_dir=Path(tmp) / "run", realtime=True,
                                     **options).run()
        else:
            from honeybadger_gym.twin import running_twin

            with running_twin(args.domain_id, pose="crouch"):
                summary = OnRobotSession(
                    "HoneyBadger-Real-TrackX-CPG-v0", log_dir=Path(tmp) / "run",
                    env_kwargs={"transport_kwargs": {"domain_id": args.domain_id}, "operator": "auto"},
                    **options).run()
    figures = {key: summary.get(key) for key in KEYS}
    figures["load_average"] = os.getloadavg()
    print(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
