r"""rl-baselines3-zoo with this package's algorithms, the HoneyBadger envs and the project's configs.

::

    python -m sb3_crossq_loco.zoo train --algo crossq --env HoneyBadger-TrackXY-CPG-v0
    python -m sb3_crossq_loco.zoo enjoy --algo crossq --env HoneyBadger-TrackXY-CPG-v0 [--video out.gif]
    python -m sb3_crossq_loco.zoo train --algo crossq --env HoneyBadger-TrackX-JTP-v0 -optimize \\
        --storage logs/study.log --study-name crossq-trackx     # run it on several machines at once

(also installed as the ``sb3-crossq-zoo`` command). Every rl_zoo3 option works; what this adds:

- ``crossq`` is :class:`sb3_crossq_loco.CrossQ` (rl_zoo3's own is sb3_contrib's); ``droq``, ``redq`` and
  ``aqe`` are added (the paper's baselines); each has an Optuna sampler, so that ``-optimize`` works;
- ``honeybadger_gym`` is imported (``--gym-packages``), ``-conf`` defaults to the project's
  ``zoo_configs/<algo>.yml`` and takes a shipped config's name (``-conf crossq_mirror``) as well as a file,
  ``-f`` defaults to ``logs`` for ``enjoy`` too, and ``train`` shows a progress bar;
- ``train --env-kwargs`` changes only the keys it gives and keeps the config entry's other env keywords (plain
  rl_zoo3 replaces them as a whole, dropping e.g. the reward scale), and the evaluation env (``--eval-freq``, and
  the one ``-optimize`` scores its trials on) has the training env's keywords without the curriculum unless
  ``--eval-env-kwargs`` is given (plain rl_zoo3 gives it none of the config's); ``-params env_kwargs:"dict(...)"``
  replaces the entry's keywords as in plain rl_zoo3, and the evaluation env gets those;
- after ``train`` (not ``-optimize``), the trained agent is evaluated (velocity reached, tracking error,
  falls) in the env it trained in, without the curriculum, into ``evaluation.json`` and its learning curve drawn
  to ``learning_curve.png``, both in the run's log folder;
- ``enjoy --video PATH`` renders an episode offscreen to an animated GIF instead of a window, in the env the
  agent trained in (``--env-kwargs`` over it).
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import optuna
import yaml

from sb3_crossq_loco.aqe import AQE
from sb3_crossq_loco.configs import ZOO_CONFIGS, config_path, is_config_name, load_entry, parse_python_value
from sb3_crossq_loco.crossq import CrossQ
from sb3_crossq_loco.droq import DroQ
from sb3_crossq_loco.redq import REDQ

#: This package's algorithms, as rl_zoo3 names them.
ALGORITHMS: dict[str, type] = {"crossq": CrossQ, "droq": DroQ, "redq": REDQ, "aqe": AQE}

_NET_ARCHS = {"small": [64, 64], "medium": [256, 256], "big": [400, 300], "large": [256, 256, 256]}


def sample_crossq_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Optuna sampler of CrossQ's hyperparameters for rl_zoo3's ``-optimize``.

    The ranges bracket the paper's on-robot figures (lr 5e-3, batch 128, 256 x 256, gamma 0.99):

    :param trial: the Optuna trial.
    :param n_actions: the action dimension (unused: no action noise is sampled).
    :param n_envs: the number of envs (unused: the update-to-data ratio stays 1 per env step).
    :param additional_args: rl_zoo3's extra arguments (unused).
    :return: the hyperparameters, ready for ``CrossQ(**kwargs)``.
    """
    sampled = {
        "learning_rate": trial.suggest_float("learning_rate", 3e-4, 1e-2, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256]),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.002, 0.05, log=True),
        "policy_delay": trial.suggest_categorical("policy_delay", [1, 2, 3]),
        "net_arch": trial.suggest_categorical("net_arch", ["small", "medium", "big", "large"]),
        "batch_norm_momentum": trial.suggest_float("batch_norm_momentum", 0.001, 0.1, log=True),
    }
    return convert_crossq_params(sampled)


def convert_crossq_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """Turn a trial's sampled values into CrossQ keywords (rl_zoo3's ``HYPERPARAMS_CONVERTER``).

    :param sampled: the values :func:`sample_crossq_params` drew (as stored in the study).
    :return: constructor keywords.
    """
    params = dict(sampled)
    params["gamma"] = 1.0 - params.pop("one_minus_gamma")
    arch = _NET_ARCHS[params.pop("net_arch")]
    params["policy_kwargs"] = {
        "net_arch": {"pi": arch, "qf": arch},
        "batch_norm_momentum": params.pop("batch_norm_momentum"),
    }
    return params


def _sample_ensemble_sac_params(trial: optuna.Trial) -> dict[str, Any]:
    """What the three SAC-style baselines share: learning rate, batch, discount, polyak rate, update-to-data
    ratio (``gradient_steps`` per env step: 2 to 20, the facts sheet's 5 and 20 among them) and network size.
    """
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [128, 256, 512]),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.002, 0.05, log=True),
        "tau": trial.suggest_float("tau", 0.001, 0.02, log=True),
        "gradient_steps": trial.suggest_categorical("gradient_steps", [2, 5, 10, 20]),
        "net_arch": trial.suggest_categorical("net_arch", ["small", "medium", "big"]),
    }


def sample_droq_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Optuna sampler of DroQ's hyperparameters (rl_zoo3's ``-optimize --algo droq``): the shared SAC figures
    (learning rate around the paper's 1e-3, batch, gamma, tau, UTD, network size) and the critics'
    dropout rate (around the paper's 0.01; layer normalisation stays on, it is what makes DroQ DroQ).

    :param trial: the Optuna trial.
    :param n_actions: the action dimension (unused).
    :param n_envs: the number of envs (unused).
    :param additional_args: rl_zoo3's extra arguments (unused).
    :return: the hyperparameters, ready for ``DroQ(**kwargs)``.
    """
    sampled = _sample_ensemble_sac_params(trial)
    sampled["dropout_rate"] = trial.suggest_float("dropout_rate", 1e-3, 0.1, log=True)
    return convert_droq_params(sampled)


def sample_redq_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Optuna sampler of REDQ's hyperparameters (``-optimize --algo redq``): the shared SAC figures,
    the ensemble size (the paper's 10, or 5) and the size of the random subset the target takes its minimum over
    (the paper's 2, or 3).

    :param trial: the Optuna trial.
    :param n_actions: the action dimension (unused).
    :param n_envs: the number of envs (unused).
    :param additional_args: rl_zoo3's extra arguments (unused).
    :return: the hyperparameters, ready for ``REDQ(**kwargs)``.
    """
    sampled = _sample_ensemble_sac_params(trial)
    sampled["n_critics"] = trial.suggest_categorical("n_critics", [5, 10])
    sampled["n_target_critics"] = trial.suggest_categorical("n_target_critics", [2, 3])
    return convert_redq_params(sampled)


def sample_aqe_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Optuna sampler of AQE's hyperparameters (``-optimize --algo aqe``): the shared SAC figures, the
    ensemble (5 or 10 networks of 1 or 2 heads; the paper's 10 x 2) and the share of the
    highest target values dropped (0 to 30 %; the paper's 4 of 20).

    :param trial: the Optuna trial.
    :param n_actions: the action dimension (unused).
    :param n_envs: the number of envs (unused).
    :param additional_args: rl_zoo3's extra arguments (unused).
    :return: the hyperparameters, ready for ``AQE(**kwargs)``.
    """
    sampled = _sample_ensemble_sac_params(trial)
    sampled["n_critics"] = trial.suggest_categorical("n_critics", [5, 10])
    sampled["n_heads"] = trial.suggest_categorical("n_heads", [1, 2])
    sampled["drop_fraction"] = trial.suggest_categorical("drop_fraction", [0.0, 0.1, 0.2, 0.3])
    return convert_aqe_params(sampled)


def _convert_ensemble_sac_params(sampled: dict[str, Any], policy_keys: tuple[str, ...]) -> dict[str, Any]:
    params = dict(sampled)
    params["gamma"] = 1.0 - params.pop("one_minus_gamma")
    params["train_freq"] = 1
    policy_kwargs = {"net_arch": _NET_ARCHS[params.pop("net_arch")]}
    for key in policy_keys:
        policy_kwargs[key] = params.pop(key)
    params["policy_kwargs"] = policy_kwargs
    return params


def convert_droq_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """Turn a trial's values from :func:`sample_droq_params` into DroQ keywords (``HYPERPARAMS_CONVERTER``).

    :param sampled: the values as stored in the study.
    :return: constructor keywords (2 critics with layer normalisation and the sampled dropout).
    """
    params = _convert_ensemble_sac_params(sampled, ("dropout_rate",))
    params["policy_kwargs"].update(n_critics=2, layer_norm=True)
    return params


def convert_redq_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """Turn a trial's values from :func:`sample_redq_params` into REDQ keywords (``HYPERPARAMS_CONVERTER``).

    :param sampled: the values as stored in the study.
    :return: constructor keywords.
    """
    return _convert_ensemble_sac_params(sampled, ("n_critics",))


def convert_aqe_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """Turn a trial's values from :func:`sample_aqe_params` into AQE keywords (``HYPERPARAMS_CONVERTER``):
    ``n_dropped`` is the dropped share of the ``n_critics * n_heads`` target values, rounded half up.

    :param sampled: the values as stored in the study.
    :return: constructor keywords.
    """
    params = dict(sampled)
    values = params["n_critics"] * params["n_heads"]
    params["n_dropped"] = int(params.pop("drop_fraction") * values + 0.5)  # rounded half up (0.5 of 5 -> 1)
    return _convert_ensemble_sac_params(params, ("n_critics", "n_heads"))


#: rl_zoo3 samplers and converters of this package's algorithms (``-optimize``).
SAMPLERS = {"crossq": sample_crossq_params, "droq": sample_droq_params, "redq": sample_redq_params,
            "aqe": sample_aqe_params}
CONVERTERS = {"crossq": convert_crossq_params, "droq": convert_droq_params, "redq": convert_redq_params,
              "aqe": convert_aqe_params}


def register() -> None:
    """Put this package's algorithms, samplers and replay buffers into rl_zoo3's tables (in place, idempotent)."""
    from rl_zoo3 import exp_manager, hyperparams_opt, utils

    from sb3_crossq_loco.crossq import buffers

    utils.ALGOS.update(ALGORITHMS)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    hyperparams_opt.HYPERPARAMS_CONVERTER.update(CONVERTERS)
    # rl_zoo3 evaluates a config's replay_buffer_class in its exp_manager's namespace (where HerReplayBuffer is):
    # this package's buffers are named there too, so `replay_buffer_class: MirrorReplayBuffer` works in either tool
    for name in buffers.__all__:
        setattr(exp_manager, name, getattr(buffers, name))


def _find(argv: list[str], flags: tuple[str, ...]) -> tuple[int, str | None] | None:
    """Where the first of ``flags`` is given: its index and, for ``--flag=value``, the flag (None: the value is the
    next argument); None if it is not given.
    """
    for i, arg in enumerate(argv):
        if arg in flags and i + 1 < len(argv):
            return i, None
        for flag in flags:
            if arg.startswith(flag + "="):
                return i, flag
    return None


def _value(argv: list[str], *flags: str, default: str | None = None) -> str | None:
    found = _find(argv, flags)
    if found is None:
        return default
    i, inline = found
    return argv[i + 1] if inline is None else argv[i].split("=", 1)[1]


def _option_values(argv: list[str], flag: str) -> tuple[int, int, list[str]] | None:
    """Where ``flag`` is given, the index after its last value, and its values (``--flag=value`` too), up to the next
    option; None if it is not given.
    """
    found = _find(argv, (flag,))
    if found is None:
        return None
    i, inline = found
    end = next((k for k in range(i + 1, len(argv)) if argv[k].startswith("-")), len(argv))
    return i, end, (argv[i + 1 : end] if inline is None else [argv[i].split("=", 1)[1], *argv[i + 1 : end]])


def _replaced(argv: list[str], flags: tuple[str, ...], value: str) -> list[str]:
    """``argv`` with the value of the first of ``flags`` given replaced by ``value``."""
    out, found = list(argv), _find(argv, flags)
    if found is not None:
        i, inline = found
        if inline is None:
            out[i + 1] = value
        else:
            out[i] = f"{inline}={value}"
    return out


#: rl_zoo3 train's env-keyword options and the shortest prefix argparse takes for each (it accepts unique prefixes).
_ENV_KWARGS_FLAGS: dict[str, str] = {"--env-kwargs": "--env-", "--eval-env-kwargs": "--eval-en"}
#: the same for its hyperparameter option, under both its names (``-p`` is ``-params`` to argparse).
_PARAMS_FLAGS: dict[str, str] = {"-params": "-p", "--hyperparams": "--hy"}


def _spelled_out(argv: list[str], flag: str, written: str | None = None) -> tuple[list[str], int]:
    """``argv`` with the abbreviations argparse would take for ``flag`` written out (as ``written``, default
    ``flag``), and how often it is given.
    """
    shortest = {**_ENV_KWARGS_FLAGS, **_PARAMS_FLAGS}[flag]
    out, uses = [], 0
    for arg in argv:
        name, eq, value = arg.partition("=")
        # argparse reads ``--abbrev=value`` but not ``-abbrev=value`` (a single dash needs the whole name there)
        if name.startswith(shortest) and flag.startswith(name) and (name == flag or not eq or flag.startswith("--")):
            arg, uses = (written or flag) + eq + value, uses + 1
        out.append(arg)
    return out, uses


def _given_once(argv: list[str], flag: str, what: str, aliases: tuple[str, ...] = ()) -> list[str]:
    """``argv`` with ``flag``, its abbreviations and its other names (``aliases``) all written as ``flag``.

    :param what: what the option holds, for the error (``"keywords"``).
    :raises SystemExit: if it is given more than once (rl_zoo3 would keep only the last).
    """
    uses = 0
    for name in (flag, *aliases):
        argv, n = _spelled_out(argv, name, flag)
        uses += n
    if uses > 1:
        raise SystemExit(f"give {flag} once, with all its {what} (rl_zoo3 would keep only the last)")
    return argv


def _check_keyword_values(argv: list[str]) -> None:
    """Refuse a ``KEY:VALUE`` of ``-params``, ``--env-kwargs`` or ``--eval-env-kwargs`` that is not a Python value
    (:func:`~sb3_crossq_loco.configs.parse_python_value`), before rl_zoo3 evaluates it (where ``batch_size:abc`` is a
    ``NameError`` traceback after the env was made).

    :raises SystemExit: naming the option, the key and what is wrong
    """
    for flag in ("-params", "--hyperparams", "--env-kwargs", "--eval-env-kwargs"):
        found = _option_values(argv, flag)
        for token in [] if found is None else found[2]:
            key, sep, text = token.partition(":")
            if not sep or not key:
                raise SystemExit(f"error: {flag}: {token!r} is not KEY:VALUE")
            try:
                parse_python_value(text, f"{flag} {key}")
            except ValueError as error:
                raise SystemExit(f"error: {error}") from None


def _store_dict(tokens: list[str], flag: str = "--env-kwargs") -> dict[str, Any]:
    """``key:value`` tokens read as rl_zoo3 reads them (its ``StoreDict`` evaluates each value as Python)."""
    from rl_zoo3.utils import StoreDict

    parser = argparse.ArgumentParser(prog="sb3_crossq_loco.zoo", allow_abbrev=False, add_help=False)
    parser.add_argument(flag, nargs="+", action=StoreDict, dest="values")
    return parser.parse_args([flag, *tokens]).values


def _params_env_kwargs(argv: list[str]) -> dict[str, Any] | None:
    """The env keywords ``-params env_kwargs:"dict(...)"`` gives (rl_zoo3 trains with them instead of the config
    entry's), None without them or for a value rl_zoo3 itself will refuse.
    """
    found = _option_values(argv, "-params")
    for token in [] if found is None else found[2]:
        if token.split(":", 1)[0] == "env_kwargs":
            try:
                value = _store_dict([token], "-params")["env_kwargs"]
            except Exception:  # noqa: BLE001  (any error of the user's expression: rl_zoo3 reports it)
                return None
            return value if isinstance(value, dict) else None
    return None


def _store_dict_token(key: str, value: Any) -> str:
    """``key:value`` as rl_zoo3's ``StoreDict`` reads it (it evaluates the value as Python).

    :raises ValueError: for a value whose ``repr`` does not evaluate back to it (e.g. a date).
    """
    if isinstance(value, float) and not math.isfinite(value):
        return f"{key}:float('{value}')"
    text = repr(value)
    try:
        round_trips = ast.literal_eval(text) == value
    except (ValueError, SyntaxError):
        round_trips = False
    if round_trips:
        return f"{key}:{text}"
    raise ValueError(f"the config's env keyword {key}={value!r} cannot be written as a Python literal on the command "
                     "line")


def _env_kwargs_over_config(argv: list[str]) -> list[str]:
    """``--env-kwargs`` over the config entry's env keywords, key by key, and the same for rl_zoo3's evaluation env.

    rl_zoo3 replaces an entry's ``env_kwargs`` with the command line's as a whole, so ``--env-kwargs
    observation_noise:"'robot'"`` would silently drop the config's reward scale and filter. The entry's keywords go in
    front of the user's (those the user gives are left out), so that only the keys given change. Unless
    ``--eval-env-kwargs`` is given, the evaluation env gets the same keywords without the curriculum
    (``curriculum:False``: commands from the task's whole range); rl_zoo3 alone gives it none of the config's. That
    env is the one of ``--eval-freq`` and also the one ``-optimize`` scores its trials on, so those scores are in the
    training's reward scale.
    ``-params env_kwargs:"dict(...)"`` (rl_zoo3's hyperparameter override) replaces the entry's keywords for training
    as in plain rl_zoo3; the evaluation env then gets those.

    :param argv: rl_zoo3 ``train`` arguments with ``-conf`` resolved to a file.
    :return: the arguments, unchanged for an env the config has no entry for, or a config that is not YAML.
    :raises SystemExit: for an option given twice (rl_zoo3 would keep only the last), env keywords given both with
        ``--env-kwargs`` and in ``-params``, or a config keyword that cannot be passed on the command line when
        ``--env-kwargs`` needs it there.
    """
    for flag in _ENV_KWARGS_FLAGS:
        argv = _given_once(argv, flag, "keywords")
    argv = _given_once(argv, "-params", "hyperparameters", aliases=("--hyperparams",))
    try:
        entry = load_entry(_value(argv, "--env") or "", _value(argv, "-conf", "--conf-file"))
    except (KeyError, FileNotFoundError, ValueError, yaml.YAMLError):  # rl_zoo3 reports these itself
        return argv
    found = _option_values(argv, "--env-kwargs")
    given: list[str] = [] if found is None else found[2]
    from_params = _params_env_kwargs(argv)
    if from_params is not None and found is not None:
        raise SystemExit("env keywords given twice, with --env-kwargs and as -params env_kwargs (rl_zoo3 would train "
                         "with --env-kwargs's alone): give them with --env-kwargs, which changes only the config "
                         "entry's keys it names")
    overridden = {token.split(":", 1)[0] for token in given}
    # rl_zoo3 trains with -params' env_kwargs instead of the entry's; otherwise with the entry's, ours over them
    trained = from_params if from_params is not None else {
        key: value for key, value in (entry.get("env_kwargs") or {}).items() if key not in overridden}
    try:
        ours = [_store_dict_token(key, value) for key, value in trained.items()]
    except ValueError as error:
        if found is not None:
            raise SystemExit(f"{error}; give that keyword with --env-kwargs too, or put yours in a copy of the "
                             "config (-conf FILE)") from None
        print(f"note: {error}, so the evaluation env gets rl_zoo3's default keywords", file=sys.stderr)
        return argv
    if found is not None:
        argv = [*argv[: found[0]], "--env-kwargs", *ours, *given, *argv[found[1] :]]
    if _find(argv, ("--eval-env-kwargs",)) is None:
        tokens = [t for t in [*ours, *given] if t.split(":", 1)[0] != "curriculum"]
        if len(tokens) < len(ours) + len(given):
            tokens.append("curriculum:False")
        if tokens:
            argv = [*argv, "--eval-env-kwargs", *tokens]
    return argv


def _defaults_from_config(argv: list[str]) -> list[str]:
    """``-params defaults_from:'<the -conf file>'`` added, unless given: CrossQ then fills what the entry leaves out
    from that same entry (nothing), not from ``crossq.yml``'s (:mod:`sb3_crossq_loco.crossq.recommended`).

    :param argv: rl_zoo3 ``train`` arguments with ``-conf`` resolved to a file and ``-params`` written once.
    :return: the arguments.
    """
    token = f"defaults_from:{_value(argv, '-conf', '--conf-file')!r}"
    found = _option_values(argv, "-params")
    if found is None:
        return [*argv, "-params", token]
    _, end, values = found
    if any(value.split(":", 1)[0] == "defaults_from" for value in values):
        return argv
    return [*argv[:end], token, *argv[end:]]


def with_defaults(script: str, argv: list[str]) -> list[str]:
    """rl_zoo3 arguments with this package's defaults added where the user gave none.

    :param script: ``"train"`` or ``"enjoy"``.
    :param argv: the user's arguments after the script name.
    :return: the arguments for rl_zoo3.
    """
    argv = list(argv)
    if _value(argv, "--gym-packages") is None:
        argv += ["--gym-packages", "honeybadger_gym"]
    algo = _value(argv, "--algo", default="crossq" if script == "train" else None)
    if script == "train":
        if _value(argv, "--algo") is None:
            argv += ["--algo", algo]
        given = _value(argv, "-conf", "--conf-file")
        if given is None:
            config = ZOO_CONFIGS / f"{algo}.yml"
            if not config.is_file():
                raise SystemExit(f"no zoo config for algorithm {algo!r} in {ZOO_CONFIGS}; pass -conf FILE")
            argv += ["-conf", str(config)]
        elif is_config_name(given):  # a shipped config's name (``-conf crossq_mirror``), or an error listing them
            try:
                resolved = config_path(given)
            except FileNotFoundError as error:
                raise SystemExit(str(error)) from None
            argv = _replaced(argv, ("-conf", "--conf-file"), str(resolved))
        argv = _env_kwargs_over_config(argv)
        if algo == "crossq":
            argv = _defaults_from_config(argv)
        if (
            "-optimize" not in argv
            and "--optimize-hyperparameters" not in argv
            and not ({"-P", "--progress"} & set(argv))
        ):
            argv.append("--progress")
    elif script == "enjoy" and _value(argv, "-f", "--folder") is None:
        argv += ["-f", "logs"]
    return argv


def _run_log_folder(argv: list[str]) -> Path:
    """The log folder rl_zoo3 just trained into: ``<log-folder>/<algo>/<env>_<newest id>``."""
    from rl_zoo3.utils import get_latest_run_id

    root = Path(_value(argv, "-f", "--log-folder", default="logs")) / _value(argv, "--algo")
    env_id = _value(argv, "--env")
    return root / f"{env_id}_{get_latest_run_id(str(root), env_id)}"


def trained_env_kwargs(run_folder: str | Path, env_id: str, config: str | Path | None = None) -> dict[str, Any]:
    """The env keywords a run trained with, as an evaluation or a replay takes them: without the curriculum (the
    evaluation sets the commands itself; a replay of TrackXY draws them from the task's whole range).

    rl_zoo3 saves them in the run's folder: ``<env>/args.yml`` holds the command line's (``train`` here writes the
    config's into them too) and ``<env>/config.yml`` the config entry's as trained; they are read in that order, as
    rl_zoo3's ``enjoy`` does.

    :param run_folder: the run's log folder (``logs/<algo>/<env>_<id>``).
    :param env_id: the env.
    :param config: the zoo config to read them from when the run saved none (None: ``crossq``'s); an env it has no
        entry for gets no keywords.
    :return: keywords of ``gym.make``.
    """
    from rl_zoo3.utils import get_saved_hyperparams

    from sb3_crossq_loco.evaluation import config_evaluation_env_kwargs, evaluation_env_kwargs

    saved_in = Path(run_folder) / str(_environment_name(env_id))
    args_file = saved_in / "args.yml"
    if args_file.is_file():
        given = yaml.load(args_file.read_text(), Loader=yaml.UnsafeLoader).get("env_kwargs")
        if given is not None:
            return evaluation_env_kwargs(given)
    saved = get_saved_hyperparams(str(saved_in))[0].get("env_kwargs")
    if saved is not None:
        return evaluation_env_kwargs(saved)
    try:
        return config_evaluation_env_kwargs(env_id, config if config is not None else "crossq")
    except (KeyError, FileNotFoundError, ValueError, yaml.YAMLError):
        return {}


def summarise_run(argv: list[str]) -> dict[str, Any]:
    """Evaluate the agent a ``train`` run saved and draw its learning curve, in its log folder.

    :param argv: the rl_zoo3 arguments of the run (with defaults).
    :return: the evaluation summary (also written to ``evaluation.json``).
    """
    from rl_zoo3.utils import ALGOS

    from sb3_crossq_loco.evaluation import evaluate_locomotion, plot_learning_curve, read_monitor

    folder = _run_log_folder(argv)
    env_id, algo = _value(argv, "--env"), _value(argv, "--algo")
    env_kwargs = trained_env_kwargs(folder, env_id, _value(argv, "-conf", "--conf-file"))
    model = ALGOS[algo].load(folder / f"{env_id}.zip", device="cpu")
    summary = evaluate_locomotion(model, env_id, episodes=3, seed=10_000, env_kwargs=env_kwargs)
    monitors = sorted(folder.glob("*.monitor.csv"))
    episodes = read_monitor(monitors[0]) if monitors else []
    summary["falls_during_training"] = sum(bool(e.get("fell", False)) for e in episodes)
    summary["training_episodes"] = len(episodes)
    (folder / "evaluation.json").write_text(json.dumps(summary, indent=2))
    plot_learning_curve(episodes, folder / "learning_curve.png", f"{algo} on {env_id}")
    return summary


def replay_env_kwargs(argv: list[str], run_folder: str | Path, env_id: str, algo: str) -> dict[str, Any]:
    """The env keywords ``enjoy --video`` replays in: the env the agent trained in (:func:`trained_env_kwargs`; its
    observation must be the same), with enjoy's own ``--env-kwargs`` over them key by key.

    ``--env-kwargs`` is read as rl_zoo3's enjoy reads it: abbreviated (``--env-kw``), or ``--env-kwargs=key:value``.

    :param argv: enjoy's arguments.
    :param run_folder: the run's log folder (``logs/<algo>/<env>_<id>``).
    :param env_id: the env.
    :param algo: the algorithm's name; its shipped zoo config, if there is one, stands in for a run that saved none.
    :return: keywords of ``gym.make``.
    :raises SystemExit: for ``--env-kwargs`` given twice (rl_zoo3 would keep only the last).
    """
    argv = _given_once(argv, "--env-kwargs", "keywords")
    found = _option_values(argv, "--env-kwargs")
    given = {} if found is None else _store_dict(found[2])
    own = ZOO_CONFIGS / f"{algo}.yml"
    return {**trained_env_kwargs(run_folder, env_id, own if own.is_file() else None), **given}


def record_video(argv: list[str]) -> Path:
    """``enjoy --video PATH``: one episode of a trained agent rendered offscreen to an animated GIF.

    :param argv: enjoy's arguments (``--env``, ``--algo``, ``-f``, ``--exp-id``, ``-n``, ``--seed``,
        ``--video``, ``--env-kwargs``: keywords over the run's own, :func:`trained_env_kwargs`).
    :return: the GIF's path.
    """
    import gymnasium as gym
    import numpy as np
    from PIL import Image
    from rl_zoo3.utils import ALGOS, get_model_path

    import honeybadger_gym  # noqa: F401

    env_id, algo = _value(argv, "--env"), _value(argv, "--algo")
    if env_id is None or algo is None:
        raise SystemExit("enjoy --video needs --env and --algo")
    out = Path(_value(argv, "--video"))
    _, model_path, run_folder = get_model_path(
        int(_value(argv, "--exp-id", default="0")), _value(argv, "-f", "--folder"), algo, _environment_name(env_id)
    )
    model = ALGOS[algo].load(model_path, device="cpu")
    env_kwargs = replay_env_kwargs(argv, run_folder, env_id, algo)
    env = gym.make(env_id, render_mode="rgb_array", width=320, height=240, **env_kwargs)
    obs, _ = env.reset(seed=int(_value(argv, "--seed", default="0")))
    frames = []
    try:
        for step in range(int(_value(argv, "-n", "--n-timesteps", default="400"))):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            if step % 2 == 0:  # 20 frames per second
                frames.append(Image.fromarray(np.asarray(env.render())))
            if terminated or truncated:
                break
    except Exception as error:
        raise SystemExit(
            f"rendering failed ({error}); offscreen rendering needs MUJOCO_GL=egl and an EGL "
            "library (Debian: libegl1 libgl1 libegl-mesa0)"
        ) from error
    finally:
        env.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=50, loop=0)
    print(f"wrote {len(frames)} frames to {out}")
    return out


def _environment_name(env_id: str) -> Any:
    """rl_zoo3's :class:`EnvironmentName` of an env id."""
    from rl_zoo3.utils import EnvironmentName

    return EnvironmentName(env_id)


def prepare_storage(storage: str, attempts: int = 6) -> None:
    """Create an Optuna database storage's tables before rl_zoo3 opens it, trying again while another worker does.

    Workers started at once on an empty database race to create Optuna's schema, and the losers fail (PostgreSQL:
    "duplicate key value violates unique constraint", on Optuna's ``studydirection`` type). A journal file (no
    ``://``) needs nothing.

    :param storage: ``--storage``'s value.
    :param attempts: how many times to try, a random 0.2 to 1.2 s apart.
    :raises sqlalchemy.exc.SQLAlchemyError: the last attempt's error (a wrong URL, no driver, no server).
    """
    if "://" not in storage:
        return
    import random

    import optuna
    import sqlalchemy.exc

    for attempt in range(attempts):
        try:
            optuna.storages.RDBStorage(storage)
            return
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError):
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 + random.random())


def main(argv: list[str] | None = None) -> None:
    """Run an rl_zoo3 script (``train``, ``enjoy``, ``plot_train``, ...) with this package registered.

    :param argv: the arguments, script name first (default: ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return
    script, rest = argv[0], argv[1:]
    register()
    import honeybadger_gym  # noqa: F401  (registers the envs for every script)

    if script == "enjoy" and _value(rest, "--video") is not None:
        rest = with_defaults("enjoy", rest)
        record_video(rest)
        return
    if script == "train":
        from rl_zoo3.train import train as run
    elif script == "enjoy":
        from rl_zoo3.enjoy import enjoy as run
    else:  # the plot scripts need rl_zoo3's plotting extras (seaborn)
        from rl_zoo3 import cli

        sys.argv = [sys.argv[0], script, *rest]
        cli.main()
        return
    _check_keyword_values(rest)
    storage = _value(rest, "--storage")
    if script == "train" and storage is not None:
        prepare_storage(storage)
    rest = with_defaults(script, rest)
    sys.argv = [f"sb3_crossq_loco.zoo {script}", *rest]
    run()
    if script == "train" and "-optimize" not in rest and "--optimize-hyperparameters" not in rest:
        summary = summarise_run(rest)
        print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
