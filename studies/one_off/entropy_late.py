r"""The one-off of 2026-12-18, afternoon: ``paper_sim.py`` with CrossQ's target entropy lowered late in training.

The target stays at the config's -6 up to step ``TE_FROM`` and falls linearly to ``TE_END`` at step 20,000. Run from a
checkout of commit 6f780b6 or later (results/notebook.md, "Found on 2026-12-18, afternoon"), e.g.::

    TE_FROM=10000 TE_END=-24 PYTHONPATH=. python studies/one_off/entropy_late.py \
        --envs HoneyBadger-MaxX-JTP-v0 --seeds 6 --out /tmp/entropy_late

It patches ``CrossQ.train`` to set ``target_entropy`` before each update. Since the evening of 2026-12-18 the same
schedule is ``sb3_crossq_loco.callbacks.TargetEntropySchedule``, which gives the same runs to the last bit
(``results/studies/configs/crossq_entropy_late.yml``; ``tests/test_callbacks.py``).
"""

import os
import sys
from pathlib import Path

from sb3_crossq_loco.crossq import crossq as cq

REPO = Path(__file__).resolve().parents[3]
T0, TE, START = int(os.environ["TE_FROM"]), float(os.environ["TE_END"]), -6.0
_train = cq.CrossQ.train


def train(self: cq.CrossQ, *args: object, **kwargs: object) -> None:
    """CrossQ's update, with the target entropy of this step set first."""
    frac = min(max((self.num_timesteps - T0) / (20_000 - T0), 0.0), 1.0)
    self.target_entropy = START + frac * (TE - START)
    _train(self, *args, **kwargs)


cq.CrossQ.train = train
sys.path.insert(0, str(REPO / "benchmarks"))
import paper_sim  # noqa: E402

paper_sim.main()
