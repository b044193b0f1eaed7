"""The fastest open-loop trot an env's action space allows, found by a cross-entropy search.

It tells a speed the policy misses from one the env cannot reach: if a periodic, open-loop trot walks
faster than the trained policies and earns more reward, the gap is learning (budget, exploration), not
the model, the gains, the filter or the action's scale.

Gait families (actions in [-1, 1]; amplitudes above 1 clip, so the search can reach square waves):

- JTP: a trot of sines in the joints of each leg, the two diagonal pairs half a cycle apart and the left
  legs mirrored (the joints' sign conventions): j1 = b1 + a1 sin(theta), j2 = b2 + a2 sin(theta + phi),
  theta = 2 pi f t (+ pi for pair B), and the hip's abduction j0 = a0 sin(theta + p0) signed so that it
  moves every foot the same way sideways. Parameters (f, a1, a2, phi, b1, b2, a0, p0); the search starts
  a0 at 0 and spreads it by the command's sideways share. ``--split-abduction`` (family ``jtp_split``) adds
  k0, the rear hips' abduction as a multiple of the front hips' (1: alike), since the feet stand unevenly
  about the trunk's centre (front x = +0.159 m, rear -0.227 m). (On TrackXY-JTP's sideways trot k0 from 0.5 to 2
  left the yaw rocking as it was: results/notebook.md, "Found on 2026-12-24, last".)
- CPG: foot offsets on the env's own trot clock, each axis a sine of the leg's phase:
  x = a_x sin(2 pi psi + p_x), and so for y and z. Parameters (a_x, p_x, a_y, p_y, a_z, p_z). With the env's
  ``cpg_offset_space="joint"`` the same sines drive the joints that move the feet that way, signed so that every
  leg does alike (the left legs mirrored): x drives j1 (the swing along), y j0 (the abduction), z j2 (the knee).

The score of a gait is the mean velocity along the command minus the speed across it, over the episode
after its first 2 s; a gait that falls scores -1 plus the fraction of the episode it stood. With
``--score reward`` it is instead the env's reward per step over the planned episode (a fall forfeits the
steps it did not walk), so the search looks for the gait the paper's reward pays most, yaw and energy terms
included. From the family's usual start such a search can end standing even where a moving gait pays more
(TrackXY-JTP sideways at c_yaw 0.1); ``--start NAME=VALUE`` draws its first round around a known gait instead. The zero
action (JTP: the nominal pose; CPG: the bare trot) is measured in the same run as the baseline. The best
gait is then evaluated over 10 s from three seeds, with its per-step reward terms and its episode return at
the reward scale of ``zoo_configs/crossq.yml``.

    python -m studies.open_loop_gait --env HoneyBadger-MaxX-JTP-v0
    python -m studies.open_loop_gait --env HoneyBadger-TrackXY-CPG-v0 --command 0 0.5
    python -m studies.open_loop_gait --env HoneyBadger-MaxX-JTP-v0 --fix f=5.0   # the best trot at 5 Hz
    python -m studies.open_loop_gait --env HoneyBadger-TrackXY-JTP-v0 --command 0 0.5 --score reward
    python -m studies.open_loop_gait --env HoneyBadger-TrackXY-JTP-v0 --command 0 0.5 --score reward \
        --start f=4.0 --start a2=0.76 --start a0=1.76   # the reward's best gait near a given one

``--fix NAME=VALUE`` holds a parameter instead of searching it: with the frequency held, the search finds the
fastest trot at that frequency, e.g. at one of the periods the 40 Hz control allows (5 Hz: 8 steps, 4.44 Hz: 9).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import honeybadger_gym  # noqa: F401  (registers the envs)
from honeybadger_gym import constants as C
from honeybadger_gym.gaits import FAMILIES, cpg_action, jtp_action
from sb3_crossq_loco.configs import json_keywords, load_hyperparams

#: What :func:`search` maximises, each with the :func:`rollout` figure it reads and that figure's unit: ``"speed"``
#: (along the command minus across, after the first 2 s) or ``"reward"`` (the env's reward per planned step).
SCORES: dict[str, tuple[str, str]] = {"speed": ("score", "m/s"), "reward": ("reward", "per step")}

def rollout(env: gym.Env, family: str, params: Sequence[float] | None, command: Sequence[float],
            seconds: float, seed: int) -> dict[str, Any]:
    """Run one open-loop episode.

    :param env: the unwrapped sim env.
    :param family: a key of :data:`FAMILIES`: ``"jtp"``, ``"jtp_split"`` or ``"cpg"``.
    :param params: the gait's parameters; None: the zero action.
    :param command: the commanded (v_x, v_y) the score measures along (TrackXY also gets it as its command).
    :param seconds: episode length (s).
    :param seed: the reset's seed.
    :return: ``score``, ``fell``, ``steps``, ``along`` and ``across`` (m/s, after the first 2 s), ``whole`` (the
        mean along over the whole episode from standing, as ``paper_sim.py``'s eval mean v_x for a forward command),
        ``return`` (the env's reward summed), ``reward`` (that sum over the planned steps, so a fall forfeits the
        rest) and ``terms`` (each reward term's mean per step).
    """
    options = {"command": tuple(command)} if env.task_name == "track_xy" else None
    env.reset(seed=seed, options=options)
    direction = np.asarray(command, dtype=float) / max(float(np.hypot(*command)), 1e-9)
    steps, along, across, total, terms = int(round(seconds / env.control_dt)), [], [], 0.0, {}
    fell, done = False, 0
    for k in range(steps):
        if params is None:
            action = np.zeros(C.NUM_JOINTS)
        elif family.startswith("jtp"):
            action = jtp_action(params, k * env.control_dt)
        else:
            controller = env.core.controller
            action = cpg_action(params, controller.cpg.leg_phases, controller.offset_space)
        _, reward, terminated, truncated, info = env.step(action)
        done, total = k + 1, total + float(reward)
        for name, value in info["reward_terms"].items():
            terms[name] = terms.get(name, 0.0) + value
        v = np.asarray(info["velocity"][:2])
        along.append(float(v @ direction))
        across.append(abs(float(direction[0] * v[1] - direction[1] * v[0])))
        if terminated or truncated:
            fell = bool(info.get("fell"))
            break
    warm = int(round(2.0 / env.control_dt))
    mean_along = float(np.mean(along[warm:])) if len(along) > warm else 0.0
    mean_across = float(np.mean(across[warm:])) if len(across) > warm else 0.0
    score = -1.0 + done / steps if fell else mean_along - mean_across
    return {"score": score, "fell": fell, "steps": done, "along": mean_along, "across": mean_across,
            "whole": float(np.mean(along)) if along else 0.0,
            "return": total, "reward": total / steps, "terms": {name: value / done for name, value in terms.items()}}


def starting_distribution(family: str, command: Sequence[float], fixed: Mapping[str, float] | None = None,
                          start: Mapping[str, float] | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The search's bounds and its first round's mean and spread.

    :param family: a key of :data:`FAMILIES`: ``"jtp"``, ``"jtp_split"`` or ``"cpg"``.
    :param command: the commanded (v_x, v_y); JTP's abduction is searched in proportion to its sideways share.
    :param fixed: parameters held at a value, by name: their bounds close on it and their spread is 0.
    :param start: parameters whose first round is drawn around a value instead of the family's starting mean, by
        name (e.g. a gait found by a speed search, to search the reward near it); they are still searched.
    :return: (low, high, mean, spread), one entry per parameter of ``FAMILIES[family]["names"]``.
    :raises ValueError: a fixed or started name the family does not have, or a value outside its bounds.
    """
    spec = FAMILIES[family]
    low, high = np.array(spec["low"], dtype=float), np.array(spec["high"], dtype=float)
    mean, spread = np.array(spec["mean"], dtype=float), np.array(spec["spread"], dtype=float)
    if family.startswith("jtp"):  # the abduction's amplitude: spread by the command's sideways share
        spread[spec["names"].index("a0")] = 0.8 * abs(float(command[1])) / max(float(np.hypot(*command)), 1e-9)
    for verb, values in (("start", start), ("fix", fixed)):
        for name, value in (values or {}).items():
            if name not in spec["names"]:
                raise ValueError(f"cannot {verb} {name!r}: the {family} family's parameters are "
                                 f"{', '.join(spec['names'])}")
            i = spec["names"].index(name)
            if not low[i] <= value <= high[i]:
                raise ValueError(f"cannot {verb} {name} at {value:g}: outside its bounds [{low[i]:g}, {high[i]:g}]")
            mean[i] = float(value)
            if verb == "fix":
                low[i] = high[i] = float(value)
                spread[i] = 0.0
    return low, high, mean, spread


def search(env: gym.Env, family: str, command: Sequence[float], iterations: int, population: int, elite: int,
           seconds: float, seed: int, verbose: bool = True,
           fixed: Mapping[str, float] | None = None, score: str = "speed",
           start: Mapping[str, float] | None = None) -> tuple[list[float], float, list[float]]:
    """Cross-entropy search for the family's best gait.

    :param env: the unwrapped sim env.
    :param family: a key of :data:`FAMILIES`: ``"jtp"``, ``"jtp_split"`` or ``"cpg"``.
    :param command: the commanded (v_x, v_y).
    :param iterations: rounds of the search.
    :param population: gaits tried per round.
    :param elite: the best gaits each round's new mean and spread are taken from.
    :param seconds: episode length per trial (s).
    :param seed: seeds the sampling (and the trials' resets).
    :param verbose: print each round's best.
    :param fixed: parameters held at a value instead of searched, by name (e.g. ``{"f": 5.0}``: the best trot at
        5 Hz); each value must lie in the family's bounds.
    :param score: one of :data:`SCORES`: ``"speed"`` (the rollout's ``score``) or ``"reward"`` (its ``reward``).
    :param start: parameters the first round is drawn around, by name (:func:`starting_distribution`); the first
        round then also tries that starting gait itself.
    :return: the best gait's parameters, its score and the best score after each round (for :func:`still_rising`).
    """
    if not 0 < elite <= population:
        raise ValueError(f"need 0 < elite <= population, got elite {elite}, population {population}")
    if score not in SCORES:
        raise ValueError(f"unknown score {score!r}; choose one of {list(SCORES)}")
    key, unit = SCORES[score]
    spec = FAMILIES[family]
    low, high, mean, spread = starting_distribution(family, command, fixed, start)
    rng = np.random.default_rng(seed)
    best_params, best_score, history = [float(x) for x in mean], -math.inf, []
    for round_ in range(iterations):
        candidates = np.clip(mean + spread * rng.standard_normal((population, len(mean))), low, high)
        if start and round_ == 0:
            candidates[0] = mean  # the started gait itself is tried, so the search ends no worse than it
        scores = np.array([rollout(env, family, c, command, seconds, seed)[key] for c in candidates])
        top = int(np.argmax(scores))
        if scores[top] > best_score:
            best_params, best_score = [float(x) for x in candidates[top]], float(scores[top])
        history.append(best_score)
        chosen = candidates[np.argsort(scores)[-elite:]]
        # a fixed parameter has low == high, so its spread stays 0
        mean, spread = chosen.mean(axis=0), chosen.std(axis=0) + 0.02 * (high - low) / (2 * math.pi)
        if verbose:
            shown = ", ".join(f"{n} {x:.2f}" for n, x in zip(spec["names"], best_params))
            print(f"round {round_ + 1}/{iterations}: best score {best_score:.3f} {unit} ({shown})", flush=True)
    return best_params, best_score, history


def still_rising(history: Sequence[float], tail: float = 0.25, tolerance: float = 0.01) -> float | None:
    """Whether a search ended while its best score was still climbing.

    :param history: the best score after each round (:func:`search`).
    :param tail: the share of the rounds, at the end, looked at.
    :param tolerance: the gain (m/s) over those rounds below which the search counts as settled.
    :return: the gain over the last ``tail`` of the rounds if it exceeds ``tolerance``, else None (also for fewer
        than 4 rounds, too few to tell).
    """
    if len(history) < 4 or not np.isfinite(history[0]):
        return None
    # the best so far never falls, so with the first round's finite every later one is
    gain = float(history[-1] - history[-1 - max(1, int(round(tail * len(history))))])
    return gain if gain > tolerance else None


def fixed_parameter(text: str) -> tuple[str, float]:
    """Parse ``--fix NAME=VALUE`` (argparse type).

    :param text: the option's argument.
    :return: (name, value).
    """
    name, sep, value = text.partition("=")
    try:
        if not sep or not name.strip():
            raise ValueError
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with a number, e.g. f=5.0, got {text!r}") from None
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"{name.strip()}'s value must be finite, got {value!r}")
    return name.strip(), number


def main() -> None:
    """Search, then report the best gait against the zero action."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HoneyBadger-MaxX-JTP-v0")
    parser.add_argument("--command", type=float, nargs=2, default=None,
                        help="(v_x, v_y) to walk along (m/s); default forward, (0.5, 0)")
    parser.add_argument("--iterations", type=int, default=40, help="rounds of the search (40: about 3.5 min)")
    parser.add_argument("--population", type=int, default=60, help="gaits tried per round")
    parser.add_argument("--elite", type=int, default=12, help="the best gaits each round's next one is drawn around")
    parser.add_argument("--seconds", type=float, default=6.0, help="episode length of each trial (s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start", type=fixed_parameter, action="append", default=[], metavar="NAME=VALUE",
                        help="draw the first round of a gait parameter around a value (still searched), e.g. to "
                             "search the reward near a gait a speed search found; repeatable")
    parser.add_argument("--score", choices=SCORES, default="speed",
                        help="what the search maximises: the speed along the command (default) or the env's "
                             "reward per step")
    parser.add_argument("--split-abduction", action="store_true",
                        help="JTP: search the rear hips' abduction as a multiple k0 of the front hips' (jtp_split)")
    parser.add_argument("--env-kwargs", type=json_keywords, default={}, help="env keywords, as JSON")
    parser.add_argument("--fix", type=fixed_parameter, action="append", default=[], metavar="NAME=VALUE",
                        help="hold a gait parameter at a value instead of searching it, e.g. f=5.0 (the trot's "
                             "frequency, Hz); repeatable")
    args = parser.parse_args()

    env = gym.make(args.env, reset_noise_scale=0.0, **args.env_kwargs).unwrapped
    family = env.control
    if args.split_abduction:
        if family != "jtp":
            parser.error(f"--split-abduction needs a JTP env; {args.env} is {family.upper()}")
        family = "jtp_split"
    command = args.command or (C.TARGET_VELOCITY, 0.0)
    fixed, start = dict(args.fix), dict(args.start)
    for flag, given in (("fix", {"fixed": fixed}), ("start", {"start": start})):
        try:  # a name or value the family refuses is a usage error, before any trial runs
            starting_distribution(family, command, **given)
        except ValueError as error:
            parser.error(f"--{flag}: {error}")
    scale = float(load_hyperparams(args.env)[1].get("reward_scale", 1.0))
    held = "".join(f"; {name} held at {value:g}" for name, value in fixed.items())
    held += "".join(f"; {name} started at {value:g}" for name, value in start.items())
    print(f"{args.env}: open-loop {env.control.upper()} trot along {tuple(command)}; "
          f"{args.iterations} x {args.population} trials of {args.seconds:g} s{held}; scored by {args.score}")
    params, _, history = search(env, family, command, args.iterations, args.population, args.elite, args.seconds,
                                args.seed, fixed=fixed, score=args.score, start=start)
    gain = still_rising(history)
    if gain is not None:
        print(f"note: the search was still improving when it stopped (+{gain:.3f} {SCORES[args.score][1]} over its "
              f"last quarter of rounds): a faster gait may be in reach with more --iterations")
    names = FAMILIES[family]["names"]
    print("best gait: " + json.dumps({n: round(x, 3) for n, x in zip(names, params)}))
    for label, gait in (("zero action (baseline)", None), ("best open-loop gait", params)):
        runs = [rollout(env, family, gait, command, C.EPISODE_SECONDS_SIM, s) for s in range(3)]
        speeds = ", ".join(f"{r['along']:.2f}" for r in runs)
        whole = ", ".join(f"{r['whole']:.2f}" for r in runs)
        falls = sum(r["fell"] for r in runs)
        terms = {n: round(float(np.mean([r["terms"].get(n, 0.0) for r in runs])), 3) for n in runs[0]["terms"]}
        returns = ", ".join(f"{scale * r['return']:.0f}" for r in runs)
        per_step = ", ".join(f"{r['reward']:.3f}" for r in runs)
        print(f"{label}: speed along the command in 10 s episodes from 3 seeds, after the first 2 s {speeds} m/s "
              f"(across: {np.mean([r['across'] for r in runs]):.2f}), over the whole episode from standing {whole} "
              f"m/s; falls {falls} of 3; "
              f"reward terms per step {terms}; reward per step as the env pays it {per_step}; "
              f"episode return at the config's reward scale x{scale:g}: {returns}")


if __name__ == "__main__":
    main()
