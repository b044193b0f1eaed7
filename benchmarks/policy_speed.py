"""The time one action takes on the robot computer: the policy in torch against its ONNX export in onnxruntime.

A 256 x 256 CrossQ actor of the config (``zoo_configs/crossq.yml``), learned for ``--learn`` steps on TrackX-CPG so
that its normalisation statistics are a trained policy's, is exported with :func:`sb3_crossq_loco.export.export_policy`
and timed on one observation at a time, as the 40 Hz loop calls it, one thread each:

- ``torch, model.predict``: SB3's ``predict`` (what ``play --model model.zip`` runs);
- ``torch, the exported module``: the same graph as the ONNX file, called under ``torch.inference_mode``;
- ``onnxruntime``: :class:`sb3_crossq_loco.onnx_policy.OnnxPolicy` (what ``play --model policy.onnx`` runs).

Each takes turns for ``--repeats`` rounds of ``--calls`` actions (the order rotates); the script prints the median
microseconds per action and the ratios to ``model.predict``.

    python benchmarks/policy_speed.py [--calls 2000] [--repeats 7] [--learn 1500]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

import honeybadger_gym  # noqa: F401
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.configs import load_hyperparams
from sb3_crossq_loco.export import _DeterministicPolicy, export_policy
from sb3_crossq_loco.onnx_policy import OnnxPolicy

ENV_ID = "HoneyBadger-TrackX-CPG-v0"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--learn", type=int, default=1500)
    args = parser.parse_args()
    th.set_num_threads(1)
    kwargs, env_kwargs, _ = load_hyperparams(ENV_ID)
    env = gym.make(ENV_ID, **env_kwargs)
    model = CrossQ("MlpPolicy", env, seed=0, **{**kwargs, "learning_starts": 500})
    model.learn(args.learn)
    obs = [env.reset(seed=1)[0]]
    for _ in range(args.calls - 1):
        step = env.step(model.predict(obs[-1], deterministic=True)[0])
        obs.append(env.reset()[0] if step[2] or step[3] else step[0])
    observations = np.array(obs, dtype=np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_policy(model, Path(tmp) / "policy.onnx", ENV_ID, env_kwargs)
        onnx_policy = OnnxPolicy(path, threads=1)
        module = _DeterministicPolicy(model.policy, model.action_space.low, model.action_space.high).eval()

        def torch_module(o: np.ndarray) -> np.ndarray:
            with th.inference_mode():
                return module(th.as_tensor(o).reshape(1, -1)).numpy()[0]

        variants: dict[str, Callable[[np.ndarray], np.ndarray]] = {
            "torch, model.predict": lambda o: model.predict(o, deterministic=True)[0],
            "torch, the exported module": torch_module,
            "onnxruntime": onnx_policy.predict,
        }
        largest = max(float(np.abs(onnx_policy.predict(o) - variants["torch, model.predict"](o)).max())
                      for o in observations[:200])
        times: dict[str, list[float]] = {name: [] for name in variants}
        names = list(variants)
        for repeat in range(args.repeats):
            for name in names[repeat % len(names):] + names[:repeat % len(names)]:
                act = variants[name]
                for o in observations[:50]:  # warm
                    act(o)
                start = time.perf_counter()
                for o in observations:
                    act(o)
                times[name].append((time.perf_counter() - start) / len(observations) * 1e6)
    medians = {name: statistics.median(values) for name, values in times.items()}
    base = medians["torch, model.predict"]
    for name, value in medians.items():
        print(f"{name:28s} {value:8.1f} us per action ({base / value:.2f}x model.predict's speed)")
    print(f"largest |onnxruntime - model.predict| over 200 observations: {largest:.2e}")
    print(json.dumps({"us_per_action": medians, "runs_us": times, "largest_difference": largest,
                      "calls": args.calls, "repeats": args.repeats}))


if __name__ == "__main__":
    main()
