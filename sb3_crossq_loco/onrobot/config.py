"""Hyperparameters of a session from the project's rl_zoo3 config (``zoo_configs/crossq.yml``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_crossq_loco import configs
from sb3_crossq_loco.configs import config_entry_id

__all__ = ["config_entry_id", "load_hyperparams"]


def load_hyperparams(
    env_id: str, config_file: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, Any], int]:
    """CrossQ keywords, env keywords and session length of an env from an rl_zoo3 config.

    :param env_id: the env id
    :param config_file: the YAML file (default: the project's ``zoo_configs/crossq.yml``)
    :param overrides: keys replacing the config's (rl_zoo3 names, e.g. ``learning_starts``, ``batch_size``)
    :return: ``(crossq_kwargs, env_kwargs, n_timesteps)`` (the real env takes the sim env's task keywords:
        ``action_filter``, ``curriculum``, ...)
    :raises ValueError: if the entry names a policy other than ``MlpPolicy``
    """
    entry = configs.load_entry(env_id, config_file, overrides)
    policy = entry.get("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"on-robot sessions use CrossQ's MlpPolicy (flat observations), the config says {policy!r}")
    return configs.split_entry(entry)
