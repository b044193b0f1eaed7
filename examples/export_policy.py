"""Export a trained CrossQ policy for the robot computer, and check it acts as the model does.

    python examples/export_policy.py --model logs/.../HoneyBadger-TrackX-JTP-v0.zip --env HoneyBadger-TrackX-JTP-v0 \
        --out policy.onnx          # or policy.pt (TorchScript)

The same as ``python -m sb3_crossq_loco.export MODEL.zip --format onnx|torchscript``
(:func:`sb3_crossq_loco.export.export_policy`), then a check: the exported policy's actions on observations of the
env, against ``model.predict(obs, deterministic=True)``. On the robot, ``python -m sb3_crossq_loco.onrobot play
--model policy.onnx`` runs it with onnxruntime, without torch or Stable-Baselines3.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import honeybadger_gym  # noqa: F401  (registers the envs)
from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.export import check_export, export_policy


def main() -> None:
    """Parse the arguments, export and check."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="a saved CrossQ model (.zip)")
    parser.add_argument("--env", default="HoneyBadger-TrackX-JTP-v0", help="the env it was trained in")
    parser.add_argument("--out", type=Path, default=Path("policy.onnx"), help="a .onnx or a .pt (TorchScript)")
    args = parser.parse_args()
    model = CrossQ.load(args.model, device="cpu")
    export_policy(model, args.out, args.env.replace("-Real-", "-"), fmt="onnx" if args.out.suffix == ".onnx"
                  else "torchscript", source=args.model)
    error = check_export(model, args.out, args.env)
    print(f"exported {args.out}; largest action difference to model.predict: {error:.2e}")
    if error > 1e-5:
        raise SystemExit(f"the exported policy differs from the PyTorch one by {error:.2e}")


if __name__ == "__main__":
    main()
