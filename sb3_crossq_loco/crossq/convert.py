"""Weights of ``sb3_contrib``'s CrossQ in this package's layout (a batched critic ensemble, flat layer lists)."""

from typing import TYPE_CHECKING

import torch as th

if TYPE_CHECKING:
    from sb3_crossq_loco.crossq.policies import CrossQPolicy

__all__ = ["convert_sb3_contrib_state_dict"]


def convert_sb3_contrib_state_dict(state_dict: dict[str, th.Tensor], policy: "CrossQPolicy") -> dict[str, th.Tensor]:
    """Map the state dict of an ``sb3_contrib`` CrossQ policy (``nn.Sequential`` per critic, ``BatchRenorm1d``
    layers) to the layout of :class:`CrossQPolicy` (batched critic ensemble).

    :param state_dict: State dict of ``sb3_contrib.crossq.policies.CrossQPolicy``
    :param policy: The target policy (gives the structure)
    :return: State dict for ``policy.load_state_dict``
    """
    out: dict[str, th.Tensor] = {}
    norm_names = {"ra_mean": "ra_mean", "ra_var": "ra_var", "steps": "steps", "scale": "scale", "bias": "bias"}
    for key, value in state_dict.items():
        if key.startswith(("actor.features_extractor", "critic.features_extractor", "features_extractor")):
            out[key] = value
    # Actor: latent_pi is a Sequential [BN, Linear, act, BN, Linear, act, ..., BN]
    seq = sorted({int(k.split(".")[2]) for k in state_dict if k.startswith("actor.latent_pi.")})
    lin_idx = [i for i in seq if f"actor.latent_pi.{i}.weight" in state_dict]
    bn_idx = [i for i in seq if f"actor.latent_pi.{i}.ra_mean" in state_dict]
    for j, i in enumerate(lin_idx):
        out[f"actor.linears.{j}.weight"] = state_dict[f"actor.latent_pi.{i}.weight"]
        out[f"actor.linears.{j}.bias"] = state_dict[f"actor.latent_pi.{i}.bias"]
    for j, i in enumerate(bn_idx):
        for name, ours in norm_names.items():
            out[f"actor.norms.{j}.{ours}"] = state_dict[f"actor.latent_pi.{i}.{name}"]
    for head in ("mu", "log_std"):
        for key in [k for k in state_dict if k.startswith(f"actor.{head}")]:
            out[key] = state_dict[key]
    # Critic: qf{c} is a Sequential [BN, Linear, act, BN, Linear, act, BN, Linear]
    n = policy.critic.n_critics
    seq = sorted({int(k.split(".")[2]) for k in state_dict if k.startswith("critic.qf0.")})
    lin_idx = [i for i in seq if f"critic.qf0.{i}.weight" in state_dict]
    bn_idx = [i for i in seq if f"critic.qf0.{i}.ra_mean" in state_dict]
    for j, i in enumerate(lin_idx):
        out[f"critic.linears.{j}.weight"] = th.stack([state_dict[f"critic.qf{c}.{i}.weight"].T for c in range(n)])
        out[f"critic.linears.{j}.bias"] = th.stack([state_dict[f"critic.qf{c}.{i}.bias"][None] for c in range(n)])
    for j, i in enumerate(bn_idx):
        for name, ours in norm_names.items():
            if name == "steps":
                out[f"critic.norms.{j}.steps"] = state_dict[f"critic.qf0.{i}.steps"]
            else:
                out[f"critic.norms.{j}.{ours}"] = th.stack(
                    [state_dict[f"critic.qf{c}.{i}.{name}"][None] for c in range(n)]
                )
    return out
