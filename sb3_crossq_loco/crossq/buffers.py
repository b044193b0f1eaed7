"""Replay buffers of CrossQ: one whose samples are gathered straight from one preallocated torch tensor, and the
augmenting ones built on it (mirrored replay, command relabelling), passed as ``replay_buffer_class``.
"""

import inspect
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_crossq_loco.crossq.mirror import check_mirror_arrays, mirror_arrays, mirror_tensors

__all__ = ["AugmentedReplayBuffer", "CommandRelabelingReplayBuffer", "MirrorReplayBuffer", "TensorReplayBuffer"]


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

    def _sample_rows(self, batch_size: int) -> th.Tensor:
        """``batch_size`` stored rows drawn uniformly (torch's generator), gathered into a new tensor on the device."""
        upper = (self.buffer_size if self.full else self.pos) * self.n_envs
        idx = th.randint(upper, (batch_size,))
        rows = th.index_select(self._flat, 0, idx)
        if self.device.type != "cpu":
            rows = rows.to(self.device, non_blocking=True)
        return rows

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
        rows = self._sample_rows(batch_size)
        lay = self._layout
        obs = rows[:, lay["observations"][0] : lay["observations"][1]]
        next_obs = rows[:, lay["next_observations"][0] : lay["next_observations"][1]]
        actions = rows[:, lay["actions"][0] : lay["actions"][1]]
        rewards = rows[:, lay["rewards"][0] : lay["rewards"][1]]
        not_dones = 1.0 - rows[:, lay["_done_eff"][0] : lay["_done_eff"][1]]
        if with_extras:
            return obs, actions, next_obs, rewards, not_dones, rows[:, lay["extras"][0] : lay["extras"][1]]
        return obs, actions, next_obs, rewards, not_dones


def keyword_default(cls: type, name: str, kwargs: dict[str, Any]) -> Any:
    """The value keyword ``name`` takes in ``cls(**kwargs)``: the given one, else the first default along the MRO.

    :param cls: a class
    :param name: a keyword of its constructor
    :param kwargs: the keywords given
    :return: the value (None if no class of the MRO has a default for it)
    """
    if name in kwargs:
        return kwargs[name]
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        parameter = inspect.signature(klass.__init__).parameters.get(name)
        if parameter is not None and parameter.default is not inspect.Parameter.empty:
            return parameter.default
    return None


class AugmentedReplayBuffer(TensorReplayBuffer):
    """A :class:`TensorReplayBuffer` whose every sampled batch is augmented: a share of its rows read under a new
    velocity command (command relabelling), then each row mirrored left-right with probability 1/2 (mirrored
    replay). Neither is in the paper's CrossQ. What is stored is never changed; the random draws are torch's.

    Both read a figure of the env: CrossQ fills ``mirror_maps`` from the env's ``mirror_maps`` attribute and
    ``relabel_spec`` from its ``command_relabeling`` one (the HoneyBadger envs have both; a TrackXY env's
    ``command_relabeling``), and saves them with the model, so a model loads without the env.

    :param buffer_size: Max number of transitions in the buffer (over all envs)
    :param observation_space: Observation space, a flat ``Box``
    :param action_space: Action space, a ``Box`` (centred on 0, for the mirror)
    :param device: PyTorch device of the sampled tensors
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (must be ``False``)
    :param handle_timeout_termination: Treat time-limit truncations as non-terminal (as SB3 does)
    :param mirror: Mirror each sampled transition with probability 1/2
    :param mirror_maps: The env's mirror (an object with ``observation_perm``, ``observation_sign``,
        ``action_perm``, ``action_sign``, or those four arrays); needed with ``mirror``
    :param command_relabeling: Share of each batch given a new command and its reward, in [0, 1]
    :param relabel_spec: The env's ``command_relabeling`` (what the command is, where it is observed, how the
        reward follows from the stored figures); needed with ``command_relabeling`` above 0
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
        mirror: bool = False,
        mirror_maps: Any = None,
        command_relabeling: float = 0.0,
        relabel_spec: Any = None,
    ) -> None:
        extra_key, extra_dim = self._configure(observation_space, action_space, mirror, mirror_maps,
                                               command_relabeling, relabel_spec)
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=optimize_memory_usage,
                         handle_timeout_termination=handle_timeout_termination,
                         extra_info_key=extra_key, extra_dim=extra_dim)
        self._make_tensors()

    def _configure(self, observation_space: spaces.Space, action_space: spaces.Space, mirror: bool, mirror_maps: Any,
                   command_relabeling: float, relabel_spec: Any) -> tuple[str | None, int]:
        """Check and keep the augmentations' figures.

        :return: the stored figures' info key and size (``None, 0`` without relabelling)
        """
        name = type(self).__name__
        if not isinstance(mirror, bool):
            raise ValueError(f"{name}: mirror must be True or False, got {mirror!r}")
        if isinstance(command_relabeling, bool) or not (
            isinstance(command_relabeling, (int, float)) and 0.0 <= command_relabeling <= 1.0
        ):
            raise ValueError(f"{name}: command_relabeling must be a fraction in [0, 1], got {command_relabeling!r}")
        self.mirror, self.command_relabeling = mirror, float(command_relabeling)
        self.mirror_maps: tuple[np.ndarray, ...] | None = None
        if mirror:
            if mirror_maps is None:
                raise ValueError(f"{name}(mirror=True) needs mirror_maps (CrossQ reads them from the env's "
                                 "mirror_maps attribute)")
            self.mirror_maps = mirror_arrays(mirror_maps)
            check_mirror_arrays(self.mirror_maps, observation_space, action_space, f"{name}(mirror=True)")
        self.relabel_spec = None
        extra_key, extra_dim = None, 0
        if self.command_relabeling > 0.0:
            what = f"{name}(command_relabeling={self.command_relabeling})"
            if relabel_spec is None:
                raise ValueError(f"{what} needs relabel_spec (CrossQ reads it from the env's command_relabeling "
                                 "attribute: the HoneyBadger TrackXY envs have one)")
            index = np.asarray(relabel_spec.command_index)
            obs_dim = int(np.prod(observation_space.shape))  # type: ignore[arg-type]
            if index.ndim != 1 or index.size == 0 or index.min() < 0 or index.max() >= obs_dim:
                raise ValueError(f"{what}: the command's observation indices must lie in range({obs_dim}), got "
                                 f"{index}")
            stored_size = int(relabel_spec.STORED_SIZE)
            probe = np.asarray(relabel_spec.rewards(np.zeros((1, stored_size)), np.zeros((1, index.size))))
            if probe.shape != (1,):
                raise ValueError(f"{what}: command_relabeling.rewards must return one reward per row, got "
                                 f"{probe.shape}")
            self.relabel_spec = relabel_spec
            extra_key, extra_dim = relabel_spec.INFO_KEY, stored_size
        return extra_key, extra_dim

    @classmethod
    def adopt(cls, buffer: TensorReplayBuffer, mirror: bool | None = None, mirror_maps: Any = None,
              command_relabeling: float | None = None, relabel_spec: Any = None) -> "AugmentedReplayBuffer":
        """Make a loaded :class:`TensorReplayBuffer` (an older version's, or another augmentation's) one of this
        class, in place: its transitions are kept, not copied.

        :param buffer: the buffer
        :param mirror: as the constructor (None: this class's default)
        :param mirror_maps: as the constructor
        :param command_relabeling: as the constructor (None: this class's default)
        :param relabel_spec: as the constructor
        :return: the same buffer
        :raises ValueError: if relabelling needs figures the buffer did not store
        """
        given = {"mirror": mirror, "command_relabeling": command_relabeling}
        mirror, share = (keyword_default(cls, name, {k: v for k, v in given.items() if v is not None})
                         for name in ("mirror", "command_relabeling"))
        former = buffer.__class__
        buffer.__class__ = cls
        try:
            extra_key, extra_dim = buffer._configure(buffer.observation_space, buffer.action_space, bool(mirror),
                                                     mirror_maps, float(share or 0.0), relabel_spec)
            if extra_dim and (buffer.extra_info_key != extra_key or buffer.extra_dim != extra_dim):
                raise ValueError(f"this replay buffer was saved without the figures command relabelling needs "
                                 f"(info[{extra_key!r}]); relabel only new transitions by starting a new buffer")
        except ValueError:
            buffer.__class__ = former
            raise
        buffer._make_tensors()
        return buffer

    def _make_tensors(self) -> None:
        self._mirror = None if self.mirror_maps is None else mirror_tensors(self.mirror_maps, self.device)
        if self.relabel_spec is not None:
            self._relabel_index = th.as_tensor(np.asarray(self.relabel_spec.command_index), dtype=th.long)
            self._relabel_scale = th.as_tensor(np.asarray(self.relabel_spec.command_obs_scale), dtype=th.float32)

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        for name in ("_mirror", "_relabel_index", "_relabel_scale"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self._make_tensors()

    def sample_tensors(self, batch_size: int, with_extras: bool = False) -> tuple[th.Tensor, ...]:
        """An augmented batch (:meth:`TensorReplayBuffer.sample_tensors`): relabelled, then mirrored.

        :param batch_size: Number of transitions
        :param with_extras: Also return the rows' stored figures
        :return: ``(observations, actions, next_observations, rewards, not_dones)`` (then ``extras``)
        """
        if self.relabel_spec is None:
            batch = super().sample_tensors(batch_size, with_extras)
        else:
            batch = super().sample_tensors(batch_size, with_extras=True)
            obs, _, next_obs, rewards, _, stored = batch
            self._relabel(obs, next_obs, rewards, stored)
            if not with_extras:
                batch = batch[:5]
        if self._mirror is not None:
            obs, actions, next_obs = self._mirrored(batch[0], batch[1], batch[2])
            batch = (obs, actions, next_obs, *batch[3:])
        return batch

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """SB3's sample, augmented as :meth:`sample_tensors`.

        :param batch_size: Number of transitions
        :param env: Must be None: a normalised observation has no mirror image, and a relabelled command and
            reward would have to be normalised as the stored ones were
        :return: The batch
        """
        if env is not None:
            raise ValueError(f"{type(self).__name__} does not work with VecNormalize")
        obs, actions, next_obs, rewards, not_dones = self.sample_tensors(batch_size)
        return ReplayBufferSamples(obs, actions, next_obs, 1.0 - not_dones, rewards)

    def _relabel(self, obs: th.Tensor, next_obs: th.Tensor, rewards: th.Tensor, stored: th.Tensor) -> None:
        """Give a ``command_relabeling`` share of the batch's rows a new command and its reward, in place.

        :param obs: Observations ``(B, obs_dim)`` of a freshly gathered batch
        :param next_obs: Next observations ``(B, obs_dim)``
        :param rewards: Rewards ``(B, 1)``
        :param stored: The rows' stored figures ``(B, STORED_SIZE)``
        """
        rows = th.nonzero(th.rand(rewards.shape[0]) < self.command_relabeling).squeeze(1)
        n = int(rows.numel())
        if n == 0:
            return
        uniform = th.rand(n, int(self._relabel_index.numel()), dtype=th.float64)
        commands = np.asarray(self.relabel_spec.commands(uniform.numpy()), dtype=np.float64)
        new_rewards = self.relabel_spec.rewards(stored[rows].double().cpu().numpy(), commands)
        observed = (th.as_tensor(commands, dtype=th.float32) * self._relabel_scale).to(obs.device)
        rows = rows.to(obs.device)
        where = (rows.unsqueeze(1), self._relabel_index.to(obs.device).unsqueeze(0))  # the rows' command block
        obs[where] = observed
        next_obs[where] = observed
        rewards[rows, 0] = th.as_tensor(np.asarray(new_rewards), dtype=th.float32, device=rewards.device)

    def _mirrored(self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor
                  ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Each transition as given or, with probability 1/2, mirrored (the same rows for all three).

        :param obs: Observations ``(B, obs_dim)``
        :param actions: Actions ``(B, action_dim)``, in [-1, 1]
        :param next_obs: Next observations ``(B, obs_dim)``
        :return: the three
        """
        obs_perm, obs_sign, action_perm, action_sign = self._mirror  # type: ignore[misc]
        flip = th.rand(actions.shape[0], 1, device=actions.device) < 0.5
        return (
            th.where(flip, obs[:, obs_perm] * obs_sign, obs),
            th.where(flip, actions[:, action_perm] * action_sign, actions),
            th.where(flip, next_obs[:, obs_perm] * obs_sign, next_obs),
        )


class MirrorReplayBuffer(AugmentedReplayBuffer):
    """Mirrored replay: :class:`AugmentedReplayBuffer` with ``mirror=True`` (each sampled transition mirrored
    left-right with probability 1/2, by the env's ``mirror_maps``). From a config::

        replay_buffer_class: MirrorReplayBuffer

    :param args: as :class:`AugmentedReplayBuffer`
    :param mirror: Mirror the samples (the point of this class)
    :param kwargs: as :class:`AugmentedReplayBuffer` (``command_relabeling`` too)
    """

    def __init__(self, *args: Any, mirror: bool = True, **kwargs: Any) -> None:
        super().__init__(*args, mirror=mirror, **kwargs)


class CommandRelabelingReplayBuffer(AugmentedReplayBuffer):
    """Command relabelling: :class:`AugmentedReplayBuffer` with ``command_relabeling=0.5`` (half of each sampled
    batch read under a new command drawn as the env draws them, its reward recomputed by the env's
    ``command_relabeling``). From a config, with mirrored replay too::

        replay_buffer_class: CommandRelabelingReplayBuffer
        replay_buffer_kwargs: "dict(command_relabeling=0.5, mirror=True)"

    :param args: as :class:`AugmentedReplayBuffer`
    :param command_relabeling: Share of each batch relabelled
    :param kwargs: as :class:`AugmentedReplayBuffer`
    """

    def __init__(self, *args: Any, command_relabeling: float = 0.5, **kwargs: Any) -> None:
        super().__init__(*args, command_relabeling=command_relabeling, **kwargs)
