r"""Export a trained policy for the robot computer: ONNX (run with onnxruntime, no torch) or TorchScript.

::

    python -m sb3_crossq_loco.export logs/onrobot/HoneyBadger-Real-TrackX-CPG-v0_1/HoneyBadger-Real-TrackX-CPG-v0.zip \
        --format onnx [--env HoneyBadger-Real-TrackX-CPG-v0] [--conf-file crossq] [--out policy.onnx]

The exported graph is the deterministic policy, ``model.predict(obs, deterministic=True)``: the actor in evaluation
mode (its normalisation layers' running statistics), the tanh squashing, the action scaled to the env's bounds and
clipped. The file carries the env id, the env keywords the policy was trained with (an on-robot session's, from the
``session.json`` beside its zip; else the config entry's; or ``--env-kwargs``), the observation's layout (each block's
slice and scale) and the action bounds (:data:`~sb3_crossq_loco.onnx_policy.METADATA_KEYS`);
``python -m sb3_crossq_loco.onrobot play --model policy.onnx`` reads them. The export is checked on 256 observations
of the env under the model's own policy (:func:`check_export`): it fails if an action differs from ``model.predict``
by more than 1e-5. The env id is taken from the zip's name when it holds one (an on-robot session's final model does).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import honeybadger_gym
from sb3_crossq_loco.onnx_policy import METADATA_KEYS

__all__ = ["FORMATS", "check_export", "export_policy", "main", "observation_layout", "observations_of"]

#: The formats :func:`export_policy` writes.
FORMATS = ("onnx", "torchscript")


class _DeterministicPolicy(th.nn.Module):
    """``model.predict(obs, deterministic=True)`` as one module: the squashed mean action, scaled and clipped."""

    def __init__(self, policy: th.nn.Module, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("low", th.as_tensor(low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(high, dtype=th.float32))
        self.squashed = bool(getattr(policy, "squash_output", True))

    def forward(self, obs: th.Tensor) -> th.Tensor:
        action = self.policy._predict(obs, deterministic=True)
        if self.squashed:  # SB3's unscale_action: [-1, 1] to the env's bounds
            action = self.low + 0.5 * (action + 1.0) * (self.high - self.low)
        return th.minimum(th.maximum(action, self.low), self.high)


def observation_layout(env_id: str, env_kwargs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Each block of an env's observation: its name, slice and scale (:mod:`honeybadger_gym.locomotion`).

    :param env_id: a HoneyBadger env id (a real-robot id reads its simulated twin's, the same layout).
    :param env_kwargs: keywords that change the layout (``observation_scales``, ``cpg_phase_observation``).
    :return: ``[{"name", "start", "stop", "scale"}, ...]`` in order.
    """
    sim_id = env_id.replace("-Real-", "-")
    keep = {k: v for k, v in (env_kwargs or {}).items() if k in ("observation_scales", "cpg_phase_observation")}
    env = gym.make(sim_id, **keep)
    core = env.unwrapped.core
    layout = [{"name": name, "start": where.start, "stop": where.stop,
               "scale": core.scale_vector[where].tolist()} for name, where in core.slices.items()]
    env.close()
    return layout


def _env_id_of(path: Path) -> str | None:
    ids = [env_id for env_id in (*honeybadger_gym.REAL_ENV_IDS, *honeybadger_gym.SIM_ENV_IDS) if env_id in path.name]
    return max(ids, key=len) if ids else None


def export_policy(model: Any, path: str | Path, env_id: str, env_kwargs: dict[str, Any] | None = None,
                  fmt: str = "onnx", source: str | Path = "") -> Path:
    """Write a trained model's deterministic policy to ``path``.

    :param model: a trained SB3 model with a squashed Gaussian actor (CrossQ, SAC, ...).
    :param path: the file to write (``.onnx`` or ``.pt``).
    :param env_id: the env the policy was trained for (stored in the file).
    :param env_kwargs: the env keywords it was trained with (stored; ``play`` makes the env with them).
    :param fmt: one of :data:`FORMATS`.
    :param source: where the model came from, for the metadata.
    :return: the path written.
    :raises ValueError: for an unknown format, or a model whose observation space is not a flat Box.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of {list(FORMATS)}")
    space = model.observation_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"only policies of flat Box observations export, this one has {space}")
    policy = model.policy
    policy.set_training_mode(False)
    low, high = model.action_space.low, model.action_space.high
    module = _DeterministicPolicy(policy, low, high).eval()
    example = th.zeros((1, space.shape[0]), dtype=th.float32)
    metadata = {
        "env_id": env_id, "env_kwargs": env_kwargs or {}, "observation_layout": observation_layout(env_id, env_kwargs),
        "observation_size": int(space.shape[0]), "action_low": low.tolist(), "action_high": high.tolist(),
        "exported_from": str(source), "sb3_crossq_loco_version": _version(),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with th.no_grad():
        if fmt == "torchscript":
            traced = th.jit.trace(module, example)
            th.jit.save(traced, str(path), _extra_files={"metadata.json": json.dumps(metadata)})
            return path
        import onnx

        with warnings.catch_warnings():  # the TorchScript-based exporter (no onnxscript needed) warns it is old
            warnings.simplefilter("ignore", DeprecationWarning)
            th.onnx.export(module, (example,), str(path), input_names=["observation"], output_names=["action"],
                           dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}}, dynamo=False)
    graph = onnx.load(str(path))
    for key in METADATA_KEYS:
        entry = graph.metadata_props.add()
        entry.key, entry.value = key, json.dumps(metadata[key])
    onnx.save(graph, str(path))
    return path


def observations_of(model: Any, env_id: str, n: int = 256, seed: int = 0) -> np.ndarray:
    """Observations of an env under a model's own deterministic policy: what the robot will show the policy.

    :param model: the trained model.
    :param env_id: the env (a real-robot id: its simulated twin).
    :param n: how many.
    :param seed: the first reset's seed.
    :return: float32 array ``(n, obs_dim)``.
    """
    env = gym.make(env_id.replace("-Real-", "-"))
    obs, _ = env.reset(seed=seed)
    seen = []
    for _ in range(n):
        seen.append(obs)
        obs, _, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return np.array(seen, dtype=np.float32)


def check_export(model: Any, path: str | Path, env_id: str, n: int = 256) -> float:
    """How far an exported policy's actions are from ``model.predict(obs, deterministic=True)``.

    :param model: the model it was exported from.
    :param path: the ``.onnx`` or ``.pt`` file.
    :param env_id: the env whose observations it is checked on (:func:`observations_of`).
    :param n: how many observations.
    :return: the largest absolute difference of an action's component.
    """
    from sb3_crossq_loco.onrobot.play import load_policy

    predict, _, _ = load_policy(path)
    obs = observations_of(model, env_id, n)
    exported = np.stack([predict(o) for o in obs])
    return float(np.abs(exported - model.predict(obs, deterministic=True)[0]).max())


def _version() -> str:
    from sb3_crossq_loco import __version__

    return __version__


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m sb3_crossq_loco.export``."""
    root = argparse.ArgumentParser(prog="python -m sb3_crossq_loco.export", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    root.add_argument("model", type=Path, help="an SB3 CrossQ zip")
    root.add_argument("--format", choices=FORMATS, default="onnx")
    root.add_argument("--env", default=None, help="the env id it was trained for (default: from the zip's name)")
    root.add_argument("-conf", "--conf-file", default="crossq",
                      help="the config whose entry's env keywords the policy was trained with, unless the zip is an "
                           "on-robot session's (its session.json has them) (default: crossq)")
    root.add_argument("--env-kwargs", type=json.loads, default=None,
                      help="the env keywords as JSON, instead of the config entry's")
    root.add_argument("--out", type=Path, default=None, help="default: the zip's path with .onnx or .pt")
    return root


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m sb3_crossq_loco.export``.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if not args.model.is_file():
            raise FileNotFoundError(f"{args.model} does not exist")
        env_id = args.env or _env_id_of(args.model)
        if env_id is None:
            raise ValueError(f"which env was {args.model.name} trained for? Give --env (e.g. "
                             f"--env {honeybadger_gym.REAL_ENV_IDS[1]})")
        if env_id not in gym.registry:
            raise ValueError(f"unknown env id {env_id!r}")
        env_kwargs = args.env_kwargs
        session_file = args.model.parent / "session.json"
        if env_kwargs is None and session_file.is_file():  # an on-robot session's model: the keywords it ran with
            saved = json.loads(session_file.read_text()).get("env_kwargs")
            if isinstance(saved, dict):
                env_kwargs = {k: v for k, v in saved.items() if k not in ("transport", "transport_kwargs", "operator")}
        if env_kwargs is None:
            from sb3_crossq_loco.configs import load_hyperparams

            env_kwargs = load_hyperparams(env_id, args.conf_file)[1]
        from sb3_crossq_loco import CrossQ

        model = CrossQ.load(args.model, device="cpu")
        out = args.out or args.model.with_suffix(".onnx" if args.format == "onnx" else ".pt")
        export_policy(model, out, env_id, env_kwargs, args.format, source=str(args.model))
        difference = check_export(model, out, env_id)
    except (ValueError, FileNotFoundError, KeyError) as error:
        raise SystemExit(f"error: {error}") from error
    print(f"wrote {out} ({args.format}, {env_id}); largest action difference to model.predict over 256 "
          f"observations: {difference:.1e}")
    if difference > 1e-5:
        raise SystemExit(f"error: the exported policy differs from the model by {difference:.1e}")


if __name__ == "__main__":
    main()
