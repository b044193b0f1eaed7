"""How :class:`~sb3_crossq_loco.CrossQ` computes its gradients: the update engine.

The losses are the paper's (:mod:`sb3_crossq_loco.crossq.losses`); what this module chooses is how their gradients
are computed, fast on a CPU:

- hand-written gradients (:mod:`sb3_crossq_loco.crossq.fused`, ``use_fused_critic`` / ``use_fused_actor``) where
  the networks allow (an MLP with ReLU and normalisation layers, flat observations), else autograd of the model's
  own ``_critic_loss`` / ``_actor_loss`` (a subclass that overrides one gets autograd for it);
- ``torch.compile`` of either (``use_compile``), which falls back to eager mode with a warning whenever it fails,
  so that a run is never lost to the compiler;
- the optimiser step: a fused Adam over the one flat parameter buffer is called straight (:func:`optimizer_step`).

Every path gives the same update to float32 round-off (tests/test_crossq_fused.py, tests/test_crossq_parity.py).
"""

import contextlib
import copy
import hashlib
import os
import time
import types
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch as th
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from torch import nn

from sb3_crossq_loco.crossq.buffers import TensorReplayBuffer
from sb3_crossq_loco.crossq.flat import bind_flat_grads
from sb3_crossq_loco.crossq.fused import (
    actor_loss_and_grad,
    critic_loss_and_grad,
    supports_fused_actor,
    supports_fused_critic,
)
from sb3_crossq_loco.crossq.layers import BatchRenorm
from sb3_crossq_loco.crossq.losses import joint_critic_input, td_target
from sb3_crossq_loco.crossq.policies import Actor, CrossQCritic

if TYPE_CHECKING:
    from sb3_crossq_loco.crossq.crossq import CrossQ

__all__ = ["COMPILE_AUTO_MIN_UPDATES", "COMPILE_AUTO_MIN_UPDATES_WARM", "FUSED_COMPILE_OPTIONS", "UpdateEngine",
           "auto_compile_threshold", "fused_critic_pass", "optimizer_step", "planned_updates", "warm_marker_folder",
           "zero_grad"]

COMPILE_AUTO_MIN_UPDATES = 10_000
"""With ``use_compile="auto"``, a :meth:`CrossQ.learn` call that will do at least this many updates compiles them
(a first compile takes 20 to 50 s on a 2-core CPU)."""

COMPILE_AUTO_MIN_UPDATES_WARM = 5_000
"""The same, when torch's on-disk cache already holds the compiled updates of a model like this one (this machine
compiled them before, :meth:`UpdateEngine.cache_is_warm`): loading them takes 4 to 6 s on a 2-core CPU, which 1,800
to 3,900 compiled updates of the paper's size win back (each 1.0 to 2.6 ms faster than eager)."""

FUSED_COMPILE_OPTIONS = {"cpp_wrapper": True}
"""Inductor's options for the hand-written updates on a CPU (``UpdateEngine.cpp_wrapper``). The compiled code's
wrapper (which checks the inputs, allocates the buffers and calls the kernels and the matrix products) is C++
instead of Python: at the paper's sizes each update's two calls take about 0.25 ms less, for about 2 s more to load
the compiled code from torch's cache. From torch 2.4 on the compiled call releases the GIL on entry, so a thread
beside it (the on-robot control loop) runs meanwhile."""


class UpdateEngine:
    """The gradients of one CrossQ model's critic and actor losses, by the fastest path its networks allow.

    :param model: The model (its actor, critic, loss methods, ``use_sde``)
    :param use_fused_critic: Hand-written critic gradients where the critic allows
    :param use_fused_actor: Hand-written actor gradients where the actor allows
    :param custom_critic_loss: The model's class overrides ``_critic_loss``: autograd of it, never hand-written
    :param custom_actor_loss: The same for ``_actor_loss``
    """

    def __init__(self, model: "CrossQ", use_fused_critic: bool = True, use_fused_actor: bool = True,
                 custom_critic_loss: bool = False, custom_actor_loss: bool = False) -> None:
        self.model = model
        self.use_fused_critic, self.use_fused_actor = use_fused_critic, use_fused_actor
        self.custom_critic_loss, self.custom_actor_loss = custom_critic_loss, custom_actor_loss
        #: torch.compile failed for this model on this machine: eager from then on (not saved: a loaded model tries)
        self.broken = False
        #: compile copies of the update functions that no other model shares (after dynamo's recompile limit)
        self.own_code = False
        #: compile the hand-written updates with a C++ wrapper (:data:`FUSED_COMPILE_OPTIONS`); the on-robot learner
        #: sets it to its own choice (``Learner.cpp_wrapper``: Python's on torch 2.3, whose C++ wrapper held the GIL)
        self.cpp_wrapper = True
        self._gamma: tuple[float, th.Tensor] | None = None
        self._compiled_ok: set[str] = set()  # the compiled functions that have run (the cache holds them now)
        self.configure(compile_now=False)

    def configure(self, compile_now: bool) -> None:
        """Choose the paths (hand-written or autograd) and wrap them with ``torch.compile`` if asked.

        :param compile_now: Compile (not with gSDE, nor after a failure)
        """
        model = self.model
        actor, critic = model.actor, model.critic
        self.critic_loss_fn: Any = model._critic_loss
        self.actor_loss_fn: Any = model._actor_loss
        self.fused_critic_fn: Any = fused_critic_pass
        self.fused_actor_fn: Any = actor_loss_and_grad
        self.compiled = False
        self.fused_critic = self.use_fused_critic and not self.custom_critic_loss and supports_fused_critic(critic)
        self.fused_actor = (self.use_fused_actor and not self.custom_actor_loss
                            and supports_fused_actor(actor, critic))
        if not compile_now or self.broken or model.use_sde:
            return
        self._compiled_ok = set()  # a new compile (another wrapper, own copies): its functions have not run yet
        own = _own_copy if self.own_code else (lambda fn: fn)
        options = FUSED_COMPILE_OPTIONS if self.cpp_wrapper and th.device(model.device).type == "cpu" else None
        if self.fused_critic:
            # fullgraph: a graph break or dynamo's recompile limit raises (and falls back to eager with a warning)
            # instead of running parts eagerly without a word
            self.fused_critic_fn = th.compile(own(fused_critic_pass), dynamic=False, fullgraph=True, options=options)
        else:
            # The autograd losses are methods: dynamo guards on the model, so each model compiles them anew, and
            # without fullgraph the recompile limit would run later models eagerly without a word. Each model
            # compiles copies of its own, whose caches start empty (a subclass's graph breaks stay allowed).
            self.critic_loss_fn = th.compile(_own_copy(model._critic_loss), dynamic=False)
        if self.fused_actor:
            self.fused_actor_fn = th.compile(own(actor_loss_and_grad), dynamic=False, fullgraph=True, options=options)
        else:
            self.actor_loss_fn = th.compile(_own_copy(model._actor_loss), dynamic=False)
        self.compiled = True

    def compile_if_worth(self, total_timesteps: int, reset_num_timesteps: bool) -> None:
        """``use_compile="auto"`` at a :meth:`CrossQ.learn` call: compile if the call will bring at least
        :data:`COMPILE_AUTO_MIN_UPDATES` updates after the random phase (a 4 to 20 s compile pays from there).

        :param total_timesteps: the call's env steps
        :param reset_num_timesteps: the call counts from 0 (its random phase is ``learning_starts`` steps again)
        """
        model = self.model
        if self.compiled or self.broken or model.use_sde:
            return
        random_steps = max(model.learning_starts - (0 if reset_num_timesteps else model.num_timesteps), 0)
        updates = planned_updates(model, total_timesteps - random_steps)
        # a call too short even for the warm rule does not look at the cache (hashing the networks' layout)
        if updates >= COMPILE_AUTO_MIN_UPDATES_WARM and updates >= auto_compile_threshold(self):
            if model.verbose >= 1:
                cost = ("torch's cache holds them: a few seconds" if self.cache_is_warm() else
                        "about 20 s the first time on a 2-core CPU, a few seconds from torch's cache after")
                print(f"CrossQ: compiling the updates with torch.compile (use_compile='auto'; {cost}; "
                      "use_compile=False to skip)")
            self.configure(compile_now=True)

    def cache_key(self, cpp_wrapper: bool | None = None) -> str:
        """What the compiled updates of this model are specialised to, as a short hash: torch's version, the paths
        (hand-written or autograd, the wrapper), the networks' layout and settings, the batch size and the replay
        rows' layout. Two models with the same key compile the same code.

        :param cpp_wrapper: the wrapper to compile with (``None``: :attr:`cpp_wrapper`)
        :return: the key (hex)
        """
        model = self.model
        buffer = model.replay_buffer
        wrapper = self.cpp_wrapper if cpp_wrapper is None else cpp_wrapper
        parts = (th.__version__, self.fused_critic, self.fused_actor, self.custom_critic_loss, self.custom_actor_loss,
                 wrapper, th.device(model.device).type, repr(model.actor), repr(model.critic),
                 getattr(model.actor, "mirror", None) is not None, model.batch_size, type(buffer).__name__,
                 getattr(buffer, "_row_dim", None))
        return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]

    def _warm_marker(self, cpp_wrapper: bool | None = None) -> Path | None:
        """The file that says torch's cache holds this model's compiled updates (:func:`warm_marker_folder`);
        ``None`` if torch's cache folder cannot be found.
        """
        folder = warm_marker_folder()
        return None if folder is None else folder / self.cache_key(cpp_wrapper)

    def cache_is_warm(self, cpp_wrapper: bool | None = None) -> bool:
        """Whether this machine compiled the updates of a model like this one before (a hint: torch's cache may
        have lost them since, and the compile is then a first one, slower, never wrong).

        :param cpp_wrapper: the wrapper to compile with (``None``: :attr:`cpp_wrapper`)
        :return: whether the marker of :meth:`cache_key` is in torch's cache folder
        """
        marker = self._warm_marker(cpp_wrapper)
        return marker is not None and marker.exists()

    def _note_compiled(self, name: str) -> None:
        """Count a compiled function that ran; once both updates have, leave the warm-cache marker."""
        self._compiled_ok.add(name)
        if len(self._compiled_ok) == 2:
            marker = self._warm_marker()
            if marker is not None:
                with contextlib.suppress(OSError):  # a read-only cache folder: no hint, the rule stays the cold one
                    marker.parent.mkdir(parents=True, exist_ok=True)
                    marker.touch()

    def precompile(self, batch_size: int, should_stop: Callable[[], bool] | None = None) -> float:
        """Compile the updates now, before the first one, on copies of the networks and a made-up batch: the
        model's weights, running statistics, optimisers and counters are untouched. The on-robot
        learner calls this while the robot collects its random warm-up steps. Its first real update then finds the
        compiled code, and so does the first after batch renormalisation's warm-up (the second graph): dynamo's for
        the hand-written updates, which models of the same shapes share; the compiler's on-disk cache for the
        autograd losses, which each model compiles for itself.

        Only with this package's replay buffers (flat ``Box`` observations), without gSDE or ``VecNormalize``; a
        compiler failure leaves the model eager, with ``torch.compile``'s warning, as at a first call.

        The made-up batch and noise come from a generator of their own. Torch's global generator is one for all
        threads, and dynamo puts it back as it found it around each trace, so another thread drawing from it
        meanwhile sees some of those draws again: the on-robot control loop draws its exploration noise from a
        generator of its own (:class:`~sb3_crossq_loco.onrobot.learner.ActingActor`) for this reason.

        :param batch_size: the batch size of the updates to come (the compiled code is specialised to it)
        :param should_stop: asked before each of the (up to four) compiles; once it answers True, the rest are not
            started and the model stays as it was (a compile under way cannot be interrupted)
        :return: the seconds it took (0.0 when nothing was compiled)
        """
        model = self.model
        buffer = model.replay_buffer
        if self.broken or model.use_sde or not isinstance(buffer, TensorReplayBuffer) or model._vec_normalize_env:
            return 0.0

        def stopped() -> bool:
            return should_stop is not None and should_stop()

        start = time.perf_counter()
        twin = copy.copy(model)  # writes nothing of the model's: its networks are copies, its engine its own
        twin.actor, twin.critic = copy.deepcopy(model.actor), copy.deepcopy(model.critic)
        # the model's own sampling path (its augmentation, its tensors' layout: the compiled code is specialised to
        # their strides) over made-up rows instead of the stored ones
        twin.replay_buffer = copy.copy(buffer)
        engine = UpdateEngine(twin, self.use_fused_critic, self.use_fused_actor, self.custom_critic_loss,
                              self.custom_actor_loss)
        engine.own_code, engine.cpp_wrapper = self.own_code, self.cpp_wrapper
        engine.configure(compile_now=True)
        # made-up figures from a generator of its own: the global one is the control loop's too
        generator = th.Generator(device=model.device).manual_seed(0)
        rows = th.rand(batch_size, buffer._row_dim, device=model.device, generator=generator)
        twin.replay_buffer._sample_rows = lambda _: rows  # type: ignore[method-assign]
        obs, actions, next_obs, rewards, not_dones, discounts = twin._sample_batch(batch_size)
        ent_coef = twin._ent_coef()
        # the norms still in batch renormalisation's warm-up: their second graph is the code of the updates after it
        warming_up = [m for m in (*twin.actor.modules(), *twin.critic.modules())
                      if isinstance(m, BatchRenorm) and m.renorm and not m._renorm_active]
        for renormalising in (False, True) if warming_up else (False,):
            if renormalising:
                for norm in warming_up:
                    norm._steps, norm._renorm_active = norm.warmup_steps + 1, True
            if stopped():
                return time.perf_counter() - start
            noise = th.randn(actions.shape, device=actions.device, generator=generator)
            engine.critic_grad(obs, actions, next_obs, rewards, not_dones, discounts, ent_coef, noise)
            if stopped():
                return time.perf_counter() - start
            engine.actor_grad(obs, ent_coef, th.randn(actions.shape, device=actions.device, generator=generator))
        self.broken, self.own_code = engine.broken, engine.own_code
        self.configure(compile_now=True)
        if self.own_code and not self.broken:
            # copies of the update functions start with empty caches: keep the twin's, compiled (they take the
            # networks as arguments, so they serve the model as they do the twin)
            if self.fused_critic:
                self.fused_critic_fn = engine.fused_critic_fn
            if self.fused_actor:
                self.fused_actor_fn = engine.fused_actor_fn
        return time.perf_counter() - start

    # ------------------------------------------------------------------------------------------------ the two steps
    def critic_grad(
        self,
        obs: Any,
        actions: th.Tensor,
        next_obs: Any,
        rewards: th.Tensor,
        not_dones: th.Tensor,
        discounts: float | th.Tensor,
        ent_coef: th.Tensor,
        noise: th.Tensor | None,
    ) -> th.Tensor:
        """The critic loss, its gradient left in the critic's parameters (their running statistics updated).

        :return: The critic loss
        """
        if not self.fused_critic:
            return self._call("_autograd_critic", obs, actions, next_obs, rewards, not_dones, discounts, ent_coef,
                              noise)
        critic = self.model.critic
        with th.no_grad():
            bind_flat_grads(critic)  # every gradient of the critic is overwritten: no zeroing needed
            if not isinstance(discounts, th.Tensor):
                discounts = self._discount_tensor(discounts)
            loss = self._call("fused_critic_fn", self.model.actor, critic, obs, actions, next_obs, rewards,
                              not_dones, discounts, ent_coef, noise)
            critic.advance_norms()  # the hand-written update leaves the step counters to its caller
        return loss

    def actor_grad(self, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """The actor loss, its gradient left in the actor's parameters.

        :param obs: Observations
        :param ent_coef: Entropy coefficient alpha (detached)
        :param noise: Standard normal noise of a ~ pi(o) (``None``: drawn inside, gSDE)
        :return: The actor loss and ``log pi(a|o)``, ``(B, 1)``, detached (the temperature's gradient)
        """
        if not self.fused_actor:
            return self._call("_autograd_actor", obs, ent_coef, noise)
        actor = self.model.actor
        with th.no_grad():
            bind_flat_grads(actor)  # every gradient is overwritten: no zeroing needed
            loss, log_prob = self._call("fused_actor_fn", actor, self.model.critic, obs, ent_coef, noise)
            actor.advance_norms()
        return loss, log_prob

    def _autograd_critic(self, *batch: Any) -> th.Tensor:
        """The critic loss of the model's ``_critic_loss`` (eager or compiled) and its backward."""
        critic = self.model.critic
        steps = critic.norm_steps()
        loss = self.critic_loss_fn(*batch)
        zero_grad(critic)
        loss.backward()
        if self.compiled:  # a compiled forward does not count itself (unless dynamo ran it eagerly)
            critic.advance_norms(since=steps)
        return loss

    def _autograd_actor(self, obs: Any, ent_coef: th.Tensor, noise: th.Tensor | None
                        ) -> tuple[th.Tensor, th.Tensor]:
        """The actor loss of the model's ``_actor_loss`` (eager or compiled) and its backward."""
        actor = self.model.actor
        steps = actor.norm_steps()
        loss, log_prob = self.actor_loss_fn(obs, ent_coef, noise)
        if self.compiled:
            actor.advance_norms(since=steps)
        zero_grad(actor)
        loss.backward()
        return loss, log_prob.detach()

    # ------------------------------------------------------------------------------------------------ compilation
    def _call(self, name: str, *args: Any) -> Any:
        """Call the function in attribute ``name``; if compiled and it fails (``torch.compile`` can fail at the first
        call), fall back to eager mode and call it again.
        """
        try:
            result = getattr(self, name)(*args)
            if self.compiled and name not in self._compiled_ok:
                self._note_compiled(name)
            return result
        except Exception as error:  # never lose the run to the compiler
            if not self.compiled:
                raise
            if _is_recompile_limit(error) and not self.own_code:
                # Dynamo keeps its compiled graphs per code object, shared by every model of the process, and stops
                # at ``recompile_limit`` (8) shapes: models of many sizes (a hyperparameter search) get there. This
                # model compiles its own copies of the update functions instead, whose caches start empty.
                self.own_code = True
                self.configure(compile_now=True)
                return self._call(name, *args)
            warnings.warn(f"torch.compile failed ({type(error).__name__}: {error}); CrossQ falls back to eager mode",
                          stacklevel=3)
            self.broken = True
            self.configure(compile_now=False)
            return getattr(self, name)(*args)

    def _discount_tensor(self, gamma: float) -> th.Tensor:
        """``gamma`` as a 0-dim tensor, made once: a compiled update then takes it as an input instead of baking in
        (and guarding on) its value, so models that differ only in gamma share the compiled code.
        """
        cached = self._gamma
        if cached is None or cached[0] != gamma:
            self._gamma = cached = (gamma, th.tensor(gamma, dtype=th.float32, device=self.model.device))
        return cached[1]


def fused_critic_pass(
    actor: Actor,
    critic: CrossQCritic,
    obs: th.Tensor,
    actions: th.Tensor,
    next_obs: th.Tensor,
    rewards: th.Tensor,
    not_dones: th.Tensor,
    discounts: float | th.Tensor,
    ent_coef: th.Tensor,
    noise: th.Tensor | None,
) -> th.Tensor:
    """The joint input and :func:`sb3_crossq_loco.crossq.fused.critic_loss_and_grad`: what ``use_compile`` compiles
    (a function of the networks, not of the model, so that models of the same shapes share the compiled code). Call
    under ``torch.no_grad()`` with the critic's flat gradients bound.

    :return: The critic loss (the gradients are in the critic's parameters)
    """
    x, next_log_prob = joint_critic_input(actor, critic, obs, actions, next_obs, noise)

    def target(next_q: th.Tensor) -> th.Tensor:
        return td_target(next_q, next_log_prob, rewards, not_dones, discounts, ent_coef)

    return critic_loss_and_grad(critic, x, actions.shape[0], target)


def warm_marker_folder() -> Path | None:
    """Where :class:`UpdateEngine` leaves a file per model layout whose updates torch has compiled: a folder in
    torch's own cache folder (``TORCHINDUCTOR_CACHE_DIR``, else torch's default), so that clearing the cache clears
    the markers too.

    :return: the folder (not created), or ``None`` if this torch does not say where its cache is
    """
    try:
        from torch._inductor.runtime.cache_dir_utils import default_cache_dir
    except ImportError:  # a torch without it: every cache counts as cold
        return None
    return Path(os.environ.get("TORCHINDUCTOR_CACHE_DIR") or default_cache_dir()) / "sb3_crossq_loco"


def auto_compile_threshold(engine: UpdateEngine, cpp_wrapper: bool | None = None) -> int:
    """The fewest updates from which ``use_compile="auto"`` compiles: :data:`COMPILE_AUTO_MIN_UPDATES_WARM` if
    torch's cache holds the model's compiled updates (:meth:`UpdateEngine.cache_is_warm`), else
    :data:`COMPILE_AUTO_MIN_UPDATES`.

    :param engine: the model's update engine
    :param cpp_wrapper: the wrapper the updates will be compiled with (``None``: the engine's)
    :return: the number of updates
    """
    return COMPILE_AUTO_MIN_UPDATES_WARM if engine.cache_is_warm(cpp_wrapper) else COMPILE_AUTO_MIN_UPDATES


def planned_updates(model: "CrossQ", learning_steps: int) -> float:
    """About how many updates ``learning_steps`` env steps (over all envs) after the random phase bring (with
    ``train_freq`` in episodes, unknown unless ``gradient_steps=-1``: counted as none).

    :param model: the model (its ``train_freq``, ``gradient_steps`` and number of envs)
    :param learning_steps: env steps of the learning phase
    :return: the number of updates
    """
    if model.gradient_steps < 0:
        return float(max(learning_steps, 0))
    if model.train_freq.unit != TrainFrequencyUnit.STEP:  # type: ignore[union-attr]
        return 0.0
    collected = (model.n_envs or 1) * model.train_freq.frequency  # type: ignore[union-attr]
    return max(learning_steps, 0) / collected * model.gradient_steps


def zero_grad(net: nn.Module) -> None:
    """Zero the gradients of ``net``: one ``zero_()`` on the flat gradient buffer if there is one.

    :param net: the actor or the critic
    """
    flat = getattr(net, "flat_params", None)
    if flat is None:
        net.optimizer.zero_grad(set_to_none=True)  # type: ignore[operator, union-attr]
    else:
        # Rebind in case someone set gradients to None (optimizer.zero_grad(), Module.zero_grad())
        bind_flat_grads(net)
        net.flat_grad.zero_()  # type: ignore[operator, union-attr]


def optimizer_step(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.step()``; for a fused Adam/AdamW over ONE tensor (the flat parameter buffer) the fused kernel is
    called directly, which skips ~0.1 ms of Python bookkeeping per step (same arithmetic as ``Adam.step``;
    optimizer step hooks are not called on this path).

    :param optimizer: The optimizer
    """
    groups = optimizer.param_groups
    if len(groups) == 1 and isinstance(optimizer, th.optim.Adam):
        group = groups[0]
        params = group["params"]
        if len(params) == 1 and group.get("fused") and not group["amsgrad"] and not group["maximize"]:
            param = params[0]
            state = optimizer.state.get(param)
            fused = th._fused_adamw_ if group.get("decoupled_weight_decay") else th._fused_adam_
            if state and param.grad is not None and not group.get("differentiable"):
                state["step"].add_(1)
                beta1, beta2 = group["betas"]
                fused(
                    [param],
                    [param.grad],
                    [state["exp_avg"]],
                    [state["exp_avg_sq"]],
                    [],
                    [state["step"]],
                    amsgrad=False,
                    lr=group["lr"],
                    beta1=beta1,
                    beta2=beta2,
                    weight_decay=group["weight_decay"],
                    eps=group["eps"],
                    maximize=False,
                    grad_scale=None,
                    found_inf=None,
                )
                return
    optimizer.step()


def _own_copy(fn: Any) -> Any:
    """The same function (or bound method) with a code object of its own: dynamo's cache of compiled graphs, which
    is kept per code object, starts empty for it.

    :param fn: a plain function or a bound method
    :return: the copy, bound to the same object for a method
    """
    if isinstance(fn, types.MethodType):
        return types.MethodType(_own_copy(fn.__func__), fn.__self__)
    copy = types.FunctionType(fn.__code__.replace(), fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__kwdefaults__, copy.__qualname__ = fn.__kwdefaults__, fn.__qualname__
    copy.__dict__.update(fn.__dict__)
    return copy


def _is_recompile_limit(error: BaseException | None) -> bool:
    """Whether ``error`` (or what it was raised from) is dynamo's recompile limit, hit under ``fullgraph=True``."""
    limit_error = getattr(getattr(th, "_dynamo", None), "exc", None)
    limit_error = getattr(limit_error, "FailOnRecompileLimitHit", None)
    while error is not None:
        if (limit_error is not None and isinstance(error, limit_error)) or "recompile_limit" in str(error):
            return True
        error = error.__cause__ or error.__context__
    return False
