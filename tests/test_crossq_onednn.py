"""CrossQ's oneDNN route for its updates' matrix products: taken only where it is float32, only inside the updates,
and the same update to float32 round-off."""

import threading

import gymnasium as gym
import pytest
import torch as th

from sb3_crossq_loco import CrossQ
from sb3_crossq_loco.crossq import onednn
from sb3_crossq_loco.crossq.onednn import (
    FLOAT32_TOLERANCE,
    onednn_is_float32,
    onednn_matmuls,
    relative_error,
    resolve_use_onednn,
)

SMALL = dict(learning_starts=64, batch_size=32, policy_kwargs=dict(net_arch=[32, 32]), defaults_from=None,
             use_compile=False)


def test_the_check_tells_bfloat16_products_from_float32_ones():
    generator = th.Generator().manual_seed(1)
    a, b = th.randn(256, 256, generator=generator), th.randn(256, 256, generator=generator)
    exact = a.double() @ b.double()
    assert relative_error(a @ b, exact) < FLOAT32_TOLERANCE / 10
    # what oneDNN would give if it rounded the inputs to bfloat16
    assert relative_error(a.bfloat16().float() @ b.bfloat16().float(), exact) > FLOAT32_TOLERANCE * 10


def test_the_route_is_set_inside_the_block_only_and_put_back_after_an_error():
    matmul = th.backends.mkldnn.matmul
    before = matmul.fp32_precision
    with onednn_matmuls(False):
        assert matmul.fp32_precision == before
    with pytest.raises(RuntimeError, match="inside"):
        with onednn_matmuls(True):
            assert matmul.fp32_precision == "bf16"
            raise RuntimeError("inside")
    assert matmul.fp32_precision == before


def test_overlapping_blocks_of_two_threads_put_back_the_setting_the_first_found():
    matmul = th.backends.mkldnn.matmul
    before = matmul.fp32_precision
    entered, release = threading.Event(), threading.Event()

    def other_thread():
        with onednn_matmuls(True):
            entered.set()
            release.wait(10)

    thread = threading.Thread(target=other_thread)
    with onednn_matmuls(True):
        thread.start()
        assert entered.wait(10)
    # the main thread's block closed first: the other thread's is still open, so the route stays
    assert matmul.fp32_precision == "bf16"
    release.set()
    thread.join(10)
    assert matmul.fp32_precision == before


def test_what_each_setting_means(monkeypatch):
    cpu, paper = th.device("cpu"), 256 * 256 * 256  # the paper's critic: 256 x 256 over a joint batch of 256
    with pytest.raises(ValueError, match="use_onednn must be True, False or 'auto', got 'yes'"):
        resolve_use_onednn("yes", cpu, paper)
    assert resolve_use_onednn(False, cpu, paper) is False
    assert resolve_use_onednn(True, th.device("cuda"), paper) is False
    monkeypatch.setattr(onednn, "onednn_is_float32", lambda: True)
    monkeypatch.setattr(onednn, "cpu_vendor", lambda: "GenuineIntel")
    assert resolve_use_onednn("auto", cpu, paper) is False  # MKL is fast on Intel's CPUs
    assert resolve_use_onednn(True, cpu, paper) is True
    monkeypatch.setattr(onednn, "cpu_vendor", lambda: "AuthenticAMD")
    assert resolve_use_onednn("auto", cpu, paper) is True
    assert resolve_use_onednn("auto", cpu, 64 * 32 * 32) is False  # small networks: MKL's calls are cheaper
    assert resolve_use_onednn(True, cpu, 64 * 32 * 32) is True
    # a model's largest product: its critic's widest layer over the joint batch
    wide = CrossQ("MlpPolicy", "Pendulum-v1", **{**SMALL, "policy_kwargs": dict(net_arch=[256, 256]),
                                                "batch_size": 128})
    assert wide._onednn is True and CrossQ("MlpPolicy", "Pendulum-v1", **SMALL)._onednn is False
    monkeypatch.setattr(onednn, "onednn_is_float32", lambda: False)  # a CPU where oneDNN would round to bfloat16
    assert resolve_use_onednn("auto", cpu, paper) is False
    assert resolve_use_onednn(True, cpu, paper) is False
    with pytest.raises(ValueError, match="use_onednn"):
        CrossQ("MlpPolicy", "Pendulum-v1", use_onednn="always", **SMALL)


@pytest.mark.skipif(not onednn_is_float32(), reason="oneDNN's products are not float32 on this CPU: never routed")
def test_an_update_by_onednn_equals_one_by_mkl_to_float32_round_off():
    # the paper's networks (torch takes oneDNN only for products of some size)
    model = CrossQ("MlpPolicy", gym.make("Pendulum-v1"), seed=3, **{**SMALL, "policy_kwargs": dict(net_arch=[256, 256]),
                                                                   "batch_size": 128, "learning_starts": 128})
    model.learn(128)  # the random steps only
    batch = model._sample_batch(128)
    noise = th.randn(2, *batch[1].shape, generator=th.Generator().manual_seed(7))
    start = {name: value.clone() for name, value in model.policy.state_dict().items()}
    grads = []
    for routed in (False, True):
        model.policy.load_state_dict(start)
        with onednn_matmuls(routed), th.no_grad():
            model.engine.critic_grad(*batch, model._ent_coef(), noise[0])
            model.engine.actor_grad(batch[0], model._ent_coef(), noise[1])
        grads.append({f"{net}.{name}": p.grad.clone() for net in ("actor", "critic")
                      for name, p in getattr(model, net).named_parameters()})
    plain, by_onednn = grads
    assert any(not th.equal(plain[name], by_onednn[name]) for name in plain)  # another library's products...
    for name, grad in plain.items():  # ... the same gradients to round-off (the bound of tests/test_crossq_fused.py)
        assert (by_onednn[name] - grad).abs().max() <= 1e-4 * grad.abs().max() + 1e-8, name


def test_a_loaded_model_decides_the_route_on_the_machine_that_loads_it(tmp_path, monkeypatch):
    model = CrossQ("MlpPolicy", "Pendulum-v1", use_onednn=True, **SMALL)
    model.save(tmp_path / "model.zip")
    monkeypatch.setattr(onednn, "onednn_is_float32", lambda: False)
    loaded = CrossQ.load(tmp_path / "model.zip")
    assert loaded.use_onednn is True and loaded._onednn is False
