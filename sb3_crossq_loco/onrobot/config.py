"""Hyperparameters of a session from the project's rl_zoo3 config (``zoo_configs/crossq.yml``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch as th
import yaml

from sb3_crossq_loco.zoo import ZOO_CONFIGS

__all__ = ["config_entry_id", "load_hyperparams"]

#: rl_zoo3 keys that are not CrossQ constructor arguments (handled by the session or ignored).
_NOT_ALGORITHM_KEYS = ("n_timesteps", "policy", "env_kwargs", "monitor_kwargs", "normalize", "n_envs", "frame_stack",
                       "env_wrapper", "callback", "vec_env_wrapper")


def config_entry_id(env_id: str, config: dict[str, Any]) -> str:
    """The config entry of an env: its own, or for a real-robot id (``HoneyBadger-Real-TrackX-CPG-v0``) that of the
    simulated env of the same task and control (``HoneyBadger-TrackX-CPG-v0``), whose figures it shares.

    :param env_id: the env id
    :param config: the parsed config file
    :return: the key of the entry
    :raises KeyError: if neither is in the config
    """
    if env_id in config:
        return env_id
    sim_id = env_id.replace("-Real-", "-")
    if sim_id in config:
        return sim_id
    raise KeyError(f"no entry for {env_id!r} (nor {sim_id!r}) in the config; it has {sorted(config)}")


def load_hyperparams(
    env_id: str, config_file: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, Any], int]:
    """CrossQ keywords, env keywords and session length of an env from an rl_zoo3 config.

    :param env_id: the env id
    :param config_file: the YAML file (default: the project's ``zoo_configs/crossq.yml``)
    :param overrides: keys replacing the config's (rl_zoo3 names, e.g. ``learning_starts``, ``batch_size``)
    :return: ``(crossq_kwargs, env_kwargs, n_timesteps)`` (the real env takes the sim env's task keywords:
        ``action_filter``, ``curriculum``, ...)
    """
    path = Path(config_file) if config_file is not None else ZOO_CONFIGS / "crossq.yml"
    if not path.is_file():
        raise FileNotFoundError(f"config file {path} does not exist")
    config = yaml.safe_load(path.read_text())
    entry_id = config_entry_id(env_id, config)
    entry = {**config[entry_id], **(overrides or {})}
    env_kwargs = dict(entry.get("env_kwargs") or {})
    n_timesteps = int(float(entry.get("n_timesteps", 20_000)))
    policy = entry.get("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"on-robot sessions use CrossQ's MlpPolicy (flat observations), the config says {policy!r}")
    kwargs = {key: value for key, value in entry.items() if key not in _NOT_ALGORITHM_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):  # rl_zoo3 writes them as a Python expression
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"], {"dict": dict, "nn": th.nn, "th": th})  # noqa: S307
    for key in ("buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps", "policy_delay"):
        if key in kwargs and isinstance(kwargs[key], float):
            kwargs[key] = int(kwargs[key])
    return kwargs, env_kwargs, n_timesteps
