"""Crash-safe checkpoints of an on-robot session: model, optimisers, replay buffer and counters.

Layout of a checkpoint directory::

    checkpoints/
      buffer/transitions_000000000-000001000.npy   replay rows of transitions [0, 1000), written once
      buffer/transitions_000001000-000002000.npy
      step_000002000-u000001000/model.zip          SB3 zip: policy, optimisers, entropy coefficient, counters
      step_000002000-u000001000/state.json         step, counters, the buffer chunks it needs, checksums

(``step_<env steps>-u<gradient updates>``: the last checkpoint of a session may hold the same steps as the one
before it, with the updates done since.)

The replay buffer only grows during a session (transition ``g`` sits in ring row ``g % buffer_size``), so each
checkpoint writes only the rows since the previous one as a new chunk file and lists every chunk it needs:
the cost of a checkpoint is that of one interval, not of the whole buffer. Every file is written to a
temporary name, fsynced and renamed; a checkpoint directory is assembled under a temporary name and renamed
into place last, then its parent directory is fsynced. A crash at any moment leaves either the new checkpoint
complete or no trace of it that :meth:`CheckpointManager.latest` would pick (leftover temporary files are
removed at the next start; a checkpoint whose checksums do not match is renamed ``broken-...`` and skipped).
"""

from __future__ import annotations

import json
import os
import shutil
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Checkpoint", "CheckpointError", "CheckpointManager"]

FORMAT = 1
_TMP = ".tmp-"


class CheckpointError(RuntimeError):
    """A checkpoint directory holds no usable checkpoint (the message says what is wrong)."""


@dataclass(frozen=True)
class Checkpoint:
    """A complete checkpoint on disk.

    :param path: its directory (``.../step_<step>``)
    :param state: the contents of its ``state.json``
    """

    path: Path
    state: dict[str, Any]

    @property
    def step(self) -> int:
        """The env steps it was written at."""
        return int(self.state["step"])

    @property
    def transitions(self) -> int:
        """The transitions stored in the replay buffer by then: the env steps, but for those a session refused to
        learn from (a non-finite reading; checkpoints of older versions stored every step).
        """
        return int(self.state.get("transitions", self.state["step"]))

    @property
    def model_path(self) -> Path:
        """Its SB3 model zip (``CrossQ.load`` reads it)."""
        return self.path / self.state["model"]["file"]

    def buffer_rows(self) -> list[tuple[int, np.ndarray]]:
        """The replay rows it holds, as ``(first transition, rows)`` pieces in order.

        :return: the pieces (only transitions still in the ring: the last ``buffer_size`` ones)
        """
        root = self.path.parent
        first_kept = self.transitions - int(self.state["buffer"]["buffer_size"])
        pieces = []
        for chunk in self.state["buffer"]["chunks"]:
            start, stop = int(chunk["start"]), int(chunk["stop"])
            if stop <= first_kept:
                continue
            rows = np.load(root / chunk["file"])
            skip = max(0, first_kept - start)
            pieces.append((start + skip, rows[skip:]))
        return pieces


def _crc32(path: Path) -> int:
    crc = 0
    with open(path, "rb") as f:
        while block := f.read(1 << 22):
            crc = zlib.crc32(block, crc)
    return crc


def _fsync(path: Path) -> None:
    """Flush a file or a directory (its entries) to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[Any], None]) -> None:
    """Write a file atomically: ``write(file)`` into a temporary file beside it, fsync, rename, fsync the folder.

    :param path: the file to (re)place
    :param write: called with the open binary file
    """
    path = Path(path)
    tmp = path.with_name(f"{_TMP}{path.name}-{os.getpid()}")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync(path.parent)


class CheckpointManager:
    """Write, find, verify and prune the checkpoints of one session (see the module docstring for the layout).

    :param directory: the checkpoint directory (created if missing)
    :param keep: how many complete checkpoints to keep (the newest ones; at least 1)
    """

    def __init__(self, directory: str | Path, keep: int = 3) -> None:
        if keep < 1:
            raise ValueError(f"keep must be at least 1, got {keep}")
        self.directory = Path(directory)
        self.keep = int(keep)
        self.directory.mkdir(parents=True, exist_ok=True)
        (self.directory / "buffer").mkdir(exist_ok=True)
        self._chunks: list[dict[str, Any]] = []
        self.last_write_seconds = 0.0
        self.last_size_bytes = 0
        #: the newer checkpoints the last :meth:`latest` passed over: ``{"name", "step", "reason"}`` each
        self.passed_over: list[dict[str, Any]] = []

    # ------------------------------------------------------------------------------------------ reading
    def complete(self) -> list[Path]:
        """The directories of complete-looking checkpoints (renamed into place), oldest first."""
        found = []
        for path in self.directory.glob("step_*"):
            if path.is_dir() and (path / "state.json").is_file():
                try:
                    step, updates = path.name[len("step_"):].split("-u")
                    found.append((int(step), int(updates), path))
                except ValueError:
                    continue
        return [path for _, _, path in sorted(found)]

    def verify(self, path: Path) -> Checkpoint:
        """Read a checkpoint and check every file it needs against its recorded size and CRC-32.

        :param path: the checkpoint directory
        :return: the checkpoint
        :raises CheckpointError: naming the first missing or damaged file
        """
        try:
            state = json.loads((path / "state.json").read_text())
        except (OSError, ValueError) as error:
            raise CheckpointError(f"{path}: unreadable state.json ({error})") from error
        if state.get("format") != FORMAT:
            raise CheckpointError(f"{path}: unknown checkpoint format {state.get('format')!r}")
        files = [(path / state["model"]["file"], state["model"])]
        files += [(self.directory / chunk["file"], chunk) for chunk in state["buffer"]["chunks"]]
        for file, record in files:
            if not file.is_file():
                raise CheckpointError(f"{path}: missing {file}")
            if file.stat().st_size != record["size"] or _crc32(file) != record["crc32"]:
                raise CheckpointError(f"{path}: {file} is damaged (size or CRC-32 differs from state.json)")
        return Checkpoint(path, state)

    def latest(self, accept: Callable[[Checkpoint], str | None] | None = None) -> Checkpoint | None:
        """The newest checkpoint that verifies (and that ``accept`` accepts); newer ones that do not are renamed
        ``broken-<name>`` (kept for a post-mortem, never picked again) and listed in :attr:`passed_over`.

        :param accept: a check of a verified checkpoint's contents: None to accept it, else why not (e.g. its weights
            are not finite)
        :return: the checkpoint, or None if there is none
        """
        self.passed_over = []
        for path in reversed(self.complete()):
            try:
                checkpoint = self.verify(path)
                refusal = accept(checkpoint) if accept is not None else None
                if refusal is None:
                    return checkpoint
                raise CheckpointError(f"{path}: {refusal}")
            except CheckpointError as error:
                self.passed_over.append({"name": path.name, "step": int(path.name[len("step_"):].split("-u")[0]),
                                         "reason": str(error)})
                path.rename(path.with_name(f"broken-{path.name}-{int(time.time())}"))
        return None

    def adopt(self, checkpoint: Checkpoint) -> None:
        """Continue after ``checkpoint`` (a resume): the next checkpoint extends its buffer chunks.

        :param checkpoint: the checkpoint resumed from
        """
        self._chunks = [dict(chunk) for chunk in checkpoint.state["buffer"]["chunks"]]

    @property
    def buffered_until(self) -> int:
        """The first transition not yet written to a chunk."""
        return int(self._chunks[-1]["stop"]) if self._chunks else 0

    # ------------------------------------------------------------------------------------------ writing
    def clean_temporaries(self) -> None:
        """Remove what an interrupted write left behind (temporary files and directories)."""
        for path in [*self.directory.glob(f"{_TMP}*"), *(self.directory / "buffer").glob(f"{_TMP}*")]:
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)

    def write(
        self,
        step: int,
        rows: np.ndarray,
        buffer_size: int,
        state: dict[str, Any],
        save_model: Callable[[Path], dict[str, Any]],
        transitions: int | None = None,
    ) -> Checkpoint:
        """Write a checkpoint at ``step`` env steps.

        :param step: env steps collected
        :param rows: the replay rows of transitions ``buffered_until .. transitions``
        :param buffer_size: the replay buffer's capacity
        :param state: JSON-serialisable session state (counters ...), stored in ``state.json``
        :param save_model: writes the model zip to the given path; returns entries to add to ``state``
            (e.g. the update count read while the model was saved)
        :param transitions: transitions stored in the buffer (None: ``step``, every step stored)
        :return: the new checkpoint
        """
        start_time = time.perf_counter()
        stored = step if transitions is None else int(transitions)
        first = self.buffered_until
        if len(rows) != stored - first:
            raise ValueError(f"expected the rows of transitions {first}..{stored} ({stored - first}), got {len(rows)}")
        chunks = [c for c in self._chunks if int(c["stop"]) > stored - buffer_size]
        if len(rows):
            name = f"buffer/transitions_{first:09d}-{stored:09d}.npy"
            atomic_write(self.directory / name, lambda f: np.save(f, np.ascontiguousarray(rows, dtype=np.float32)))
            file = self.directory / name
            chunks.append({"start": first, "stop": stored, "file": name, "size": file.stat().st_size,
                           "crc32": _crc32(file)})
        tmp = self.directory / f"{_TMP}step_{step:09d}-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        extra = save_model(tmp / "model.zip")
        _fsync(tmp / "model.zip")
        full_state = {
            "format": FORMAT,
            **state,
            **extra,
            "step": int(step),
            "transitions": stored,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "model": {"file": "model.zip", "size": (tmp / "model.zip").stat().st_size,
                      "crc32": _crc32(tmp / "model.zip")},
            "buffer": {"buffer_size": int(buffer_size), "row_dim": int(rows.shape[1]) if rows.ndim == 2 else None,
                       "chunks": chunks},
        }
        atomic_write(tmp / "state.json", lambda f: f.write(json.dumps(full_state, indent=1).encode()))
        _fsync(tmp)
        final = self.directory / f"step_{step:09d}-u{int(full_state.get('n_updates', 0)):09d}"
        if final.exists():  # the same steps and updates: the same checkpoint, already complete
            shutil.rmtree(tmp)
        else:
            os.replace(tmp, final)
        _fsync(self.directory)
        self._chunks = chunks
        self.prune()
        self.last_write_seconds = time.perf_counter() - start_time
        self.last_size_bytes = sum(c["size"] for c in chunks) + full_state["model"]["size"]
        return Checkpoint(final, full_state)

    def prune(self) -> None:
        """Keep the newest :attr:`keep` complete checkpoints and the buffer chunks they need; delete the rest."""
        complete = self.complete()
        for path in complete[: -self.keep]:
            shutil.rmtree(path, ignore_errors=True)
        needed = set()
        for path in complete[-self.keep :]:
            try:
                needed.update(c["file"] for c in json.loads((path / "state.json").read_text())["buffer"]["chunks"])
            except (OSError, ValueError, KeyError):
                return  # an unreadable checkpoint: delete nothing rather than something it needs
        needed.update(c["file"] for c in self._chunks)
        for file in (self.directory / "buffer").glob("transitions_*.npy"):
            if f"buffer/{file.name}" not in needed:
                file.unlink(missing_ok=True)
