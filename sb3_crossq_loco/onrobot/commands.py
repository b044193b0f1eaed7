"""Live velocity commands for a running policy: a keyboard, ``/cmd_vel``, a file, or a fixed command.

A source's :meth:`~CommandSource.command` is read before every step of :class:`~sb3_crossq_loco.onrobot.play.
PolicyPlayer`, which hands it to the env (``env.unwrapped.set_command``: the observation and the reward use it from the
next step on, clipped to the task's range). None of this imports torch.
"""

from __future__ import annotations

import math
import select
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from honeybadger_gym import constants as C

__all__ = ["CmdVelCommands", "CommandSource", "FileCommands", "FixedCommand", "KeyboardCommands", "make_commands"]

#: The ``--commands`` choices of ``play`` (or a file's path).
SOURCES = ("keyboard", "cmd_vel")


class CommandSource:
    """Where a running policy's velocity command comes from."""

    #: set when the source asks the player to stop (the keyboard's ``q``)
    quit_requested = False
    #: a live source (a keyboard, ``/cmd_vel``) is polled between the ticks, so that a new command reaches the next
    #: observation; a scheduled one (a file, a fixed command) is read once per step, at the step's time
    live = False

    def begin(self, command: tuple[float, float]) -> None:
        """The run starts under ``command`` (the env's own); a source that steps from the current command (the
        keyboard) starts there.

        :param command: (v_x, v_y), m/s.
        """

    def command(self, now: float) -> tuple[float, float] | None:
        """The command at a moment.

        :param now: seconds since the run started.
        :return: (v_x, v_y) in m/s, or None to keep the current one.
        """
        raise NotImplementedError

    def close(self) -> None:
        """Release what the source holds (a terminal mode, a thread)."""


class FixedCommand(CommandSource):
    """One command for the whole run.

    :param vx: forward velocity (m/s).
    :param vy: leftward velocity (m/s).
    """

    def __init__(self, vx: float, vy: float = 0.0) -> None:
        self.value = (float(vx), float(vy))
        if not all(math.isfinite(v) for v in self.value):
            raise ValueError(f"a command must be two finite numbers, got {self.value}")

    def command(self, now: float) -> tuple[float, float]:
        """:param now: seconds since the run started. :return: the fixed command."""
        return self.value


class FileCommands(CommandSource):
    """A schedule of commands from a text file of ``time vx vy`` lines (seconds from the start, m/s); ``#`` starts a
    comment. The command at time t is that of the last line whose time is at most t (zero before the first).

    :param path: the file.
    :raises ValueError: naming the file and the line, for a line that is not three numbers or a time that goes back.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.schedule: list[tuple[float, float, float]] = []
        for number, line in enumerate(self.path.read_text().splitlines(), start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.replace(",", " ").split()
            try:
                values = [float(p) for p in parts]
            except ValueError:
                values = []
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"{self.path}:{number}: expected 'time vx vy' (three numbers), got {line!r}")
            if self.schedule and values[0] < self.schedule[-1][0]:
                raise ValueError(f"{self.path}:{number}: time {values[0]:g} s comes before the previous line's "
                                 f"{self.schedule[-1][0]:g} s")
            self.schedule.append((values[0], values[1], values[2]))
        if not self.schedule:
            raise ValueError(f"{self.path} holds no 'time vx vy' line")

    @property
    def duration(self) -> float:
        """The last line's time (s)."""
        return self.schedule[-1][0]

    def command(self, now: float) -> tuple[float, float]:
        """:param now: seconds since the run started. :return: the scheduled command."""
        current = (0.0, 0.0)
        for t, vx, vy in self.schedule:
            if t > now:
                break
            current = (vx, vy)
        return current


class CmdVelCommands(CommandSource):
    """``geometry_msgs/Twist`` on the velocity-command topic (``/cmd_vel``), read by a transport
    (:attr:`~honeybadger_gym.real.transport.Transport.velocity_commands`): linear.x and linear.y. A topic silent for
    longer than ``timeout`` means a zero command (a teleop that died must not leave the robot walking).

    :param transport: the transport that reads the topic (the robot's own, over the same middleware).
    :param timeout: seconds of silence before the command drops to zero.
    """

    live = True

    def __init__(self, transport: Any, timeout: float = C.VELOCITY_COMMAND_TIMEOUT) -> None:
        self.transport, self.timeout = transport, float(timeout)

    def command(self, now: float) -> tuple[float, float]:
        """:param now: seconds since the run started (unused: freshness is judged on the monotonic clock).
        :return: the newest Twist's (linear.x, linear.y), or zero if it is older than ``timeout``.
        """
        latest = self.transport.velocity_commands.latest()
        if latest is None or time.monotonic() - latest.received > self.timeout:
            return (0.0, 0.0)
        vx, vy = float(latest.linear[0]), float(latest.linear[1])
        return (vx, vy) if math.isfinite(vx) and math.isfinite(vy) else (0.0, 0.0)


#: The keyboard's keys: each to (change of v_x, change of v_y) in steps, or a word.
KEYS: dict[str, tuple[int, int] | str] = {
    "w": (1, 0), "s": (-1, 0), "a": (0, 1), "d": (0, -1),
    "\x1b[A": (1, 0), "\x1b[B": (-1, 0), "\x1b[D": (0, 1), "\x1b[C": (0, -1),  # the arrow keys
    " ": "stop", "x": "stop", "q": "quit",
}
#: What the keyboard's keys do, for the console.
KEY_HELP = "keys: w/s (or up/down) v_x +-, a/d (or left/right) v_y +-, space or x stop, q quit"


class KeyboardCommands(CommandSource):
    """Keys in the console step the command: ``w``/``s`` (or the up/down arrows) v_x, ``a``/``d`` (or left/right)
    v_y, space or ``x`` stops, ``q`` asks the player to stop. The current command is shown after each key.

    :param step: the change per key press (m/s).
    :param stream: where the keys come from (default: stdin, put in cbreak mode while the source runs if it is a
        terminal, so that a key needs no Enter).
    :param show: where the current command is written (default: print to stderr).
    """

    live = True

    def __init__(self, step: float = 0.1, stream: IO[str] | None = None, show: Any = None) -> None:
        self.step = float(step)
        self.stream = stream if stream is not None else sys.stdin
        self.show = show if show is not None else (lambda text: print(text, file=sys.stderr, flush=True))
        self.value = (0.0, 0.0)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._saved_mode: Any = None
        if self.stream.isatty():
            import termios
            import tty

            self._saved_mode = termios.tcgetattr(self.stream.fileno())
            tty.setcbreak(self.stream.fileno())
        self.show(KEY_HELP)
        self._thread = threading.Thread(target=self._read, name="keyboard-commands", daemon=True)
        self._thread.start()

    def begin(self, command: tuple[float, float]) -> None:
        """Start stepping from the env's own command (a TrackX policy's v-bar, say).

        :param command: (v_x, v_y), m/s.
        """
        with self._lock:
            self.value = (round(float(command[0]), 6), round(float(command[1]), 6))

    def press(self, key: str) -> None:
        """Act on one key (what the reading thread does with each; also for scripts and tests).

        :param key: the key (a character, or an arrow key's escape sequence).
        """
        action = KEYS.get(key.lower() if len(key) == 1 else key)
        if action is None:
            return
        with self._lock:
            if action == "quit":
                self.quit_requested = True
                return
            if action == "stop":
                self.value = (0.0, 0.0)
            else:
                dx, dy = action  # type: ignore[misc]
                self.value = (round(self.value[0] + dx * self.step, 6), round(self.value[1] + dy * self.step, 6))
            vx, vy = self.value
        self.show(f"command: v_x {vx:+.2f} m/s, v_y {vy:+.2f} m/s")

    def _read(self) -> None:
        pending = ""
        while not self._stop.is_set():
            if self.stream.isatty():
                ready, _, _ = select.select([self.stream], [], [], 0.1)
                if not ready:
                    continue
            char = self.stream.read(1)
            if not char:  # end of the stream
                return
            pending += char
            if pending == "\x1b" or pending == "\x1b[":  # an arrow key's sequence is coming
                continue
            self.press(pending)
            pending = ""

    def command(self, now: float) -> tuple[float, float]:
        """:param now: seconds since the run started. :return: the command the keys set."""
        with self._lock:
            return self.value

    def close(self) -> None:
        """Stop reading and give the terminal its mode back."""
        self._stop.set()
        if self._saved_mode is not None:
            import termios

            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved_mode)
            self._saved_mode = None


def make_commands(spec: str | None, transport: Any = None, step: float = 0.1) -> CommandSource | None:
    """A command source from ``play``'s ``--commands``.

    :param spec: ``"keyboard"``, ``"cmd_vel"``, ``"VX,VY"`` (a fixed command), a file's path, or None (the task's
        own command).
    :param transport: the transport that reads ``/cmd_vel`` (``"cmd_vel"``).
    :param step: the keyboard's step (m/s).
    :return: the source, or None.
    :raises ValueError: for ``"cmd_vel"`` without a transport, or a spec that is none of these.
    """
    if spec is None:
        return None
    if spec == "keyboard":
        return KeyboardCommands(step)
    if spec == "cmd_vel":
        if transport is None:
            raise ValueError("--commands cmd_vel needs a transport that reads /cmd_vel")
        return CmdVelCommands(transport)
    parts = spec.split(",")
    if len(parts) == 2:
        try:
            values = float(parts[0]), float(parts[1])
        except ValueError:
            values = None
        if values is not None:
            return FixedCommand(*values)  # (refuses a non-finite one)
    path = Path(spec)
    if path.is_file():
        return FileCommands(path)
    raise ValueError(f"--commands {spec!r} is none of 'keyboard', 'cmd_vel', 'VX,VY' or an existing file of "
                     "'time vx vy' lines")
