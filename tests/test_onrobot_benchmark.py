"""benchmarks/onrobot_session.py: the baseline update time, back to back and at the session's pace."""

import time

import torch as th


class _Model:
    """Stands in for a CrossQ model: records when each update starts and what it was asked."""

    batch_size = 7

    def __init__(self) -> None:
        self.calls: list[tuple[float, int, int, int]] = []

    def train(self, gradient_steps: int, batch_size: int) -> None:
        self.calls.append((time.perf_counter(), gradient_steps, batch_size, th.get_num_threads()))


def test_paced_updates_start_a_period_apart_and_count_no_sleep(load_benchmark):
    bench = load_benchmark("onrobot_session")
    model, period, threads = _Model(), 0.02, th.get_num_threads()
    seconds = bench._compiled_update_seconds(model, blocks=2, updates=3, period=period)
    warm, *timed = model.calls
    assert warm[1:3] == (3, 7) and [c[1:3] for c in timed] == [(1, 7)] * 6
    assert {c[3] for c in model.calls} == {1}  # on the learner's one thread
    assert th.get_num_threads() == threads  # and put back
    starts = [c[0] for c in timed]
    assert min(b - a for a, b in zip(starts, starts[1:])) >= period  # one update per period
    assert seconds < period / 4  # the sleep is not an update's time


def test_back_to_back_updates_do_not_wait(load_benchmark):
    bench = load_benchmark("onrobot_session")
    model = _Model()
    start = time.perf_counter()
    bench._compiled_update_seconds(model, blocks=2, updates=3)
    assert len(model.calls) == 7
    assert time.perf_counter() - start < 0.02 * 6  # no pacing: six paced updates would take 0.12 s at least
