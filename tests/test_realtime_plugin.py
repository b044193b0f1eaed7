"""The ``realtime`` plugin: a failed wall-clock test says how loaded the machine was, and only such a test."""

import os

import pytest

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


@pytest.mark.parametrize("load, verdict", [(12.0, "overloaded: rerun on a quiet machine"), (0.3, "not overloaded")])
def test_a_failed_realtime_test_reports_the_load_and_the_verdict(pytester, monkeypatch, load, verdict):
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    pytester.makepyfile(THROWAWAY)
    result = pytester.runpytest("-p", "realtime_plugin")
    result.assert_outcomes(passed=1, failed=2)
    out = result.stdout.str()
    assert f"The 1-minute load average was {load:.1f} before it and {load:.1f} after, on 2 CPUs" in out
    summary = out[out.index("realtime tests that failed, and the machine's load"):out.index("short test summary info")]
    assert f"test_ticks: load average {load:.1f} on 2 CPUs ({verdict})" in summary
    assert "test_logic" not in summary and "test_on_time" not in summary  # unmarked, or passed: no note
    assert out.count("This test holds a wall-clock loop") == 1


def test_no_failed_realtime_test_means_no_section(pytester):
    pytester.makepyfile(THROWAWAY.replace('assert False, "missed ticks"', "pass"))
    result = pytester.runpytest("-p", "realtime_plugin")
    result.assert_outcomes(passed=2, failed=1)
    assert "the machine's load" not in result.stdout.str()
