"""CrossQ's defaults for a known env: the keywords of its entry in a shipped config (``zoo_configs/crossq.yml``).

``CrossQ("MlpPolicy", gym.make("HoneyBadger-TrackX-JTP-v0"))`` runs what the shipped config runs on that env: every
constructor keyword the call does not give is taken from the env's entry (``policy_kwargs`` and
``replay_buffer_kwargs`` key by key), and the entry's callbacks (MaxX-JTP's target-entropy schedule) join every
:meth:`~sb3_crossq_loco.crossq.CrossQ.learn` call. The env's own figures of the entry (reward scale, filter start,
curriculum) are the registered envs' defaults, so ``gym.make(env_id)`` already has them. An env without an entry
(``Pendulum-v1``) gets the library's defaults, as does ``defaults_from=None``.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sb3_crossq_loco import configs

__all__ = ["DEFAULTS_FROM", "env_id_of", "fill_from_config", "recommended_keywords", "takes_config_defaults",
           "with_config_callbacks"]

#: The config a :class:`~sb3_crossq_loco.crossq.CrossQ` takes its defaults from unless told otherwise.
DEFAULTS_FROM = "crossq"

#: Keywords whose values are dicts: the entry's keys fill those the call's dict does not have.
_MERGED_KEYWORDS = ("policy_kwargs", "replay_buffer_kwargs")


def env_id_of(env: Any) -> str | None:
    """The registered id of an env, of the first env of a VecEnv, or the id itself.

    :param env: an env id, a Gymnasium env (wrapped or not), an SB3 VecEnv, or None
    :return: the id, or None for an env made without the registry
    """
    if isinstance(env, str):
        return env
    if env is None:
        return None
    from stable_baselines3.common.vec_env import VecEnv

    if isinstance(env, VecEnv):
        try:
            spec = env.get_attr("spec", indices=[0])[0]
        except (AttributeError, IndexError):
            return None
    else:
        spec = getattr(env, "spec", None)
    return getattr(spec, "id", None)


def recommended_keywords(env_id: str | None, config: str | Path | None = DEFAULTS_FROM,
                         valid: list[str] | None = None) -> tuple[dict[str, Any], Any, str | None]:
    """The constructor keywords and the callbacks of an env's entry in a config.

    :param env_id: the env's id (a real-robot id takes its simulated env's entry); None: no entry
    :param config: a shipped config's name or a YAML file; None: no entry
    :param valid: the keywords the algorithm takes; an entry's other keys are refused
    :return: ``(keywords, callback, entry_id)``: the entry's algorithm keywords (policy_kwargs evaluated, counts as
        ints), its ``callback`` value as written (None without one) and the entry's key; ``({}, None, None)`` when
        the config has no entry for the env
    :raises FileNotFoundError: if ``config`` names no config file
    :raises ValueError: if the entry holds a keyword the algorithm does not take
    """
    if env_id is None or config is None:
        return {}, None, None
    entries = configs.read_config(config)
    try:
        entry_id = configs.config_entry_id(env_id, entries)
    except KeyError:
        return {}, None, None
    entry = entries[entry_id]
    keywords, _, _ = configs.split_entry(entry)
    keywords.pop("defaults_from", None)
    if valid is not None:
        configs.check_keywords(f"CrossQ keyword in {configs.config_path(config).name}'s {entry_id} entry", keywords,
                               valid)
    return keywords, entry.get("callback"), entry_id


def fill_from_config(given: dict[str, Any], recommended: dict[str, Any]) -> dict[str, Any]:
    """The call's keywords, with the recommended ones where the call gives none.

    :param given: the keywords the call gave
    :param recommended: the entry's keywords
    :return: the merged keywords; for ``policy_kwargs`` and ``replay_buffer_kwargs`` the call's keys over the
        entry's
    """
    merged = {**recommended, **given}
    for key in _MERGED_KEYWORDS:
        if isinstance(recommended.get(key), dict) and isinstance(given.get(key), dict):
            merged[key] = {**recommended[key], **given[key]}
    return merged


def takes_config_defaults(init: Callable[..., None]) -> Callable[..., None]:
    """Decorate an algorithm's ``__init__`` so that the keywords a call leaves out come from the env's config entry
    (:func:`recommended_keywords` with the call's ``defaults_from``). The instance keeps what was filled in, as
    ``config_defaults`` (the keyword names) and ``config_entry`` (the entry's key), and the entry's callbacks as
    ``config_callback``. A model built without its setup (as ``load`` builds one) takes no defaults: its saved
    figures follow.

    :param init: the ``__init__`` to wrap; it takes ``policy``, ``env`` and ``defaults_from``
    :return: the wrapped ``__init__``, with the same signature
    """
    signature = inspect.signature(init)
    valid = [name for name in signature.parameters if name not in ("self", "policy", "env")]

    @functools.wraps(init)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> None:
        bound = signature.bind(self, *args, **kwargs)
        given = {name: value for name, value in bound.arguments.items() if name != "self"}
        defaults_from = given.get("defaults_from", signature.parameters["defaults_from"].default)
        recommended: dict[str, Any] = {}
        callback, entry_id = None, None
        if given.get("_init_setup_model", True):
            recommended, callback, entry_id = recommended_keywords(env_id_of(given.get("env")), defaults_from,
                                                                   valid)
        filled = tuple(sorted(name for name in recommended if name not in given or name in _MERGED_KEYWORDS
                              and isinstance(given.get(name), dict)
                              and set(recommended[name]) - set(given[name])))
        self.config_defaults = filled
        self.config_entry = entry_id
        self.config_callback = callback
        if filled and given.get("verbose", 0) >= 1:
            changed = [f"{name}={recommended[name]!r}" for name in filled
                       if recommended[name] != signature.parameters[name].default]
            print(f"CrossQ: the keywords not given are {configs.config_path(defaults_from).name}'s for {entry_id}"
                  f"{': ' + ', '.join(changed) if changed else ''} (defaults_from=None: the library's defaults)")
        try:
            init(self, **fill_from_config(given, recommended))
        except (ValueError, TypeError) as error:
            if not filled:
                raise
            raise type(error)(f"{error} (the keywords {', '.join(filled)} came from "
                              f"{configs.config_path(defaults_from).name}'s {entry_id} entry: give them yourself, or "
                              f"defaults_from=None for the library's defaults)") from error

    return wrapper


def with_config_callbacks(callback: Any, spec: Any) -> Any:
    """The callbacks of a :meth:`learn` call with the config entry's before them: new instances of the entry's
    ``callback`` (rl_zoo3's form), except those of a class the call already has (a run that passes the entry's
    callbacks itself, as ``benchmarks/paper_sim.py`` does, gets each once).

    :param callback: what the call gave (None, a callback, a list of them, or a function)
    :param spec: the entry's ``callback`` value; None: the call's callbacks as they are
    :return: the callbacks to run
    """
    if spec is None:
        return callback
    from stable_baselines3.common.callbacks import CallbackList

    given = [] if callback is None else list(callback) if isinstance(callback, list) else [callback]
    present: set[type] = set()
    pending = list(given)
    while pending:
        item = pending.pop()
        present.add(type(item))
        if isinstance(item, CallbackList):
            pending.extend(item.callbacks)
    added = [built for built in configs.entry_callbacks({"callback": spec}) if type(built) not in present]
    return [*added, *given] if added else callback
