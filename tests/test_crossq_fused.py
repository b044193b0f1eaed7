"""The hand-written critic and actor updates (``sb3_crossq_loco.crossq.fused``) equal the autograd ones."""

import warnings

import numpy as np
import pytest
import torch as th
from helpers import SpacesOnly, fixed_batches
from stable_baselines3.common.logger import Logger

from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.crossq import engine as engine_module
from sb3_crossq_loco.crossq import fused

OBS_DIM, ACT_DIM, BATCH = 9, 4, 48


def spaces_only():
    return SpacesOnly(OBS_DIM, ACT_DIM)


def make_batches(n, seed=0):
    """Batches ``(obs, actions, next_obs, rewards, not_dones)``, with a constant feature (as a velocity command)."""
    batches = fixed_batches(n, BATCH, OBS_DIM, ACT_DIM, seed, constant_feature=True)
    return [(obs, actions, next_obs, rewards, 1.0 - dones) for obs, actions, next_obs, dones, rewards in batches]


def make_model(policy_kwargs, cls=CrossQ, **kwargs):
    model = cls(
        "MlpPolicy",
        spaces_only(),
        learning_rate=3e-3,
        batch_size=BATCH,
        learning_starts=0,
        policy_delay=2,
        seed=0,
        policy_kwargs=policy_kwargs,
        **kwargs,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def run(model, batches):
    """Feed the batches; return the logged critic loss after each update."""
    losses = []
    for i, batch in enumerate(batches):
        model._sample_batch = lambda batch_size, b=batch: (*b, model.gamma)
        th.manual_seed(100 + i)
        model.train(gradient_steps=1, batch_size=BATCH)
        model._record_train_stats()
        losses.append(model.logger.name_to_value["train/critic_loss"])
    return losses


def max_state_error(a, b):
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    return max((sa[k].double() - sb[k].double()).abs().max().item() for k in sa)


CONFIGS = {
    "batch_norm_phase": dict(net_arch=[32, 32]),
    "batch_renorm_active": dict(net_arch=[32, 32], renorm_warmup_steps=1),
    "norm_batch_norm_three_layers_three_critics": dict(net_arch=[24, 40, 24], n_critics=3, norm="batch_norm"),
    "batch_renorm_tight_clips": dict(net_arch=[32, 32], renorm_warmup_steps=1, renorm_rmax=1.1, renorm_dmax=0.1),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_fused_critic_update_equals_autograd(name):
    """Same losses, parameters, running statistics and step counters after 6 updates (3 of them with the actor),
    both updates hand-written against both by autograd."""
    ours = make_model(CONFIGS[name])
    ref = make_model(CONFIGS[name], use_fused_critic=False, use_fused_actor=False)
    assert ours.engine.fused_critic and ours.engine.fused_actor
    assert not ref.engine.fused_critic and not ref.engine.fused_actor
    ref.policy.load_state_dict(ours.policy.state_dict())
    batches = make_batches(6)
    for expected, actual in zip(run(ref, batches), run(ours, batches)):
        assert actual == pytest.approx(expected, rel=1e-5)
    assert max_state_error(ref, ours) < 2e-5
    assert (
        [n.n_updates for n in ours.critic.norms]
        == [n.n_updates for n in ref.critic.norms]
        == [6] * len(ours.critic.norms)
    )
    # the actor's norms count its training-mode passes: one per actor update (3)
    n_actor_norms = len(ours.actor.norms)
    assert [n.n_updates for n in ours.actor.norms] == [n.n_updates for n in ref.actor.norms] == [3] * n_actor_norms
    if "renorm_warmup_steps" in CONFIGS[name]:
        assert all(n._renorm_active for n in ours.critic.norms)


def test_fused_gradient_matches_autograd_directly():
    """One call of critic_loss_and_grad: loss and every parameter gradient as autograd's, to float32 round-off."""
    model = make_model(dict(net_arch=[32, 32], renorm_warmup_steps=2))
    critic = model.critic
    obs, actions, next_obs, rewards, not_dones = make_batches(1)[0]
    x = th.cat([th.cat([obs, next_obs]), th.cat([actions, actions.flip(0)])], dim=1)

    def target(next_q):
        return rewards + not_dones * 0.99 * next_q.min(dim=0).values

    for _ in range(3):  # the third call renormalises
        state = {k: v.clone() for k, v in critic.state_dict().items()}
        all_q = critic.q_values(x, train=True)
        loss = 0.5 * ((all_q[:, :BATCH] - target(all_q[:, BATCH:].detach())) ** 2).mean(dim=(1, 2)).sum()
        critic.flat_grad.zero_()
        loss.backward()
        expected_grad = critic.flat_grad.clone()
        expected_state = {k: v.clone() for k, v in critic.state_dict().items()}
        critic.load_state_dict(state)
        steps = critic.norm_steps()
        with th.no_grad():
            fused_loss = fused.critic_loss_and_grad(critic, x, BATCH, target)
        assert critic.norm_steps() == steps  # the caller advances the counters
        critic.advance_norms()
        assert fused_loss.item() == pytest.approx(loss.item(), rel=1e-6)
        scale = expected_grad.abs().max().item()
        assert (critic.flat_grad - expected_grad).abs().max().item() < 1e-5 * scale
        for key, value in critic.state_dict().items():
            assert th.allclose(value.double(), expected_state[key].double(), rtol=1e-5, atol=1e-6), key


#: a left-right mirror of the test spaces (permutations and signs that are involutions, as a robot's are)
MIRROR = (th.tensor([0, 2, 1, 4, 3, 6, 5, 8, 7]), th.tensor([-1.0, 1, 1, -1, -1, 1, 1, 1, 1]),
          th.tensor([1, 0, 3, 2]), th.tensor([1.0, 1, -1, -1]))


def _actor_case(warmup, equal_critics=False, low_clamp=False, mirror=False):
    model = make_model(dict(net_arch=[32, 32], renorm_warmup_steps=warmup))
    actor, critic = model.actor, model.critic
    if mirror:  # the symmetric actor (as symmetric_actor=True makes it from an env's mirror maps)
        actor.set_mirror(MIRROR)
        model.engine.configure(compile_now=False)
    with th.no_grad():
        actor.log_std.bias[:2] = 4.0  # above LOG_STD_MAX: clamped
        if low_clamp:
            actor.log_std.bias[2] = -25.0  # below LOG_STD_MIN
        if equal_critics:
            for param in critic.parameters():
                param[1:] = param[:1]
        for norm in critic.norms:  # running statistics away from their initial (0, 1)
            norm.ra_mean.normal_(0, 0.3)
            norm.ra_var.uniform_(0.5, 2.0)
    return model


def _actor_both_ways(model, call):
    """The autograd loss, log-probabilities, gradients and state after it, then the hand-written ones from the
    same starting state."""
    actor, critic = model.actor, model.critic
    obs, ent_coef = make_batches(1)[0][0], th.tensor(0.3)
    noise = th.randn(BATCH, ACT_DIM, generator=th.Generator().manual_seed(call))
    state = {k: v.clone() for k, v in actor.state_dict().items()}
    loss, log_prob = model._actor_loss(obs, ent_coef, noise)
    actor.flat_grad.zero_()
    loss.backward()
    expected = (loss.item(), log_prob.detach(), {n: p.grad.clone() for n, p in actor.named_parameters()},
                {k: v.clone() for k, v in actor.state_dict().items()})
    actor.load_state_dict(state)
    steps = actor.norm_steps()
    with th.no_grad():
        fused_loss, fused_log_prob = fused.actor_loss_and_grad(actor, critic, obs, ent_coef, noise)
    assert actor.norm_steps() == steps  # the caller advances the counters
    actor.advance_norms()
    return expected, (fused_loss.item(), fused_log_prob, {n: p.grad for n, p in actor.named_parameters()},
                      actor.state_dict())


@pytest.mark.parametrize("warmup,equal_critics,mirror", [(10**6, False, False), (1, False, False), (1, True, False),
                                                         (10**6, False, True), (1, False, True)],
                         ids=["batch_norm", "renorm", "tied_critics", "symmetric", "symmetric_renorm"])
def test_fused_actor_gradient_matches_autograd_directly(warmup, equal_critics, mirror):
    """One call of actor_loss_and_grad: loss, log-probabilities, every actor gradient and the running statistics
    as autograd's, in the batch-norm phase and with renormalisation, with log-stds above the clamp (their gradient
    is zero) and with tied critics (the first one takes the gradient, as in ``min``)."""
    model = _actor_case(warmup, equal_critics, mirror=mirror)
    assert model.engine.fused_actor
    for call in range(3):  # with warm-up 1, the later calls renormalise
        (loss, log_prob, grads, state), (f_loss, f_log_prob, f_grads, f_state) = _actor_both_ways(model, call)
        assert f_loss == pytest.approx(loss, rel=1e-5, abs=1e-6)
        assert th.allclose(f_log_prob, log_prob, rtol=1e-5, atol=1e-5)
        for name, grad in grads.items():
            assert (f_grads[name] - grad).abs().max().item() <= 1e-4 * grad.abs().max().item() + 1e-8, name
        assert f_grads["log_std.weight"][:2].abs().max().item() == 0.0  # the clamped rows
        for key, value in state.items():
            assert th.allclose(f_state[key].double(), value.double(), rtol=1e-5, atol=1e-6), key
        assert all(n._renorm_active == (warmup == 1 and call > 0) for n in model.actor.norms)


def test_fused_actor_below_the_log_std_clamp():
    """At the lower clamp (std = e^-20) float32 autograd adds two terms of size noise / std that cancel in exact
    arithmetic (the Gaussian term of log pi does not depend on the mean) and leaves percent-level round-off in the
    mean's gradient; the hand-written gradient leaves them out. The clamped row gets no log-std gradient, the
    loss and log-probabilities agree, and the mean's gradient agrees to that round-off."""
    model = _actor_case(10**6, low_clamp=True)
    (loss, log_prob, grads, _), (f_loss, f_log_prob, f_grads, _) = _actor_both_ways(model, 0)
    assert f_loss == pytest.approx(loss, rel=1e-5) and th.allclose(f_log_prob, log_prob, rtol=1e-5, atol=1e-5)
    assert f_grads["log_std.weight"][:3].abs().max().item() == grads["log_std.weight"][:3].abs().max().item() == 0
    assert (f_grads["mu.bias"] - grads["mu.bias"]).abs().max() <= 0.1 * grads["mu.bias"].abs().max()


def test_equality_test_detects_a_wrong_variance(monkeypatch):
    """The comparison is sensitive: the biased batch variance (divide by M, not M - 1) is caught."""
    original = fused._normalise

    def biased(norm, h, layer):
        m = h.shape[-2]
        original(norm, h * np.sqrt((m - 1) / m) + h.mean(dim=-2, keepdim=True) * (1 - np.sqrt((m - 1) / m)), layer)
        layer.h = h

    ours = make_model(CONFIGS["batch_norm_phase"])
    ref = make_model(CONFIGS["batch_norm_phase"], use_fused_critic=False)
    ref.policy.load_state_dict(ours.policy.state_dict())
    monkeypatch.setattr(fused, "_normalise", biased)
    batches = make_batches(2)
    run(ref, batches)
    run(ours, batches)
    assert max_state_error(ref, ours) > 1e-4


class OwnLossCrossQ(CrossQ):
    """A subclass with its own critic loss: it must get the autograd path, which calls that loss."""

    def _critic_loss(self, *args, **kwargs):
        return 2.0 * super()._critic_loss(*args, **kwargs)


class OwnActorLossCrossQ(CrossQ):
    """A subclass with its own actor loss: it must get the autograd actor update, which calls that loss."""

    def _actor_loss(self, *args, **kwargs):
        loss, log_prob = super()._actor_loss(*args, **kwargs)
        return 2.0 * loss, log_prob


def _subclass(cls):
    return make_model(dict(net_arch=[32, 32]), cls=cls)


@pytest.mark.parametrize(
    "factory, critic, actor",
    [
        (lambda: make_model(dict(net_arch=[32, 32])), True, True),
        (lambda: make_model(dict(net_arch=[32, 32], activation_fn=th.nn.Tanh)), False, False),
        (lambda: make_model(dict(net_arch=[32, 32], batch_norm=False)), False, False),
        (lambda: make_model(dict(net_arch=[32, 32], actor_batch_norm=False)), True, False),
        (lambda: make_model(dict(net_arch=[32, 32]), use_fused_critic=False), False, True),
        (lambda: make_model(dict(net_arch=[32, 32]), use_fused_actor=False), True, False),
        (lambda: make_model(dict(net_arch=[32, 32]), use_sde=True), True, False),
        (lambda: make_model(dict(net_arch=[32, 32]), use_compile=True), True, True),
        (lambda: _subclass(OwnLossCrossQ), False, True),
        (lambda: _subclass(OwnActorLossCrossQ), True, False),
        (lambda: _actor_case(10**6, mirror=True), True, True),
    ],
    ids=["default", "tanh", "no_norm", "no_actor_norm", "critic_disabled", "actor_disabled", "sde", "compiled",
         "own_loss", "own_actor_loss", "symmetric_actor"],
)
def test_fused_path_only_where_it_applies(factory, critic, actor):
    model = factory()
    assert (model.engine.fused_critic, model.engine.fused_actor) == (critic, actor)


def test_a_subclass_actor_loss_is_the_one_trained():
    """The doubled actor loss of a subclass reaches the logger: its autograd update ran, not the hand-written one."""
    plain, doubled = make_model(dict(net_arch=[32, 32])), _subclass(OwnActorLossCrossQ)
    doubled.policy.load_state_dict(plain.policy.state_dict())
    batches = make_batches(2)
    actor_losses = []
    for model in (plain, doubled):
        run(model, batches)
        actor_losses.append(model.logger.name_to_value["train/actor_loss"])
    assert actor_losses[1] == pytest.approx(2 * actor_losses[0], rel=1e-5)


def test_fused_path_survives_save_and_load(tmp_path):
    model = make_model(dict(net_arch=[32, 32]))
    run(model, make_batches(2))
    model.save(tmp_path / "model.zip")
    loaded = CrossQ.load(tmp_path / "model.zip", env=spaces_only())
    loaded.set_logger(Logger(folder=None, output_formats=[]))
    assert loaded.engine.fused_critic and loaded.engine.fused_actor
    batches = make_batches(2, seed=1)
    assert run(loaded, batches) == pytest.approx(run(model, batches), rel=1e-6)


@pytest.mark.parametrize("fused_updates", [True, False])
def test_module_zero_grad_does_not_cut_the_gradients_loose(fused_updates):
    """``Module.zero_grad()`` sets every parameter's ``.grad`` to None; the next update still trains (the
    gradients are bound back to the flat buffer the optimizer steps), exactly as without it."""
    flags = dict(use_fused_critic=fused_updates, use_fused_actor=fused_updates)
    ours, ref = make_model(CONFIGS["batch_norm_phase"], **flags), make_model(CONFIGS["batch_norm_phase"], **flags)
    ref.policy.load_state_dict(ours.policy.state_dict())
    ours.policy.zero_grad()
    assert ours.actor.mu.weight.grad is None and ours.critic.linears[0].weight.grad is None
    batches = make_batches(4)
    assert run(ours, batches) == pytest.approx(run(ref, batches), rel=1e-6)
    assert max_state_error(ref, ours) == 0.0
    assert (ours.actor.mu.weight - make_model(CONFIGS["batch_norm_phase"]).actor.mu.weight).abs().max() > 0


# shapes of its own each (no other test compiles them, and one case's graphs cannot stand in for another's):
# renormalisation from the second update on, from the first (warm-up 0), and a model with code of its own (as past
# dynamo's recompile limit)
@pytest.mark.parametrize("width, warmup, own_code", [(40, 1, False), (36, 0, False), (44, 1, True)])
def test_precompiling_compiles_on_copies_and_the_first_update_finds_the_code(width, warmup, own_code):
    """``engine.precompile`` (what the on-robot learner does while the robot collects its warm-up steps) compiles on
    copies of the networks and a made-up batch of the buffer's layout: the model's weights, running statistics and
    the global random state are as before, the first real updates, before and after renormalisation starts, compile
    nothing more and equal those of a model compiled at its first update."""
    from torch._dynamo.utils import counters

    config = dict(net_arch=[width, width], renorm_warmup_steps=warmup)
    # the reference compiles at its first update: the same code, so the same updates (with renormalisation from
    # the first update, compiled and eager ones can part by more than round-off where a clip flips)
    model, reference = make_model(config), make_model(config, use_compile=True)
    model.engine.own_code = own_code
    reference.policy.load_state_dict(model.policy.state_dict())
    rng = np.random.default_rng(0)
    for _ in range(100):
        obs, next_obs = rng.normal(size=(2, 1, OBS_DIM)).astype(np.float32)
        action, reward = rng.uniform(-1, 1, (1, ACT_DIM)).astype(np.float32), rng.normal(size=1).astype(np.float32)
        for each in (model, reference):
            each.replay_buffer.add(obs, next_obs, action, reward, np.zeros(1), [{}])
    before, random_state = {k: v.clone() for k, v in model.policy.state_dict().items()}, th.get_rng_state()
    assert not model.engine.compiled
    assert model.engine.precompile(BATCH) > 0.0 and model.engine.compiled
    assert all(th.equal(before[k], v) for k, v in model.policy.state_dict().items())
    assert th.equal(th.get_rng_state(), random_state) and model._n_updates == 0
    graphs = counters["stats"]["unique_graphs"]
    th.manual_seed(1)
    model.train(gradient_steps=4, batch_size=BATCH)  # the critic 4 times, the actor twice
    assert all(norm._renorm_active for norm in model.critic.norms)
    assert counters["stats"]["unique_graphs"] == graphs
    th.manual_seed(1)
    reference.train(gradient_steps=4, batch_size=BATCH)
    assert max_state_error(reference, model) < 1e-6


def test_compiled_updates_equal_the_eager_ones():
    """``use_compile=True`` compiles the hand-written updates: same losses, parameters, running statistics and step
    counters as eager mode over 6 updates, through the start of renormalisation (a second compiled graph)."""
    config = CONFIGS["batch_renorm_active"]
    compiled, eager = make_model(config, use_compile=True), make_model(config, use_compile=False)
    assert compiled.engine.compiled and compiled.engine.fused_critic and compiled.engine.fused_actor
    assert not eager.engine.compiled
    eager.policy.load_state_dict(compiled.policy.state_dict())
    batches = make_batches(6)
    for expected, actual in zip(run(eager, batches), run(compiled, batches)):
        assert actual == pytest.approx(expected, rel=1e-5)
    assert compiled.engine.compiled  # no fallback to eager happened
    assert max_state_error(eager, compiled) < 1e-5
    for net in ("critic", "actor"):
        steps = [n.n_updates for n in getattr(compiled, net).norms]
        assert steps == [n.n_updates for n in getattr(eager, net).norms] == [6 if net == "critic" else 3] * len(steps)
    assert all(n._renorm_active for n in compiled.critic.norms)


@pytest.fixture
def dynamo_only(monkeypatch):
    """Compile with the ``aot_eager`` backend: dynamo's guards, recompile limit and graph breaks are the same as
    with inductor (which ``test_compiled_updates_equal_the_eager_ones`` compiles with), without inductor's code
    generation, which takes most of a cold compile's time."""
    compile_ = th.compile
    monkeypatch.setattr(th, "compile", lambda fn, **kwargs: compile_(fn, backend="aot_eager", **kwargs))


def test_a_model_past_dynamos_recompile_limit_compiles_its_own_copies_and_stays_compiled(dynamo_only):
    """Dynamo keeps compiled graphs per code object, so every model of a process shares them, up to
    ``recompile_limit`` shapes (8; 1 here). The model whose shapes (here its network's) come past the limit
    compiles copies of its own instead of falling back to eager, and its updates are still the eager ones; the
    models compiled before are untouched."""
    with th._dynamo.config.patch(recompile_limit=1), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = make_model(dict(net_arch=[32, 32]), use_compile=True)
        run(first, make_batches(2))
        second, eager = (make_model(dict(net_arch=[24, 24]), use_compile=c) for c in (True, False))
        eager.policy.load_state_dict(second.policy.state_dict())
        batches = make_batches(4)
        for expected, actual in zip(run(eager, batches), run(second, batches)):
            assert actual == pytest.approx(expected, rel=1e-5)
        run(first, make_batches(2))
    assert not [w for w in caught if "falls back to eager" in str(w.message)]
    assert second.engine.compiled and second.engine.own_code and not second.engine.broken
    assert max_state_error(eager, second) < 1e-5
    own_code = second.engine.fused_critic_fn._torchdynamo_orig_callable.__code__
    assert own_code is not engine_module.fused_critic_pass.__code__
    assert own_code.co_code == engine_module.fused_critic_pass.__code__.co_code  # the same function
    assert first.engine.compiled and not first.engine.broken and first._n_updates == 4


def test_models_on_the_autograd_path_each_compile_their_losses_past_the_recompile_limit(dynamo_only):
    """The autograd losses are methods, so dynamo guards on the model and every model compiles them anew; without
    fullgraph the recompile limit (8; 1 here) would run the later models eagerly without a warning. Each model
    compiles copies of its own: the second model of the same shape compiles both losses, and updates as eagerly."""
    from torch._dynamo.utils import counters

    paths = dict(use_fused_critic=False, use_fused_actor=False)
    with th._dynamo.config.patch(recompile_limit=1):
        first = make_model(dict(net_arch=[32, 32]), use_compile=True, **paths)
        run(first, make_batches(2))
        graphs = counters["stats"]["unique_graphs"]
        second, eager = (make_model(dict(net_arch=[32, 32]), use_compile=c, **paths) for c in (True, False))
        eager.policy.load_state_dict(second.policy.state_dict())
        batches = make_batches(3)
        for expected, actual in zip(run(eager, batches), run(second, batches)):
            assert actual == pytest.approx(expected, rel=1e-5)
        assert counters["stats"]["unique_graphs"] - graphs == 2  # the critic's loss and the actor's
    assert second.engine.compiled and not second.engine.broken and not second.engine.fused_critic
    assert max_state_error(eager, second) < 1e-5


def test_step_counters_count_once_when_dynamo_runs_the_compiled_update_eagerly():
    """Dynamo may run a compiled function eagerly without an error (``set_stance("force_eager")``,
    ``TORCH_COMPILE_DISABLE``): the normalisation step counters still count each pass once, and the updates are
    the eager ones."""
    config = CONFIGS["batch_renorm_active"]
    compiled, eager = make_model(config, use_compile=True), make_model(config, use_compile=False)
    eager.policy.load_state_dict(compiled.policy.state_dict())
    batches = make_batches(4)
    with th.compiler.set_stance("force_eager"):
        assert run(compiled, batches) == run(eager, batches)
    assert compiled.engine.compiled
    assert compiled.critic.norm_steps() == eager.critic.norm_steps() == [4, 4, 4]
    assert compiled.actor.norm_steps() == eager.actor.norm_steps() == [2, 2, 2]
    assert max_state_error(eager, compiled) == 0.0
