"""CrossQ for Stable-Baselines3: the algorithm, its policies and its replay buffers."""

from sb3_crossq_loco.crossq.buffers import (
    AugmentedReplayBuffer,
    CommandRelabelingReplayBuffer,
    MirrorReplayBuffer,
    TensorReplayBuffer,
)
from sb3_crossq_loco.crossq.crossq import CrossQ
from sb3_crossq_loco.crossq.policies import CrossQPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["AugmentedReplayBuffer", "CommandRelabelingReplayBuffer", "CrossQ", "CrossQPolicy", "MirrorReplayBuffer",
           "MlpPolicy", "MultiInputPolicy", "TensorReplayBuffer"]
