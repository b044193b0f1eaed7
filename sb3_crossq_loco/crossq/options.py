"""What CrossQ reads around its update: the env's figures for the augmenting replay buffers and the
mirror-equivariant actor, and the former keywords (``mirror_augmentation``, ``symmetric_actor``,
``command_relabeling``), deprecated for one release, taken over as the buffer class and the policy keyword that
replace them (from the constructor and from a model or replay buffer saved by an older version).
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

from sb3_crossq_loco.crossq.buffers import AugmentedReplayBuffer, TensorReplayBuffer, keyword_default
from sb3_crossq_loco.crossq.layers import NORMS
from sb3_crossq_loco.crossq.mirror import env_attribute, mirror_arrays

if TYPE_CHECKING:
    from sb3_crossq_loco.crossq.crossq import CrossQ

__all__ = ["adopt_legacy_options", "adopt_replay_buffer", "check_keywords", "initial_ent_coef", "legacy_options",
           "read_env_figures"]

REPLACEMENTS = {
    "mirror_augmentation": "replay_buffer_class=MirrorReplayBuffer",
    "symmetric_actor": "policy_kwargs=dict(symmetric_actor=True)",
    "command_relabeling": "replay_buffer_class=CommandRelabelingReplayBuffer, "
                          "replay_buffer_kwargs=dict(command_relabeling=p)",
}
"""Each deprecated CrossQ keyword and what replaces it."""


def check_keywords(policy_kwargs: dict[str, Any] | None, batch_size: int, policy_delay: int,
                   use_compile: bool | str) -> None:
    """Refuse CrossQ keywords that cannot work, with an error that names them (before anything is built).

    :param policy_kwargs: the policy's keywords (its ``norm`` and ``batch_norm``)
    :param batch_size: the batch size (at least 2 with normalisation layers: they take batch statistics)
    :param policy_delay: critic updates per actor update (at least 1)
    :param use_compile: ``True``, ``False`` or ``"auto"``
    """
    kwargs = policy_kwargs or {}
    norm = kwargs.get("norm", "batch_renorm")
    if norm not in NORMS:
        raise ValueError(f"Unknown norm {norm!r} in policy_kwargs: expected one of {NORMS}")
    if kwargs.get("batch_norm", True) and batch_size < 2:
        raise ValueError(f"batch_size must be >= 2 with batch normalisation (batch statistics), got {batch_size}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if policy_delay < 1:
        raise ValueError(f"policy_delay must be >= 1, got {policy_delay}")
    if use_compile not in (True, False, "auto"):
        raise ValueError(f"use_compile must be True, False or 'auto', got {use_compile!r}")


def initial_ent_coef(ent_coef: str) -> float:
    """The starting value of a learnt entropy coefficient: ``"auto"`` is 1.0, ``"auto_0.1"`` 0.1.

    :param ent_coef: the keyword's value (starting with ``"auto"``)
    :return: the initial coefficient
    """
    if "_" not in ent_coef:
        return 1.0
    value = float(ent_coef.split("_")[1])
    if value <= 0.0:
        raise ValueError(f"The initial value of ent_coef must be > 0, got {value}")
    return value


def legacy_options(mirror_augmentation: bool | None, symmetric_actor: bool | None,
                   command_relabeling: float | None, use_sde: bool) -> dict[str, Any]:
    """Check the former keywords, warn that they are deprecated, and return those given.

    :param mirror_augmentation: ``CrossQ(mirror_augmentation=...)`` (None: not given)
    :param symmetric_actor: ``CrossQ(symmetric_actor=...)``
    :param command_relabeling: ``CrossQ(command_relabeling=...)``
    :param use_sde: the model's ``use_sde`` (the symmetric actor refuses gSDE)
    :return: the given ones by name (:func:`adopt_legacy_options` takes them over)
    """
    given: dict[str, Any] = {}
    if mirror_augmentation is not None:
        if not isinstance(mirror_augmentation, bool):
            raise ValueError(f"mirror_augmentation must be True or False, got {mirror_augmentation!r}")
        given["mirror_augmentation"] = mirror_augmentation
    if symmetric_actor is not None:
        if not isinstance(symmetric_actor, bool):
            raise ValueError(f"symmetric_actor must be True or False, got {symmetric_actor!r}")
        if symmetric_actor and use_sde:
            raise ValueError("symmetric_actor=True does not work with gSDE (use_sde=True): its noise is not mirrored")
        given["symmetric_actor"] = symmetric_actor
    if command_relabeling is not None:
        if isinstance(command_relabeling, bool) or not (
            isinstance(command_relabeling, (int, float)) and 0.0 <= command_relabeling <= 1.0
        ):
            raise ValueError(f"command_relabeling must be a fraction in [0, 1], got {command_relabeling!r}")
        given["command_relabeling"] = float(command_relabeling)
    for name in given:
        warnings.warn(f"CrossQ({name}=...) is deprecated and goes in the next release: use {REPLACEMENTS[name]}",
                      DeprecationWarning, stacklevel=3)
    return given


def adopt_legacy_options(model: CrossQ) -> None:
    """Take over the former keywords (given to the constructor, or saved by an older version with the maps it read:
    the same attribute names) as the replay buffer class and the policy keyword that replace them.

    :param model: the model, before its replay buffer and policy are built
    """
    attributes = model.__dict__
    mirror = bool(attributes.pop("mirror_augmentation", None) or False)
    symmetric = bool(attributes.pop("symmetric_actor", None) or False)
    share = float(attributes.pop("command_relabeling", None) or 0.0)
    arrays = attributes.pop("mirror_arrays", None)
    spec = attributes.pop("relabel_spec", None)
    if symmetric:
        model.policy_kwargs = {**model.policy_kwargs, "symmetric_actor": True}
        if arrays is not None:
            model.policy_kwargs.setdefault("mirror_maps", tuple(arrays))
    if not (mirror or share):
        return
    buffer_class = model.replay_buffer_class
    if buffer_class is None or buffer_class is TensorReplayBuffer:
        buffer_class = AugmentedReplayBuffer
    elif not (isinstance(buffer_class, type) and issubclass(buffer_class, AugmentedReplayBuffer)):
        raise ValueError("mirror_augmentation and command_relabeling need an AugmentedReplayBuffer (flat Box "
                         "observations, n_steps=1, optimize_memory_usage=False), got "
                         f"replay_buffer_class={buffer_class}")
    kwargs = {key: value for key, value in model.replay_buffer_kwargs.items()
              if key not in ("extra_info_key", "extra_dim")}  # what an older version stored for relabelling
    if mirror:
        kwargs["mirror"] = True
        if arrays is not None:
            kwargs.setdefault("mirror_maps", tuple(arrays))
    if share:
        kwargs["command_relabeling"] = share
        if spec is not None:
            kwargs.setdefault("relabel_spec", spec)
    model.replay_buffer_class, model.replay_buffer_kwargs = buffer_class, kwargs


def read_env_figures(model: CrossQ) -> None:
    """Fill in what the augmenting replay buffers and the mirror-equivariant actor read from the env (its
    ``mirror_maps``, its ``command_relabeling``), unless given or saved with the model: they are then saved in
    ``replay_buffer_kwargs`` and ``policy_kwargs``, and a loaded model needs no env for them.

    :param model: the model, before its replay buffer and policy are built
    """
    if model.policy_kwargs.get("symmetric_actor") and model.policy_kwargs.get("mirror_maps") is None:
        _refuse_vec_normalize(model, "symmetric_actor=True")
        maps = env_attribute(model.env, "mirror_maps", "symmetric_actor=True")
        model.policy_kwargs = {**model.policy_kwargs, "mirror_maps": mirror_arrays(maps)}
    buffer_class = model.replay_buffer_class
    if not (isinstance(buffer_class, type) and issubclass(buffer_class, AugmentedReplayBuffer)):
        return
    kwargs = dict(model.replay_buffer_kwargs)
    name = buffer_class.__name__
    if keyword_default(buffer_class, "mirror", kwargs):
        _refuse_vec_normalize(model, f"{name}(mirror=True)")
        if kwargs.get("mirror_maps") is None:
            kwargs["mirror_maps"] = mirror_arrays(env_attribute(model.env, "mirror_maps", f"{name}(mirror=True)"))
    share = keyword_default(buffer_class, "command_relabeling", kwargs)
    if share:
        _refuse_vec_normalize(model, f"{name}(command_relabeling={share})")
        if kwargs.get("relabel_spec") is None:
            kwargs["relabel_spec"] = env_attribute(model.env, "command_relabeling",
                                                   f"{name}(command_relabeling={share})")
    model.replay_buffer_kwargs = kwargs


def adopt_replay_buffer(model: CrossQ) -> None:
    """After ``load_replay_buffer``: a buffer saved as another of this package's buffer classes (an older
    version's, or before the config changed) becomes the model's class in place, its transitions kept.

    :param model: the model whose ``replay_buffer`` was just loaded
    """
    buffer, buffer_class = model.replay_buffer, model.replay_buffer_class
    if (type(buffer) is buffer_class or not isinstance(buffer, TensorReplayBuffer)
            or not (isinstance(buffer_class, type) and issubclass(buffer_class, TensorReplayBuffer))):
        return
    if issubclass(buffer_class, AugmentedReplayBuffer):
        buffer_class.adopt(buffer, **model.replay_buffer_kwargs)
    else:
        buffer.__class__ = buffer_class


def _refuse_vec_normalize(model: CrossQ, what: str) -> None:
    if model._vec_normalize_env is not None:
        raise ValueError(f"{what} does not work with VecNormalize: its running mean and variance are not "
                         "mirror-symmetric, and a relabelled command and reward would have to be normalised as "
                         "the stored ones were")
