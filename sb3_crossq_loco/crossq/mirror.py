"""An env's left-right mirror, as the mirrored replay buffer and the mirror-equivariant actor read it.

An env that has a mirror carries ``mirror_maps`` (the HoneyBadger envs do): four arrays, the observation's
permutation and signs and the action's, so that the mirror image of ``x`` is ``sign * x[perm]``.
"""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

__all__ = ["MIRROR_MAP_NAMES", "average_with_mirror", "check_mirror_arrays", "env_attribute", "mirror_arrays",
           "mirror_tensors", "with_mirror_images"]

#: The four arrays of a mirror, in the order they are kept.
MIRROR_MAP_NAMES = ("observation_perm", "observation_sign", "action_perm", "action_sign")


def env_attribute(env: Any, name: str, what: str) -> Any:
    """The attribute ``name`` of a VecEnv's first env, or a clear error if it has none.

    :param env: a VecEnv (SB3's)
    :param name: the attribute (``"mirror_maps"``, ``"command_relabeling"``)
    :param what: the option that needs it, for the message
    :return: its value
    :raises ValueError: if there is no env, or the env has no such attribute (or it is None)
    """
    if env is None:
        raise ValueError(f"{what} needs the env (for its {name}) or a saved model's")
    try:
        value = env.get_attr(name, indices=0)[0]
    except AttributeError:
        value = None
    if value is None:
        env_id = getattr(env.get_attr("spec", indices=0)[0], "id", "this env")
        raise ValueError(f"{what} needs an env with a {name} attribute; {env_id} has none")
    return value


def mirror_arrays(maps: Any) -> tuple[np.ndarray, ...]:
    """The four arrays of a mirror.

    :param maps: an object with the attributes :data:`MIRROR_MAP_NAMES` (an env's ``mirror_maps``), a dict of
        them, or the four arrays in that order
    :return: ``(observation_perm, observation_sign, action_perm, action_sign)`` as numpy arrays
    """
    if isinstance(maps, dict):
        return tuple(np.asarray(maps[name]) for name in MIRROR_MAP_NAMES)
    if isinstance(maps, (tuple, list)):
        if len(maps) != 4:
            raise ValueError(f"a mirror is four arrays {MIRROR_MAP_NAMES}, got {len(maps)}")
        return tuple(np.asarray(a) for a in maps)
    return tuple(np.asarray(getattr(maps, name)) for name in MIRROR_MAP_NAMES)


def check_mirror_arrays(
    arrays: tuple[np.ndarray, ...],
    observation_space: spaces.Space,
    action_space: spaces.Space,
    what: str,
    involution: bool = False,
) -> None:
    """Refuse a mirror that does not fit the spaces.

    :param arrays: the four arrays (:func:`mirror_arrays`)
    :param observation_space: a flat ``Box``
    :param action_space: a ``Box`` centred on 0 that the mirror maps onto itself (replayed actions are scaled to
        [-1, 1]: the mirror commutes with that scaling only then)
    :param what: the option that uses the mirror, for the messages
    :param involution: also require that mirroring twice gives the input back (the equivariant actor averages
        over ``o`` and its image)
    :raises ValueError: naming what does not fit
    """
    if not (isinstance(observation_space, spaces.Box) and len(observation_space.shape) == 1):
        raise ValueError(f"{what} needs a flat Box observation space, got {observation_space}")
    obs_perm, obs_sign, action_perm, action_sign = arrays
    for name, perm, sign, size in (("observation", obs_perm, obs_sign, observation_space.shape[0]),
                                   ("action", action_perm, action_sign, int(np.prod(action_space.shape)))):
        if perm.shape != (size,) or sorted(perm.tolist()) != list(range(size)):
            raise ValueError(f"mirror_maps: the {name} permutation must reorder range({size}), got {perm}")
        if sign.shape != (size,) or not np.all(np.abs(sign) == 1):
            raise ValueError(f"mirror_maps: the {name} signs must be {size} values of +1 or -1, got {sign}")
        if involution and not (np.array_equal(perm[perm], np.arange(size)) and np.all(sign[perm] * sign == 1)):
            raise ValueError(f"{what} needs the {name} mirror to be an involution (mirroring twice gives the input "
                             f"back): perm[perm] must be the identity and sign[perm] * sign all +1, got perm {perm}, "
                             f"sign {sign}")
    low, high = action_space.low.reshape(-1), action_space.high.reshape(-1)  # type: ignore[attr-defined]
    if not (np.allclose(low, -high) and np.allclose(high[action_perm], high)):
        raise ValueError(f"{what} needs an action box centred on 0 that the mirror maps onto itself, got low {low}, "
                         f"high {high}")


def mirror_tensors(arrays: tuple[np.ndarray, ...], device: th.device | str = "cpu") -> tuple[th.Tensor, ...]:
    """:param arrays: the four arrays. :param device: where the tensors live.
    :return: the permutations as ``long`` tensors, the signs as ``float32`` ones
    """
    return tuple(th.as_tensor(a, dtype=th.long if i % 2 == 0 else th.float32, device=device)
                 for i, a in enumerate(arrays))


def with_mirror_images(obs: th.Tensor, obs_perm: th.Tensor, obs_sign: th.Tensor) -> th.Tensor:
    """The mirror-equivariant actor's input: a ``(B, d)`` batch followed by its mirror images, ``(2B, d)``.

    :param obs: the observations
    :param obs_perm: the observation's permutation
    :param obs_sign: the observation's signs
    :return: ``[obs; sign * obs[:, perm]]``
    """
    return th.cat([obs, obs[:, obs_perm] * obs_sign])


def average_with_mirror(mean_actions: th.Tensor, raw_log_std: th.Tensor, n: int, action_perm: th.Tensor,
                        action_sign: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """The mirror-equivariant actor's output: the heads' answers for ``o`` (the first ``n`` rows) averaged with the
    mirror images of their answers for ``M o`` (the last ``n``).

    :param mean_actions: the mean head's output, ``(2n, A)``
    :param raw_log_std: the log-std head's output before the clamp, ``(2n, A)``
    :param n: the batch size
    :param action_perm: the action's permutation
    :param action_sign: the action's signs (a log-std has no sign)
    :return: the mean and the unclamped log-std, ``(n, A)`` each
    """
    return (0.5 * (mean_actions[:n] + mean_actions[n:, action_perm] * action_sign),
            0.5 * (raw_log_std[:n] + raw_log_std[n:, action_perm]))
