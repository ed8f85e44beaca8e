"""A run's output files: claimed while the run is live, written aside, moved into place whole.

Two runs aimed at one recording would interleave their bytes and leave a file nothing can
read, so a run first claims each output path:

- :func:`claim_output` takes an exclusive ``flock`` on a lock file beside the target
  (``.<name>.lock``) and writes the run id and pid into it. The lock is the kernel's: it goes
  with the launcher's process, however that ends (a SIGKILLed launcher leaves no stale claim), and
  a second claim names the run that holds the path.
- A process writing an output writes it to :func:`partial_path` (a hidden file of its run in the
  target's directory, so the final move is a rename within one file system) and moves it over
  the target with ``os.replace`` only when it is complete (:func:`write_atomically` for small
  files). A reader of the target therefore sees the previous complete file or the new complete
  one, never a mixture; an existing file at the target is replaced when, and only when, the new
  run's file is complete.
"""

from __future__ import annotations

import fcntl
import os
from dataclasses import dataclass
from pathlib import Path

from swarm.runtime.process import OutputPathError


class OutputInUseError(OutputPathError):
    """Another live run holds the output path."""


def lock_path(target: Path) -> Path:
    """The lock file that guards ``target``: ``.<name>.lock`` in the same directory."""
    return target.with_name(f".{target.name}.lock")


def partial_path(target: Path, run: str) -> Path:
    """Where run ``run`` writes ``target`` until it is complete: ``.<stem>.<run>.partial<suffix>``
    beside it (hidden, and on the same file system, so the final ``os.replace`` is atomic)."""
    return target.with_name(f".{target.stem}.{run}.partial{target.suffix}")


@dataclass
class OutputClaim:
    """A live run's hold on one output path; :meth:`release` (or the process's end) frees it."""

    target: Path
    _fd: int

    def release(self) -> None:
        """Give the path up (idempotent); the lock file stays, empty of meaning once unlocked."""
        if self._fd >= 0:
            os.close(self._fd)  # closing the last descriptor drops the flock
            self._fd = -1


def claim_output(target: str | Path, run: str, option: str = "output") -> OutputClaim:
    """Claim ``target`` for run ``run``, or raise :class:`OutputInUseError` naming the live run that
    holds it. The descriptor is close-on-exec, so processes the run starts do not inherit it."""
    target = Path(target).resolve()
    fd = os.open(lock_path(target), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 256, 0).decode(errors="replace").split()
        os.close(fd)
        who = f"run {holder[0]} (pid {holder[1]})" if len(holder) >= 2 else "another run"
        raise OutputInUseError(f"{option} {target}: {who} is writing it; choose another path") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{run} {os.getpid()}\n".encode(), 0)
    return OutputClaim(target, fd)


def write_atomically(target: str | Path, text: str) -> None:
    """Write ``text`` to ``target`` through a temporary file beside it and one ``os.replace``: the
    target holds its old content or all of the new, never part of it."""
    target = Path(target)
    aside = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        with open(aside, "w") as out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(aside, target)
    finally:
        aside.unlink(missing_ok=True)
