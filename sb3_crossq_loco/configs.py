"""The project's rl_zoo3 hyperparameter files (``zoo_configs/<algo>.yml``), read the way rl_zoo3 reads them.

One reader for every place that trains from them: the on-robot sessions, ``benchmarks/paper_sim.py``,
``studies/open_loop_gait.py`` and ``examples/compare_algorithms.py``. An entry splits into the algorithm's
constructor keywords, the env's keywords and the training length::

    from sb3_crossq_loco.configs import load_hyperparams

    kwargs, env_kwargs, n_timesteps = load_hyperparams("HoneyBadger-MaxX-JTP-v0")
    model = CrossQ("MlpPolicy", gym.make("HoneyBadger-MaxX-JTP-v0", **env_kwargs), **kwargs)
    model.learn(n_timesteps, callback=load_callbacks("HoneyBadger-MaxX-JTP-v0"))  # the entry's ``callback`` key
"""

from __future__ import annotations

import argparse
import ast
import copy
import difflib
import inspect
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:
    from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["ZOO_CONFIGS", "StoreKeywords", "algorithm_keywords", "check_keywords", "config_entry_id", "config_path",
           "entry_callbacks", "env_keywords", "is_config_name", "json_keywords", "load_callbacks", "load_entry",
           "load_hyperparams", "merge_env_kwargs", "parse_python_value", "read_config", "registered_env_kwargs",
           "replay_buffer_class",
           "split_entry"]

#: The project's rl_zoo3 hyperparameter files, shipped with the package (``zoo_configs/`` in the repo).
ZOO_CONFIGS = Path(__file__).resolve().parent / "zoo_configs"
if not ZOO_CONFIGS.is_dir():  # running from a checkout that was not installed
    ZOO_CONFIGS = Path(__file__).resolve().parents[1] / "zoo_configs"

#: rl_zoo3 keys that are not constructor arguments of the algorithm (rl_zoo3 handles them, or nothing does here).
NOT_ALGORITHM_KEYS = ("n_timesteps", "policy", "env_kwargs", "monitor_kwargs", "normalize", "n_envs", "frame_stack",
                      "env_wrapper", "callback", "vec_env_wrapper")

#: Keys whose values are counts: YAML's ``1e6`` is a float, the algorithms want an int.
_INTEGER_KEYS = ("buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps", "policy_delay")

#: What a value written as Python (rl_zoo3's ``policy_kwargs`` strings, ``-params`` and ``--env-kwargs`` values) may
#: call or name besides literals: ``dict(...)`` with keywords, and torch's modules by their dotted names (``nn.ReLU``;
#: torch is imported only when such a name is read).
_PYTHON_VALUE_NAMES = {"nn": "torch.nn", "th": "torch", "torch": "torch"}


def parse_python_value(text: str, what: str = "value") -> Any:
    """A value written as Python, read without running it: literals (numbers, strings, True/False/None, lists,
    tuples, dicts), negative numbers, ``dict(key=value, ...)``, and dotted names under ``nn`` / ``th`` / ``torch``
    (``nn.ReLU``). What rl_zoo3's configs and command lines write, without ``eval``'s reach.

    :param text: the text, e.g. ``"dict(net_arch=[64, 64], activation_fn=nn.ReLU)"`` or ``"0.005"``.
    :param what: what it is, for the message (``"-params batch_size"``).
    :return: the value.
    :raises ValueError: naming ``what``, for text that is not such a value (a bare word, a call, an operator).
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise ValueError(f"{what}: {text!r} is not a Python value ({error.msg})") from None
    try:
        return _evaluate(tree.body)
    except TypeError as error:  # a list as a dict key or set member
        raise ValueError(f"{what}: {text!r} is not a Python value ({error})") from None
    except ValueError as error:
        hint = (f" (a string needs quotes, e.g. '\"{text}\"')" if isinstance(tree.body, ast.Name) else "")
        raise ValueError(f"{what}: {text!r} is not a Python literal: {error}{hint}") from None


def _evaluate(node: ast.AST) -> Any:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _evaluate(node.operand)
        if isinstance(operand, bool) or not isinstance(operand, (int, float)):
            raise ValueError(f"a sign before {operand!r}")
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, (ast.List, ast.Tuple, ast.Set)):
        items = [_evaluate(element) for element in node.elts]
        return {ast.List: list, ast.Tuple: tuple, ast.Set: set}[type(node)](items)
    if isinstance(node, ast.Dict):
        if any(key is None for key in node.keys):
            raise ValueError("a ** inside a dict")
        return {_evaluate(key): _evaluate(value) for key, value in zip(node.keys, node.values)}  # type: ignore[arg-type]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
        if any(keyword.arg is None for keyword in node.keywords):
            raise ValueError("a ** inside dict(...)")
        return {keyword.arg: _evaluate(keyword.value) for keyword in node.keywords}
    if isinstance(node, ast.Attribute):
        parts = []
        inner: ast.AST = node
        while isinstance(inner, ast.Attribute):
            parts.append(inner.attr)
            inner = inner.value
        private = any(part.startswith("_") for part in parts)
        if isinstance(inner, ast.Name) and inner.id in _PYTHON_VALUE_NAMES and not private:
            import importlib

            value = importlib.import_module(_PYTHON_VALUE_NAMES[inner.id])
            for part in reversed(parts):
                if not hasattr(value, part):
                    raise ValueError(f"{inner.id} has no {'.'.join(reversed(parts))}")
                value = getattr(value, part)
            return value
    if isinstance(node, ast.Name):
        raise ValueError(f"the bare name {node.id!r}")
    raise ValueError(f"{type(node).__name__} is not allowed (only literals, dict(...) and nn.<name>)")


class StoreKeywords(argparse.Action):
    """An argparse action for ``KEY:VALUE`` tokens (rl_zoo3's ``-params`` and ``--env-kwargs`` syntax), each value
    read by :func:`parse_python_value` (rl_zoo3's own ``StoreDict`` evaluates it with ``eval``): a bad value is a
    usage error naming the option and the key.
    """

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        """Parse the tokens into a dict on ``namespace``.

        :param parser: the parser
        :param namespace: the namespace
        :param values: the tokens
        :param option_string: the option as written
        """
        parsed: dict[str, Any] = {}
        for token in values:
            key, sep, text = token.partition(":")
            if not sep or not key:
                parser.error(f"{option_string}: {token!r} is not KEY:VALUE")
            try:
                parsed[key] = parse_python_value(text, f"{option_string} {key}")
            except ValueError as error:
                parser.error(str(error))
        setattr(namespace, self.dest, parsed)


def json_keywords(text: str) -> dict[str, Any]:
    """Keywords given on a command line as a JSON object, over a config's (``--env-kwargs``, ``--algo-kwargs``).

    Meant as an argparse ``type=``: a bad value becomes argparse's usage error naming the option.

    :param text: the option's value, e.g. ``'{"action_filter": "none"}'``.
    :return: the keywords.
    :raises argparse.ArgumentTypeError: if ``text`` is not JSON, or is JSON but not an object.
    """
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"not JSON ({error}): {text}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object of keywords, {{\"name\": value, ...}}, got {text}")
    return value


def is_config_name(config: str | Path) -> bool:
    """Whether ``config`` names a shipped config (``"crossq"``, ``"crossq_mirror"``, ...) rather than a file: a string
    without a suffix or a folder that is not a file here.

    :param config: what the user gave as the config
    :return: True for a name (:func:`config_path` looks it up in ``ZOO_CONFIGS``)
    """
    path = Path(config)
    return isinstance(config, str) and path.suffix == "" and len(path.parts) == 1 and not path.is_file()


def config_path(config: str | Path = "crossq") -> Path:
    """The YAML file of an algorithm's config (``"crossq"``: ``zoo_configs/crossq.yml``) or the file given.

    :param config: an algorithm's name (a bare name such as ``"crossq"``: ``zoo_configs/<name>.yml``) or the
        path of a YAML file
    :return: the file's path
    :raises FileNotFoundError: if there is no such file (the message lists the project's configs)
    """
    path = Path(config)
    if is_config_name(config):
        path = ZOO_CONFIGS / f"{config}.yml"  # a bare name: an algorithm's
    if not path.is_file():
        shipped = sorted(p.stem for p in ZOO_CONFIGS.glob("*.yml"))
        raise FileNotFoundError(f"config file {path} does not exist (the project's configs: {shipped})")
    return path


def read_config(config: str | Path = "crossq") -> dict[str, Any]:
    """The parsed config file: env id to its entry.

    :param config: an algorithm's name or a YAML file (:func:`config_path`)
    :return: the entries (YAML anchors and merge keys resolved)
    :raises ValueError: if the file is not YAML (naming the file, the line and the column) or does not hold a
        mapping of env ids
    """
    path = config_path(config)
    try:
        with open(path, encoding="utf-8") as stream:
            parsed = yaml.safe_load(stream)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error)
        raise ValueError(f"config file {path}: YAML error{where}: {problem}") from None
    if not isinstance(parsed, dict):
        raise ValueError(f"config file {path} holds no env entries (a YAML mapping from env ids to hyperparameters)")
    return parsed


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


def split_entry(entry: dict[str, Any], default_timesteps: int = 20_000) -> tuple[dict[str, Any], dict[str, Any], int]:
    """One entry's algorithm keywords, env keywords and training length.

    :param entry: a config entry (not changed)
    :param default_timesteps: the length of an entry without ``n_timesteps``
    :return: ``(algorithm_kwargs, env_kwargs, n_timesteps)``, with ``policy_kwargs`` evaluated to a dict and the
        counts (``buffer_size``, ``batch_size``, ...) as ints
    """
    env_kwargs = dict(entry.get("env_kwargs") or {})
    n_timesteps = int(float(entry.get("n_timesteps", default_timesteps)))
    kwargs = {key: value for key, value in entry.items() if key not in NOT_ALGORITHM_KEYS}
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(kwargs.get(key), str):  # rl_zoo3 writes them as a Python expression
            kwargs[key] = parse_python_value(kwargs[key], key)
    if isinstance(kwargs.get("replay_buffer_class"), str):
        kwargs["replay_buffer_class"] = replay_buffer_class(kwargs["replay_buffer_class"])
    for key in _INTEGER_KEYS:
        if isinstance(kwargs.get(key), float):
            kwargs[key] = int(kwargs[key])
    return kwargs, env_kwargs, n_timesteps


#: Replay buffer classes a config may name without a module (as rl_zoo3 knows ``HerReplayBuffer``).
REPLAY_BUFFER_CLASSES = {
    "TensorReplayBuffer": "sb3_crossq_loco.crossq.buffers",
    "AugmentedReplayBuffer": "sb3_crossq_loco.crossq.buffers",
    "MirrorReplayBuffer": "sb3_crossq_loco.crossq.buffers",
    "CommandRelabelingReplayBuffer": "sb3_crossq_loco.crossq.buffers",
    "ReplayBuffer": "stable_baselines3.common.buffers",
    "HerReplayBuffer": "stable_baselines3.her.her_replay_buffer",
}


def replay_buffer_class(name: str) -> type:
    """The replay buffer class a config's ``replay_buffer_class`` names.

    :param name: one of :data:`REPLAY_BUFFER_CLASSES` (``MirrorReplayBuffer``), or a dotted path
        (``my_package.buffers.MyBuffer``)
    :return: the class
    :raises ValueError: naming the class, if it cannot be imported or is not an SB3 replay buffer
    """
    import importlib

    from stable_baselines3.common.buffers import ReplayBuffer

    module_name, _, class_name = name.rpartition(".")
    if not module_name:
        module_name = REPLAY_BUFFER_CLASSES.get(name, "")
    try:
        found = getattr(importlib.import_module(module_name), class_name) if module_name else None
    except (ImportError, AttributeError):
        found = None
    if not (isinstance(found, type) and issubclass(found, ReplayBuffer)):
        raise ValueError(f"replay_buffer_class {name!r} is no replay buffer class: use one of "
                         f"{sorted(REPLAY_BUFFER_CLASSES)} or a dotted path to a ReplayBuffer subclass")
    return found


def check_keywords(kind: str, given: dict[str, Any], valid: list[str] | tuple[str, ...]) -> None:
    """Refuse keywords a callee does not take, before anything is built.

    :param kind: what they are, for the message (``"CrossQ hyperparameter"``)
    :param given: the keywords
    :param valid: the names taken
    :raises ValueError: naming the unknown keywords, the closest valid name of each, and every valid name
    """
    unknown = sorted(set(given) - set(valid))
    if not unknown:
        return
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, valid, n=1)
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise ValueError(f"unknown {kind}(s) {', '.join(hints)}; valid: {', '.join(sorted(valid))}")


def algorithm_keywords(algorithm: type) -> list[str]:
    """:param algorithm: an SB3 algorithm class. :return: the keywords its constructor takes (``policy`` and
    ``env`` aside).
    """
    return [name for name, p in inspect.signature(algorithm.__init__).parameters.items()
            if name not in ("self", "policy", "env") and not name.startswith("_")
            and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def env_keywords(env_id: str) -> list[str]:
    """The keywords ``gym.make(env_id, ...)`` takes: the env class's own, and gym.make's.

    :param env_id: a registered env id
    :return: the names
    """
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id)
    creator = load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str) else spec.entry_point
    target = creator.__init__ if inspect.isclass(creator) else creator
    names = [name for name, p in inspect.signature(target).parameters.items()
             if name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    return [*names, "max_episode_steps", "disable_env_checker", "autoreset"]


def merge_env_kwargs(env_kwargs: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """Env keywords with ``overrides`` over them. A keyword whose value is a dict on both sides
    (``action_filter_kwargs``, ``curriculum_kwargs``, ``transport_kwargs``, ...) is merged key by key, so overriding
    a filter's ``beta`` keeps the config's ``start``; any other value replaces the config's.

    :param env_kwargs: the keywords to start from (e.g. a config entry's, not changed)
    :param overrides: keywords to set; None changes nothing
    :return: a new dict
    """
    merged = dict(env_kwargs)
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def load_entry(
    env_id: str, config_file: str | Path | None = None, overrides: dict[str, Any] | None = None,
    algo: str = "crossq",
) -> dict[str, Any]:
    """An env's config entry as rl_zoo3 would use it, with ``overrides`` over it.

    :param env_id: the env id (a real-robot id takes its simulated env's entry: :func:`config_entry_id`)
    :param config_file: the YAML file; None takes the project's ``zoo_configs/<algo>.yml``
    :param overrides: keys replacing the entry's (rl_zoo3 names, e.g. ``learning_starts``, ``batch_size``)
    :param algo: the algorithm whose project config is read when ``config_file`` is None
    :return: a new dict (the parsed file is not changed); its ``env_kwargs`` hold the registered env's defaults
        (:func:`registered_env_kwargs`) under the entry's, merged key by key (:func:`merge_env_kwargs`)
    """
    config = read_config(config_file if config_file is not None else algo)
    entry = {**config[config_entry_id(env_id, config)], **(overrides or {})}
    entry["env_kwargs"] = merge_env_kwargs(registered_env_kwargs(env_id), entry.get("env_kwargs") or {})
    return entry


def registered_env_kwargs(env_id: str) -> dict[str, Any]:
    """The keywords a registered env is made with by default (``honeybadger_gym.registered_kwargs``: the reward scale,
    MaxX-JTP's filter start, TrackXY-JTP's curriculum), its task and control aside.

    :param env_id: the env id
    :return: a new dict; empty for an id not registered
    """
    import gymnasium as gym

    import honeybadger_gym  # noqa: F401  (registers the HoneyBadger envs)

    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        return {}
    return copy.deepcopy({key: value for key, value in spec.kwargs.items() if key not in ("task", "control")})


def load_hyperparams(
    env_id: str, config_file: str | Path | None = None, overrides: dict[str, Any] | None = None,
    algo: str = "crossq",
) -> tuple[dict[str, Any], dict[str, Any], int]:
    """Algorithm keywords, env keywords and training length of an env from an rl_zoo3 config.

    :param env_id: the env id (a real-robot id takes its simulated env's entry: :func:`config_entry_id`)
    :param config_file: the YAML file; None takes the project's ``zoo_configs/<algo>.yml``
    :param overrides: keys replacing the entry's (rl_zoo3 names, e.g. ``learning_starts``, ``batch_size``)
    :param algo: the algorithm whose project config is read when ``config_file`` is None
    :return: ``(algorithm_kwargs, env_kwargs, n_timesteps)`` (:func:`split_entry`)
    """
    return split_entry(load_entry(env_id, config_file, overrides, algo))


def entry_callbacks(entry: dict[str, Any]) -> list[BaseCallback]:
    """New instances of the callbacks of an entry's ``callback`` key, built as rl_zoo3 builds them: a class path, or
    a one-key mapping from a class path to its keywords, or a list of these.

    :param entry: a config entry (not changed)
    :return: the callbacks (empty without the key)
    :raises ValueError: if a callback cannot be imported or built, naming it
    """
    from rl_zoo3.utils import get_callback_list  # rl_zoo3 is slow to import; only entries with callbacks need it
    from stable_baselines3.common.callbacks import BaseCallback

    callback = entry.get("callback")
    try:
        callbacks = get_callback_list({"callback": callback})
    except (ImportError, AttributeError, TypeError, ValueError, AssertionError) as error:
        raise ValueError(f"the config's callback entry {callback!r} cannot be built (a class is named by its module "
                         f"path, e.g. sb3_crossq_loco.callbacks.TargetEntropySchedule): {error}") from error
    others = [type(built).__name__ for built in callbacks if not isinstance(built, BaseCallback)]
    if others:
        raise ValueError(f"the config's callback entry {callback!r} names {', '.join(others)}, which is no SB3 "
                         f"BaseCallback")
    return callbacks


def load_callbacks(
    env_id: str, config_file: str | Path | None = None, overrides: dict[str, Any] | None = None,
    algo: str = "crossq",
) -> list[BaseCallback]:
    """The callbacks an env's config entry trains with (its ``callback`` key: :func:`entry_callbacks`), new instances.

    :param env_id: the env id (a real-robot id takes its simulated env's entry: :func:`config_entry_id`)
    :param config_file: the YAML file; None takes the project's ``zoo_configs/<algo>.yml``
    :param overrides: keys replacing the entry's
    :param algo: the algorithm whose project config is read when ``config_file`` is None
    :return: the callbacks (empty for an entry without them)
    """
    return entry_callbacks(load_entry(env_id, config_file, overrides, algo))
