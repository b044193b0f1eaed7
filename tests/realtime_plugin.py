"""A pytest plugin for the tests that hold wall-clock loops (the robot's 40 Hz, DDS, timeouts), marked
``realtime``: when one fails, its report says how loaded the machine was, so a tick missed because a dozen other
processes shared the 2 cores, or because the hypervisor stalled the whole machine (its ``steal`` time), is not read
as a regression (nor one on a quiet machine as the machine's)."""

import os

import pytest

#: The load average per CPU above which the machine counts as overloaded (the test's own loop, learner and twin
#: take up to about one CPU each).
OVERLOAD = 1.5
#: CPU time the hypervisor took from the machine during a test (``steal``, summed over its CPUs) above which the
#: machine counts as stalled (s): enough to freeze a 40 Hz loop, or the robot's 200 Hz streams, past a time-out.
STALLED = 0.1


def _cpu_load() -> tuple[float, int]:
    """The 1-minute load average and the number of CPUs this process may run on."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return os.getloadavg()[0], cpus


def _steal_seconds() -> float | None:
    """The CPU time the hypervisor has taken from this machine since boot (``steal`` in /proc/stat), or None."""
    try:
        with open("/proc/stat") as stat:
            fields = stat.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):  # not Linux, or a kernel without the field
        return None


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "realtime: runs a wall-clock loop (the robot's 40 Hz, DDS, timeouts); a failure says how loaded "
                   "the machine was")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed ``realtime`` test gets a section with the machine's load, measured before and after it: a 40 Hz
    loop that shares 2 cores with a dozen busy processes misses ticks whatever the code does, and the reader should
    be able to tell that from a regression without rerunning."""
    realtime = item.get_closest_marker("realtime") is not None
    if realtime and call.when == "setup":
        item.stash[_LOAD_BEFORE] = (*_cpu_load(), _steal_seconds())
    report = yield
    if realtime and call.when == "call" and report.failed:  # a test's call runs only after its setup
        (before, cpus, steal_before), (after, _), steal_after = item.stash[_LOAD_BEFORE], _cpu_load(), _steal_seconds()
        steal = None if steal_before is None or steal_after is None else steal_after - steal_before
        loaded = max(before, after) > OVERLOAD * cpus or (steal is not None and steal > STALLED)
        verdict = ("the machine was overloaded or stalled, so missed ticks, stale states or timeouts may be the "
                   "machine's, not the code's; rerun it on a quiet machine before reading it as a regression" if loaded
                   else "the machine was neither overloaded nor stalled, so read the failure as the code's")
        stolen = ("" if steal is None else
                  f", and the hypervisor took {steal:.2f} s of CPU time from the machine while it ran (steal)")
        note = (f"This test holds a wall-clock loop. The 1-minute load average was {before:.1f} before it and "
                f"{after:.1f} after, on {cpus} CPUs{stolen}: {verdict}.")
        report.sections.append(("realtime", note))
        item.config.stash.setdefault(_FAILED, []).append((item.nodeid, max(before, after), cpus, steal, loaded))
    return report


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """List the failed ``realtime`` tests with the load they ran under, after pytest's own summary."""
    failed = config.stash.get(_FAILED, [])
    if not failed:
        return
    terminalreporter.section("realtime tests that failed, and the machine's load")
    for nodeid, load, cpus, steal, loaded in failed:
        stolen = "" if steal is None else f", steal {steal:.2f} s"
        terminalreporter.line(f"{nodeid}: load average {load:.1f} on {cpus} CPUs{stolen}"
                              + (" (overloaded or stalled: rerun on a quiet machine)" if loaded
                                 else " (neither overloaded nor stalled)"))


_LOAD_BEFORE = pytest.StashKey[tuple[float, int, float | None]]()
_FAILED = pytest.StashKey[list[tuple[str, float, int, float | None, bool]]]()
