"""What the operator sees during a session: a live panel (rich), a status line per second, or nothing."""

from __future__ import annotations

import contextlib
import math
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["Console", "make_console"]

Status = Callable[[], dict[str, Any]]


def _clock(seconds: float) -> str:
    minutes, seconds = divmod(int(seconds), 60)
    return f"{minutes:02d}:{seconds:02d}"


def _ms(seconds: float) -> str:
    return "-" if math.isnan(seconds) else f"{seconds * 1e3:.1f} ms"


def status_line(s: dict[str, Any]) -> str:
    """One line of the session's figures (the plain console's output, parsed by the tests).

    :param s: the session's :meth:`~sb3_crossq_loco.onrobot.OnRobotSession.status`
    :return: the line
    """
    velocity = "-" if math.isnan(s["velocity"]) else f"{s['velocity']:+.2f}"
    return (f"[{_clock(s['elapsed'])}] {s['status']} step={s['steps']}/{s['total_steps']} episodes={s['episodes']} "
            f"falls={s['falls']} safety={s['safety_triggers']} interventions={s['interventions']} "
            f"vx={velocity} overruns={s['overruns']} ({100 * s['overrun_fraction']:.2f}%) "
            f"period={_ms(s['period_mean'])} max={_ms(s['period_max'])} updates={s['updates']} utd={s['utd']:.3f} "
            f"checkpoint={s['last_checkpoint']}")


class Console:
    """No output (the base of the consoles).

    :param status: returns the session's figures
    :param every: seconds between two refreshes
    """

    #: whether the session should print its summary at the end
    prints_summary = False

    def __init__(self, status: Status, every: float = 1.0) -> None:
        self.status = status
        self.every = every

    def start(self) -> None:
        """Start showing."""

    def stop(self) -> None:
        """Stop showing (idempotent)."""

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """Stop redrawing meanwhile (the real env's reset may prompt the operator on the terminal)."""
        yield


class PlainConsole(Console):
    """A status line every ``every`` seconds on stdout (a log file, a CI job, a terminal without rich).

    :param status: returns the session's figures
    :param every: seconds between two lines
    """

    prints_summary = True

    def __init__(self, status: Status, every: float = 1.0) -> None:
        super().__init__(status, every)
        self._stop = threading.Event()
        self._quiet = threading.Event()
        self._thread = threading.Thread(target=self._run, name="console", daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            if not self._quiet.is_set():
                print(status_line(self.status()), flush=True)

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """No status lines meanwhile (the operator's prompt stays the last line)."""
        self._quiet.set()
        try:
            yield
        finally:
            self._quiet.clear()

    def start(self) -> None:
        """Start printing."""
        self._thread.start()

    def stop(self) -> None:
        """Print a last line and stop."""
        if self._thread.is_alive():
            self._stop.set()
            self._thread.join()
            print(status_line(self.status()), flush=True)


class RichConsole(Console):
    """A live panel (``rich.live``) refreshed ``1 / every`` times a second: elapsed time, steps, forward velocity,
    falls, safety triggers, interventions, tick overruns and period, updates and the achieved UTD, the last
    checkpoint; the keys that matter (Ctrl-C) at the bottom.

    :param status: returns the session's figures
    :param every: seconds between two refreshes
    """

    prints_summary = True

    def __init__(self, status: Status, every: float = 0.25) -> None:
        super().__init__(status, min(every, 0.25))
        self._live: Any = None

    def _render(self) -> Any:
        from rich.panel import Panel
        from rich.table import Table

        s = self.status()
        table = Table.grid(padding=(0, 2))
        table.add_column(justify="right", style="bold")
        table.add_column()
        overrun_style = "red" if s["overrun_fraction"] > 0.01 else "green"
        utd_style = "red" if s["steps"] > 0 and s["utd"] < 0.95 and s["status"] == "learning" else "green"
        velocity = "-" if math.isnan(s["velocity"]) else f"{s['velocity']:+.2f} m/s"
        rows = [
            ("elapsed", _clock(s["elapsed"])),
            ("status", s["status"]),
            ("steps", f"{s['steps']:,} / {s['total_steps']:,}  ({s['episodes']} episodes)"),
            ("forward velocity", velocity + "  (last second)"),
            ("falls", f"[bold]{s['falls']}[/]   safety triggers {s['safety_triggers']}   "
                      f"interventions {s['interventions']}"),
            ("tick overruns", f"[{overrun_style}]{s['overruns']} ({100 * s['overrun_fraction']:.2f}%)[/]   "
                              f"period {_ms(s['period_mean'])} (max {_ms(s['period_max'])})"),
            ("updates", f"{s['updates']:,}   UTD [{utd_style}]{s['utd']:.3f}[/]"),
            ("mean return", "-" if math.isnan(s["ep_rew_mean"]) else f"{s['ep_rew_mean']:.1f}"),
            ("last checkpoint", f"step {s['last_checkpoint']:,}"),
        ]
        for name, value in rows:
            table.add_row(name, value)
        return Panel(table, title="CrossQ on-robot session",
                     subtitle="Ctrl-C: damp, save a checkpoint and quit", border_style="blue")

    def start(self) -> None:
        """Start the live panel."""
        from rich.live import Live

        # transient: taken off the screen when paused (the operator's prompt) or stopped; printed once at the end
        self._live = Live(get_renderable=self._render, refresh_per_second=1.0 / self.every, transient=True)
        self._live.start()

    def _take_down(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

    def stop(self) -> None:
        """Stop, and print the panel a last time."""
        if self._live is not None:
            terminal = self._live.console
            self._take_down()
            terminal.print(self._render())

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """Take the panel off the screen meanwhile (the operator's prompt and answer must stay readable)."""
        running = self._live is not None
        self._take_down()
        try:
            yield
        finally:
            if running:
                self.start()


def make_console(mode: str, status: Status, every: float = 1.0) -> Console:
    """The console of a session.

    :param mode: ``"rich"``, ``"plain"`` or ``"none"``
    :param status: returns the session's figures
    :param every: seconds between two refreshes (plain lines)
    :return: the console (not started)
    """
    if mode == "rich":
        try:
            import rich.live  # noqa: F401
        except ImportError:  # pragma: no cover - rich is a dependency
            print("rich is not installed: plain status lines instead", file=sys.stderr)
            return PlainConsole(status, every)
        return RichConsole(status)
    if mode == "plain":
        return PlainConsole(status, every)
    if mode == "none":
        return Console(status, every)
    raise ValueError(f"unknown console {mode!r}: expected 'rich', 'plain' or 'none'")
