"""A replay buffer whose samples are gathered straight from one preallocated torch tensor."""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

__all__ = ["TensorReplayBuffer"]


class TensorReplayBuffer(ReplayBuffer):
    """Drop-in :class:`~stable_baselines3.common.buffers.ReplayBuffer` for flat ``Box`` observations that keeps every
    transition in one row of a single float32 array ``[obs | next_obs | action | reward | done | timeout | done_eff]``.

    The SB3 attributes ``observations``, ``next_observations``, ``actions``, ``rewards``, ``dones`` and ``timeouts``
    are numpy *views* into that array, so :meth:`add`, :meth:`sample`, pickling (``save_replay_buffer``) and any
    code that reads those attributes keep working. The fast path :meth:`sample_tensors` draws the indices with
    torch and gathers a whole batch with a single ``index_select`` from a torch view of the same memory: no
    numpy -> torch copy per update. ``done_eff`` is ``done * (1 - timeout)``, written once at :meth:`add` time.

    Only CPU devices use the zero-copy view (on another device the rows are copied to the device per sample).

    :param buffer_size: Max number of transitions in the buffer (over all envs)
    :param observation_space: Observation space, a ``Box`` with a one-dimensional shape
    :param action_space: Action space, a ``Box``
    :param device: PyTorch device of the sampled tensors
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (must be ``False``), kept for signature compatibility
    :param handle_timeout_termination: Treat time-limit truncations as non-terminal (as SB3 does)
    :param extra_info_key: If given, each transition also stores ``info[extra_info_key]`` (``extra_dim`` floats) of its
        step's info in a column block ``extras`` of its row, for :meth:`sample_tensors` ``with_extras=True`` (what
        CrossQ's ``command_relabeling`` recomputes the reward from). An info without the key is a ``KeyError`` that
        names it, and nothing is stored then.
    :param extra_dim: Number of floats under ``extra_info_key``
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        extra_info_key: str | None = None,
        extra_dim: int = 0,
    ) -> None:
        if (extra_info_key is None) != (extra_dim == 0) or extra_dim < 0:
            raise ValueError("TensorReplayBuffer needs extra_info_key and a positive extra_dim together (or neither), "
                             f"got extra_info_key={extra_info_key!r}, extra_dim={extra_dim}")
        self.extra_info_key, self.extra_dim = extra_info_key, int(extra_dim)
        if not self.supports(observation_space, action_space, optimize_memory_usage):
            raise ValueError(
                "TensorReplayBuffer needs a flat Box observation space, a Box action space and "
                "optimize_memory_usage=False; use stable_baselines3's ReplayBuffer otherwise."
            )
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        obs_dim = int(np.prod(self.obs_shape))
        self._layout = {
            "observations": (0, obs_dim),
            "next_observations": (obs_dim, 2 * obs_dim),
            "actions": (2 * obs_dim, 2 * obs_dim + self.action_dim),
        }
        col = 2 * obs_dim + self.action_dim
        for name in ("rewards", "dones", "timeouts", "_done_eff"):
            self._layout[name] = (col, col + 1)
            col += 1
        if self.extra_dim:
            self._layout["extras"] = (col, col + self.extra_dim)
            col += self.extra_dim
        self._row_dim = col
        # np.zeros is lazily committed, like SB3's own arrays
        self._storage = np.zeros((self.buffer_size, self.n_envs, self._row_dim), dtype=np.float32)
        self._make_views()

    @staticmethod
    def supports(observation_space: spaces.Space, action_space: spaces.Space, optimize_memory_usage: bool) -> bool:
        """Whether the buffer can store transitions of these spaces.

        :param observation_space: Observation space
        :param action_space: Action space
        :param optimize_memory_usage: The ``optimize_memory_usage`` setting of the algorithm
        :return: ``True`` for flat float ``Box`` observations, ``Box`` actions, and no memory optimisation
        """
        return (
            isinstance(observation_space, spaces.Box)
            and len(observation_space.shape) == 1
            and np.issubdtype(observation_space.dtype, np.floating)
            and isinstance(action_space, spaces.Box)
            and not optimize_memory_usage
        )

    def _make_views(self) -> None:
        for name, (start, stop) in self._layout.items():
            view = self._storage[:, :, start:stop]
            if stop - start == 1 and name not in ("observations", "next_observations", "actions", "extras"):
                view = view[:, :, 0]
            setattr(self, name, view)
        flat = self._storage.reshape(self.buffer_size * self.n_envs, self._row_dim)
        self._flat = th.from_numpy(flat)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # The views are rebuilt from ``_storage`` when unpickling: keeps the pickle free of duplicates
        for name in [*self._layout, "_flat"]:
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("extra_info_key", None)  # buffers pickled before the extras existed
        state.setdefault("extra_dim", 0)
        self.__dict__.update(state)
        self._make_views()

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Add transitions of all envs (same arguments as :meth:`ReplayBuffer.add`).

        :param obs: Observations, shape ``(n_envs, obs_dim)``
        :param next_obs: Next observations, shape ``(n_envs, obs_dim)``
        :param action: Actions (scaled to [-1, 1] by the algorithm), shape ``(n_envs, action_dim)``
        :param reward: Rewards, shape ``(n_envs,)``
        :param done: Episode ends (termination or truncation), shape ``(n_envs,)``
        :param infos: Info dicts of the envs (``TimeLimit.truncated`` marks truncations; with ``extra_info_key``
            each holds that key)
        """
        pos = self.pos
        extras = None
        if self.extra_info_key is not None:
            key = self.extra_info_key
            missing = [i for i, info in enumerate(infos) if key not in info]
            if missing:
                raise KeyError(f"TensorReplayBuffer stores info[{key!r}] with every transition, and the step info of "
                               f"env(s) {missing} has no such key: is the env the one the buffer was made for?")
            extras = np.stack([np.asarray(info[key], dtype=np.float32).reshape(-1) for info in infos])
            if extras.shape != (self.n_envs, self.extra_dim):
                raise ValueError(f"info[{key!r}] must hold {self.extra_dim} values per env, got shape {extras.shape}")
        super().add(obs, next_obs, action, reward, done, infos)
        self._done_eff[pos] = self.dones[pos] * (1.0 - self.timeouts[pos])
        if extras is not None:
            self.extras[pos] = extras

    def sample_tensors(self, batch_size: int, with_extras: bool = False) -> tuple[th.Tensor, ...]:
        """Sample a batch uniformly over all stored (time step, env) pairs, with the torch random generator.

        The tensors are views of one freshly gathered batch, never of the buffer's memory: changing them in place
        changes nothing stored.

        :param batch_size: Number of transitions
        :param with_extras: Also return the rows' ``extras`` (``(B, extra_dim)``, needs ``extra_info_key``)
        :return: ``(observations, actions, next_observations, rewards, not_dones)``, float32 tensors of shapes
            ``(B, obs_dim)``, ``(B, action_dim)``, ``(B, obs_dim)``, ``(B, 1)``, ``(B, 1)``, where
            ``not_dones = 1 - done * (1 - timeout)``; then ``extras`` if ``with_extras``
        """
        if with_extras and not self.extra_dim:
            raise ValueError("sample_tensors(with_extras=True) needs a buffer made with extra_info_key and extra_dim")
        upper = (self.buffer_size if self.full else self.pos) * self.n_envs
        idx = th.randint(upper, (batch_size,))
        rows = th.index_select(self._flat, 0, idx)
        if self.device.type != "cpu":
            rows = rows.to(self.device, non_blocking=True)
        lay = self._layout
        obs = rows[:, lay["observations"][0] : lay["observations"][1]]
        next_obs = rows[:, lay["next_observations"][0] : lay["next_observations"][1]]
        actions = rows[:, lay["actions"][0] : lay["actions"][1]]
        rewards = rows[:, lay["rewards"][0] : lay["rewards"][1]]
        not_dones = 1.0 - rows[:, lay["_done_eff"][0] : lay["_done_eff"][1]]
        if with_extras:
            return obs, actions, next_obs, rewards, not_dones, rows[:, lay["extras"][0] : lay["extras"][1]]
        return obs, actions, next_obs, rewards, not_dones
