"""A policy exported to ONNX (``python -m sb3_crossq_loco.export``), run with onnxruntime: no torch needed.

The robot computer needs only this, numpy, onnxruntime (``pip install ".[onnx]"``) and the env::

    from sb3_crossq_loco.onnx_policy import OnnxPolicy

    policy = OnnxPolicy("policy.onnx")
    env = gym.make(policy.env_id, **policy.env_kwargs)
    action = policy.predict(obs)  # the deterministic action, as model.predict(obs, deterministic=True)

The file carries, as ONNX metadata (:data:`METADATA_KEYS`): the env id it was trained for, the env keywords it was
trained with, the observation's layout (each block's slice and scale) and the action bounds; :class:`OnnxPolicy`
refuses an observation of the wrong size.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["METADATA_KEYS", "OnnxPolicy"]

#: The metadata an exported policy carries (each value a JSON text).
METADATA_KEYS = ("env_id", "env_kwargs", "observation_layout", "observation_size", "action_low", "action_high",
                 "exported_from", "sb3_crossq_loco_version")


class OnnxPolicy:
    """An exported policy: the deterministic action for an observation, with onnxruntime on one thread.

    :param path: the ``.onnx`` file.
    :param threads: onnxruntime's intra-op threads (one: the control loop's share of a laptop).
    :raises ImportError: without onnxruntime (``pip install ".[onnx]"``).
    :raises ValueError: for a file without the export's metadata.
    """

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        try:
            import onnxruntime as ort
        except ImportError as error:
            raise ImportError("running an ONNX policy needs onnxruntime: pip install \"sb3-crossq-loco[onnx]\"") \
                from error
        self.path = Path(path)
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        raw = self.session.get_modelmeta().custom_metadata_map
        missing = [key for key in METADATA_KEYS if key not in raw]
        if missing:
            raise ValueError(f"{self.path} lacks the export's metadata {missing}: export it with "
                             "python -m sb3_crossq_loco.export")
        self.metadata: dict[str, Any] = {key: json.loads(raw[key]) for key in METADATA_KEYS}
        self.env_id: str = self.metadata["env_id"]
        self.env_kwargs: dict[str, Any] = self.metadata["env_kwargs"]
        self.observation_size = int(self.metadata["observation_size"])
        self.action_low = np.asarray(self.metadata["action_low"], dtype=np.float32)
        self.action_high = np.asarray(self.metadata["action_high"], dtype=np.float32)
        self._input = self.session.get_inputs()[0].name

    def predict(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action.

        :param observation: one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)``.
        :return: the action(s) in the env's bounds, float32, of the same batch shape.
        :raises ValueError: for an observation of another size than the policy's.
        """
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if batch.shape[-1] != self.observation_size:
            raise ValueError(f"{self.path.name} takes observations of {self.observation_size} values, got "
                             f"{batch.shape[-1]} (an env other than {self.env_id}?)")
        action = self.session.run(None, {self._input: batch})[0]
        return action[0] if single else action
