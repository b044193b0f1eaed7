"""The ``realtime`` plugin: a failed wall-clock test says how loaded the machine was, and only such a test."""

import os

import pytest
import realtime_plugin

THROWAWAY = """
import pytest

@pytest.mark.realtime
def test_ticks():
    assert False, "missed ticks"

@pytest.mark.realtime
def test_on_time():
    pass

def test_logic():
    assert False, "a plain failure"
"""


@pytest.mark.parametrize("load, steal, verdict", [
    (12.0, 0.0, "overloaded or stalled: rerun on a quiet machine"),
    (0.3, 0.0, "neither overloaded nor stalled"),
    (0.3, 0.5, "overloaded or stalled: rerun on a quiet machine"),  # a quiet machine the hypervisor froze
])
def test_a_failed_realtime_test_reports_the_load_the_steal_and_the_verdict(pytester, monkeypatch, load, steal, verdict):
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    clock = iter([100.0, 100.0 + steal] * 2)  # before and after each of the two failing realtime tests
    monkeypatch.setattr(realtime_plugin, "_steal_seconds", lambda: next(clock))
    pytester.makepyfile(THROWAWAY)
    result = pytester.runpytest("-p", "realtime_plugin")
    result.assert_outcomes(passed=1, failed=2)
    out = result.stdout.str()
    assert (f"The 1-minute load average was {load:.1f} before it and {load:.1f} after, on 2 CPUs, and the hypervisor "
            f"took {steal:.2f} s of CPU time from the machine while it ran (steal)") in out
    summary = out[out.index("realtime tests that failed, and the machine's load"):out.index("short test summary info")]
    assert f"test_ticks: load average {load:.1f} on 2 CPUs, steal {steal:.2f} s ({verdict})" in summary
    assert "test_logic" not in summary and "test_on_time" not in summary  # unmarked, or passed: no note
    assert out.count("This test holds a wall-clock loop") == 1


def test_the_steal_is_read_from_proc_stat():
    steal = realtime_plugin._steal_seconds()
    if not os.path.exists("/proc/stat"):
        assert steal is None
    else:
        assert steal is not None and steal >= 0.0


def test_no_failed_realtime_test_means_no_section(pytester):
    pytester.makepyfile(THROWAWAY.replace('assert False, "missed ticks"', "pass"))
    result = pytester.runpytest("-p", "realtime_plugin")
    result.assert_outcomes(passed=2, failed=1)
    assert "the machine's load" not in result.stdout.str()
