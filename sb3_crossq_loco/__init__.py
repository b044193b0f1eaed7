"""CrossQ and friends for Stable-Baselines3, tuned for on-robot quadruped learning.

The algorithms are imported when first used (``from sb3_crossq_loco import CrossQ``), so that the parts that need no
torch (running an exported ONNX policy on the robot computer: ``python -m sb3_crossq_loco.onrobot play``) import
none.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Each public name and the module that defines it.
_EXPORTS = {
    "AQE": "sb3_crossq_loco.aqe",
    "AQEPolicy": "sb3_crossq_loco.aqe",
    "CrossQ": "sb3_crossq_loco.crossq",
    "CrossQPolicy": "sb3_crossq_loco.crossq",
    "TensorReplayBuffer": "sb3_crossq_loco.crossq",
    "AugmentedReplayBuffer": "sb3_crossq_loco.crossq",
    "MirrorReplayBuffer": "sb3_crossq_loco.crossq",
    "CommandRelabelingReplayBuffer": "sb3_crossq_loco.crossq",
    "DroQ": "sb3_crossq_loco.droq",
    "DroQPolicy": "sb3_crossq_loco.droq",
    "REDQ": "sb3_crossq_loco.redq",
    "REDQPolicy": "sb3_crossq_loco.redq",
}

__all__ = [*sorted(_EXPORTS), "__version__"]


def __getattr__(name: str) -> Any:
    """Import an algorithm on first use (PEP 562).

    :param name: the attribute asked for
    :return: the algorithm or policy class
    :raises AttributeError: for a name the package does not export
    """
    if name not in _EXPORTS:
        raise AttributeError(f"module 'sb3_crossq_loco' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
