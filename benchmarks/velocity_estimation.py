"""The trunk-velocity estimate across the speed range: bias and RMS of v_x and v_y, with the robot's sensor noise.

The robot's reward and observation read the estimate (:class:`honeybadger_gym.estimation.VelocityEstimator`), so a
bias there is a bias of the task: TrackX tracks the wrong speed, MaxX is paid for a speed it does not run. This
measures the estimate, in the sim envs with ``velocity_source="shadow"`` (the estimator runs beside the true
velocity, on readings with the robot's noise; the gait is not changed by it), on:

- open-loop gaits (the families of :mod:`honeybadger_gym.gaits`): JTP trots at about 0, 0.25, 0.5, 0.75, 1.0 and
  1.5 m/s and standing; CPG trots from 0 to 0.9 m/s (the CPG's top speed); a sideways and a diagonal gait of each;
- trained policies (``--models DIR``: ``<env id>_s<seed>.zip`` files, e.g. from ``paper_sim.py --models DIR``), each
  in its env: TrackX and MaxX one episode each, TrackXY in the 8 compass directions at 0.5 m/s.

Each row runs ``--seconds`` from standing and scores the steps after the first second, at the policy's 40 Hz, once
for each estimator: the default, and the model behind the previous default (``"former"``: the feet lowest along
gravity as the standing ones, no rolling correction, no gate, process noise 2 m/s^2). Both see the same trajectory.
The goal: |bias| <= 0.05 m/s and RMS <= 0.10 m/s up to 1.0 m/s, |bias| <= 0.10 m/s at 1.5 m/s.

    python benchmarks/velocity_estimation.py [--models results/models] [--seeds 0 1] [--seconds 10]
        [--out results/velocity_estimation.json] [--plot results/velocity_estimation.png]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import honeybadger_gym  # noqa: F401
from honeybadger_gym import constants as C
from honeybadger_gym import gaits
from sb3_crossq_loco.evaluation import compass

#: The estimators compared: keywords of VelocityEstimator.
ESTIMATORS = {"default": {}, "former": {"contact": "height", "rolling": False, "gate": None, "acceleration_noise": 2.0}}

#: The JTP 5 Hz trot (1.7 m/s), from which the forward JTP gaits are scaled, and the sideways and diagonal gaits,
#: from the reward- and speed-scored searches of ``studies/open_loop_gait.py`` (its parameter names).
_JTP_FAST = {"f": 5.0, "a1": 1.427, "a2": 2.5, "phi": 0.433, "b1": 0.048, "b2": -0.022, "a0": 0.024, "p0": 0.1}
_JTP_SIDE = {"f": 4.011, "a1": 0.0, "a2": 0.76, "phi": -1.455, "b1": 0.311, "b2": -0.086, "a0": 1.758, "p0": -1.858}
_JTP_DIAG = {"f": 4.693, "a1": 0.474, "a2": 1.065, "phi": 1.439, "b1": -0.129, "b2": -0.068, "a0": 1.338, "p0": 0.867}
_CPG_SIDE = {"a_x": 0.158, "p_x": -0.336, "a_y": 1.668, "p_y": -0.614, "a_z": 1.363, "p_z": math.pi}


def _jtp_forward(scale: float) -> dict[str, float]:
    """A 4 Hz trot: the 5 Hz one's stride scaled by ``scale`` (0: a trot in place)."""
    return {**_JTP_FAST, "f": 4.0, "a1": _JTP_FAST["a1"] * scale, "b1": _JTP_FAST["b1"] * scale,
            "a2": 0.4 + 1.5 * scale}


def _cpg_forward(a_x: float) -> dict[str, float]:
    """A CPG trot whose feet sweep +-a_x (of the offset box) along x."""
    return {"a_x": a_x, "p_x": 0.0, "a_y": 0.0, "p_y": 0.0, "a_z": 1.0, "p_z": math.pi}


#: name: (env id, gait family, parameters (None: the zero action), TrackXY command, the speed it is meant to walk)
GAITS: dict[str, tuple[str, str, dict[str, float] | None, tuple[float, float], float]] = {
    "JTP standing": ("HoneyBadger-MaxX-JTP-v0", "jtp", None, (0.5, 0.0), 0.0),
    "JTP trot in place": ("HoneyBadger-MaxX-JTP-v0", "jtp", _jtp_forward(0.0), (0.5, 0.0), 0.0),
    "JTP 0.25 m/s": ("HoneyBadger-MaxX-JTP-v0", "jtp", _jtp_forward(0.185), (0.5, 0.0), 0.25),
    "JTP 0.5 m/s": ("HoneyBadger-MaxX-JTP-v0", "jtp", _jtp_forward(0.32), (0.5, 0.0), 0.5),
    "JTP 0.75 m/s": ("HoneyBadger-MaxX-JTP-v0", "jtp", _jtp_forward(0.42), (0.5, 0.0), 0.75),
    "JTP 1.0 m/s": ("HoneyBadger-MaxX-JTP-v0", "jtp", _jtp_forward(0.53), (0.5, 0.0), 1.0),
    "JTP 1.5 m/s": ("HoneyBadger-MaxX-JTP-v0", "jtp", {**_JTP_FAST, "a1": 1.056, "b1": 0.036}, (0.5, 0.0), 1.5),
    "JTP sideways": ("HoneyBadger-TrackXY-JTP-v0", "jtp", _JTP_SIDE, (0.0, 0.5), 0.42),
    "JTP diagonal": ("HoneyBadger-TrackXY-JTP-v0", "jtp", _JTP_DIAG, (0.35, 0.35), 0.7),
    "CPG trot in place": ("HoneyBadger-MaxX-CPG-v0", "cpg", _cpg_forward(0.12), (0.5, 0.0), 0.0),
    "CPG 0.25 m/s": ("HoneyBadger-MaxX-CPG-v0", "cpg", _cpg_forward(0.44), (0.5, 0.0), 0.25),
    "CPG 0.5 m/s": ("HoneyBadger-MaxX-CPG-v0", "cpg", _cpg_forward(0.73), (0.5, 0.0), 0.5),
    "CPG 0.75 m/s": ("HoneyBadger-MaxX-CPG-v0", "cpg", _cpg_forward(1.1), (0.5, 0.0), 0.75),
    "CPG 0.9 m/s": ("HoneyBadger-MaxX-CPG-v0", "cpg", _cpg_forward(3.0), (0.5, 0.0), 0.9),
    "CPG sideways": ("HoneyBadger-TrackXY-CPG-v0", "cpg", _CPG_SIDE, (0.0, 0.5), 0.42),
    "CPG diagonal": ("HoneyBadger-TrackXY-CPG-v0", "cpg", {**_CPG_SIDE, "a_x": 0.5, "p_x": 0.0}, (0.35, 0.35), 0.5),
}


def goal(speed: float) -> tuple[float, float]:
    """The goal's (|bias|, RMS) bounds at a speed (m/s): (0.05, 0.10) up to 1.0 m/s, (0.10, no RMS bound) above."""
    return (0.05, 0.10) if speed <= 1.0 + 1e-9 else (0.10, math.inf)


def _score(truth: np.ndarray, estimate: np.ndarray) -> dict[str, Any]:
    error = estimate - truth
    return {"bias": error.mean(axis=0).tolist(), "rms": np.sqrt((error ** 2).mean(axis=0)).tolist()}


def run(env_id: str, act: Any, seed: int, seconds: float, command: tuple[float, float] | None = None,
        ) -> dict[str, Any]:
    """One run from standing, for each estimator (the same seed: the same trajectory, the estimate beside it).

    :param env_id: the sim env.
    :param act: ``act(env, obs, k) -> action`` at control step k.
    :param seed: the reset seed.
    :param seconds: how long.
    :param command: TrackXY's command.
    :return: the true mean (v_x, v_y) after the first second, the steps walked, whether it fell, and per estimator
        its ``bias`` and ``rms`` of (v_x, v_y); ``trace``: the default estimator's v_x and the true v_x.
    """
    out: dict[str, Any] = {}
    for name, kwargs in ESTIMATORS.items():
        steps = int(round(seconds * C.CONTROL_FREQUENCY))
        env = gym.make(env_id, observation_noise="robot", velocity_source="shadow", estimator_kwargs=kwargs,
                       max_episode_steps=steps)
        options = {"command": command} if "TrackXY" in env_id else None
        obs, _ = env.reset(seed=seed, options=options)
        truth, estimate, fell = [], [], False
        for k in range(steps):
            obs, _, terminated, _, info = env.step(act(env, obs, k))
            truth.append(info["velocity"][:2])
            estimate.append(info["velocity_estimate"][:2])
            if terminated:
                fell = True
                break
        env.close()
        truth_arr, estimate_arr = np.array(truth)[C.STARTUP_STEPS:], np.array(estimate)[C.STARTUP_STEPS:]
        if len(truth_arr) == 0:
            return {"fell": True, "steps": len(truth)}
        out[name] = _score(truth_arr, estimate_arr)
        out.update(true=truth_arr.mean(axis=0).tolist(), steps=len(truth), fell=fell)
        if name == "default":
            out["trace"] = {"true_vx": np.array(truth)[:, 0].tolist(), "estimate_vx": np.array(estimate)[:, 0].tolist()}
    return out


def open_loop_actor(family: str, params: dict[str, float] | None) -> Any:
    """The action of an open-loop gait at control step k (the zero action for None)."""
    names = gaits.FAMILIES[family]["names"]
    values = None if params is None else [params[n] for n in names]

    def act(env: gym.Env, obs: np.ndarray, k: int) -> np.ndarray:
        if values is None:
            return np.zeros(C.NUM_JOINTS)
        inner = env.unwrapped
        if family == "jtp":
            return gaits.jtp_action(values, k * inner.control_dt)
        controller = inner.core.controller
        return gaits.cpg_action(values, controller.cpg.leg_phases, controller.offset_space)

    return act


def policy_actor(model: Any) -> Any:
    """The deterministic action of a trained model."""
    return lambda env, obs, k: model.predict(obs, deterministic=True)[0]


def measure(models: Path | None, seeds: list[int], seconds: float) -> list[dict[str, Any]]:
    """Every row of the benchmark (open-loop gaits over ``seeds``; trained policies once each)."""
    rows = []
    for name, (env_id, family, params, command, speed) in GAITS.items():
        for seed in seeds:
            result = run(env_id, open_loop_actor(family, params), seed, seconds, command)
            rows.append({"kind": "open-loop", "name": name, "env": env_id, "control": family, "seed": seed,
                         "speed": speed, "command": list(command) if "TrackXY" in env_id else None, **result})
            _print_row(rows[-1])
    if models is None:
        return rows
    from sb3_crossq_loco import CrossQ

    for path in sorted(models.glob("HoneyBadger-*_s*.zip")):
        env_id = path.stem.rsplit("_s", 1)[0]
        model = CrossQ.load(path, device="cpu")
        commands = compass() if "TrackXY" in env_id else [None]
        for command in commands:
            result = run(env_id, policy_actor(model), 10_000, seconds, command)
            speed = math.hypot(*result["true"]) if "true" in result else 0.0
            label = path.stem if command is None else f"{path.stem} ({command[0]:+.2f}, {command[1]:+.2f})"
            rows.append({"kind": "policy", "name": label, "env": env_id, "control": env_id.split("-")[-2].lower(),
                         "seed": 10_000, "speed": speed, "command": None if command is None else list(command),
                         **result})
            _print_row(rows[-1])
    return rows


def meets(row: dict[str, Any], estimator: str = "default") -> bool | None:
    """Whether a row's estimate meets the goal at the row's true speed (None for a run that fell at once)."""
    if estimator not in row:
        return None
    bias_bound, rms_bound = goal(math.hypot(*row["true"]))
    return all(abs(b) <= bias_bound for b in row[estimator]["bias"]) and all(r <= rms_bound
                                                                           for r in row[estimator]["rms"])


def _print_row(row: dict[str, Any]) -> None:
    if "default" not in row:
        print(f"{row['name']:44s} fell within the first second", flush=True)
        return
    parts = [f"{row['name']:44s} true ({row['true'][0]:+.2f}, {row['true'][1]:+.2f})"]
    for name in ESTIMATORS:
        b, r = row[name]["bias"], row[name]["rms"]
        parts.append(f"{name}: bias ({b[0]:+.3f}, {b[1]:+.3f}) rms ({r[0]:.3f}, {r[1]:.3f})")
    parts.append("meets" if meets(row) else "MISSES")
    print("  ".join(parts) + ("  (fell)" if row["fell"] else ""), flush=True)


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Bias of v_x against the true speed, per control and estimator, with the goal's band; and one trace."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4))
    for control, marker in (("jtp", "o"), ("cpg", "s")):
        for name, colour in (("default", "tab:blue"), ("former", "tab:red")):
            picked = [r for r in rows if r["control"] == control and name in r]
            left.scatter([r["true"][0] for r in picked], [r[name]["bias"][0] for r in picked], marker=marker,
                         color=colour, alpha=0.7, label=f"{control.upper()}, {name}")
    left.axhspan(-0.05, 0.05, color="tab:green", alpha=0.15, label="goal (|bias| <= 0.05)")
    left.set_xlabel("true forward velocity (m/s)")
    left.set_ylabel("bias of the estimated v_x (m/s)")
    left.legend(fontsize=8)
    fast = max((r for r in rows if "trace" in r), key=lambda r: r["true"][0])
    t = np.arange(len(fast["trace"]["true_vx"])) / C.CONTROL_FREQUENCY
    right.plot(t, fast["trace"]["true_vx"], color="k", lw=2, label="true v_x")
    right.plot(t, fast["trace"]["estimate_vx"], color="tab:blue", lw=1, label="estimate (default)")
    right.set_xlabel("time (s)")
    right.set_ylabel("v_x (m/s)")
    right.set_title(fast["name"])
    right.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


def main() -> None:
    """Measure, print the table, write the JSON and the figure."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--models", type=Path, default=None, help="folder of <env id>_s<seed>.zip trained policies")
    parser.add_argument("--out", type=Path, default=Path("results/velocity_estimation.json"))
    parser.add_argument("--plot", type=Path, default=Path("results/velocity_estimation.png"))
    args = parser.parse_args()
    start = time.perf_counter()
    rows = measure(args.models, args.seeds, args.seconds)
    scored = [r for r in rows if "default" in r]
    for name in ESTIMATORS:
        met = sum(bool(meets(r, name)) for r in scored)
        worst = max(abs(b) for r in scored for b in r[name]["bias"])
        print(f"{name}: meets the goal in {met} of {len(scored)} runs; worst |bias| {worst:.3f} m/s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    plot(rows, args.plot)
    for row in rows:
        row.pop("trace", None)
    args.out.write_text(json.dumps({"seconds": args.seconds, "estimators": ESTIMATORS, "rows": rows,
                                    "wall_seconds": time.perf_counter() - start}, indent=1))
    print(f"wrote {args.out} and {args.plot}")


if __name__ == "__main__":
    main()
