"""Hyperparameters of a session from the project's rl_zoo3 config (``zoo_configs/crossq.yml``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_crossq_loco import configs
from sb3_crossq_loco.callbacks import TargetEntropySchedule
from sb3_crossq_loco.configs import config_entry_id

__all__ = ["config_entry_id", "load_hyperparams", "load_session_config"]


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
    return _split(configs.load_entry(env_id, config_file, overrides))


def load_session_config(
    env_id: str, config_file: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, Any], int, list[TargetEntropySchedule]]:
    """What a session takes from its config, from one read of the entry: :func:`load_hyperparams`, and the
    target-entropy schedules of the entry's ``callback`` key, which a session's learner applies before each update,
    at the env steps collected so far (:class:`sb3_crossq_loco.onrobot.learner.Learner`). A session runs no other
    callbacks: it does not train through ``learn``.

    :param env_id: the env id
    :param config_file: the YAML file (default: the project's ``zoo_configs/crossq.yml``)
    :param overrides: keys replacing the config's
    :return: ``(crossq_kwargs, env_kwargs, n_timesteps, entropy_schedules)``, the schedules empty for an entry
        without callbacks
    :raises ValueError: as :func:`load_hyperparams`, and if the entry names a callback other than
        :class:`~sb3_crossq_loco.callbacks.TargetEntropySchedule`
    """
    entry = configs.load_entry(env_id, config_file, overrides)
    hyperparams = _split(entry)
    schedules = configs.entry_callbacks(entry)
    others = [type(callback).__name__ for callback in schedules if not isinstance(callback, TargetEntropySchedule)]
    if others:
        raise ValueError(f"on-robot sessions run no SB3 callbacks (they do not train through learn()), and the "
                         f"config's entry for {env_id} names {', '.join(others)}; only TargetEntropySchedule is "
                         f"applied (by the learner)")
    return (*hyperparams, schedules)  # type: ignore[return-value]


def _split(entry: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], int]:
    """:func:`load_hyperparams` of a loaded entry."""
    policy = entry.get("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"on-robot sessions use CrossQ's MlpPolicy (flat observations), the config says {policy!r}")
    return configs.split_entry(entry)
