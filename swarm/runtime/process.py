"""What every swarm process shares: one mailbox for its main thread, clean stop on signals, a
watchdog, dying with its parent, counted, rate-limited rejection of bad input, and output
paths checked before any work is done."""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from swarm.runtime.exits import ExitCode

#: After a stop is requested, a process that has not exited within this many seconds is ended.
STOP_GRACE_S = 4.0
#: A rejection kind is logged at most once per this many seconds.
REJECTION_LOG_INTERVAL_S = 5.0


try:  # looked up here, in the parent: a child forked from a threaded process must not dlopen
    _prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux
    _prctl = None
PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """In a fresh child of process ``parent`` (its pid, taken before the fork): start a session
    of its own (a terminal's Ctrl-C reaches only the launcher, which stops everyone in order)
    and get SIGTERM when the parent dies."""
    os.setsid()
    if _prctl is None:
        return
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # the parent died before the signal was armed; its handlers
        os.kill(os.getpid(), signal.SIGKILL)  # may still be installed here: no SIGTERM


def setup_logging(name: str) -> logging.Logger:
    """Log lines to stderr as ``name: message``."""
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format=f"%(asctime)s {name}: %(message)s")
    return logging.getLogger(name)


class Mailbox:
    """A thread-safe queue of ``(kind, *args)`` items, fed by bus callbacks and signals."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()

    def post(self, *item: Any) -> None:
        self._queue.put(item)

    def take(self, timeout_s: float | None) -> tuple | None:
        """The next item, or None after ``timeout_s`` seconds."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def drain(self) -> list[tuple]:
        """Every item already queued, without waiting."""
        items = []
        while True:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                return items


def stop_on_signals(mailbox: Mailbox) -> None:
    """Post ``("signal", signum)`` on SIGINT/SIGTERM and arm the watchdog."""

    def handler(signum, _frame) -> None:
        mailbox.post("signal", signum)
        arm_watchdog()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def arm_watchdog(grace_s: float = STOP_GRACE_S, code: int = ExitCode.WATCHDOG) -> None:
    """End the process ``grace_s`` seconds from now, whatever it is doing then.

    A stopping process may hang in a library (undeclaring with its router gone); this makes
    'stops within the grace period' a guarantee rather than a hope.
    """
    timer = threading.Timer(grace_s, lambda: os._exit(code))
    timer.daemon = True
    timer.start()


class Rejections:
    """Counts rejected input per kind and logs each kind at most once per interval."""

    def __init__(self, log: logging.Logger, interval_s: float = REJECTION_LOG_INTERVAL_S) -> None:
        self.counts: Counter[str] = Counter()
        self._log = log
        self._interval = interval_s
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()  # callers may be Zenoh threads and the main thread

    def reject(self, kind: str, detail: str) -> None:
        with self._lock:
            self.counts[kind] += 1
            count = self.counts[kind]
            now = time.monotonic()
            due = now - self._last.get(kind, -1e9) >= self._interval
            if due:
                self._last[kind] = now
        if due:
            self._log.warning("rejected %s (%d so far): %s", kind, count, detail)


class OutputPathError(ValueError):
    """An output file the run could not write: checked before anything starts, so a run's
    results are never lost to a typo at the end."""


def writable_output(path: str | Path, option: str) -> Path:
    """``path`` resolved, or :class:`OutputPathError` when its directory is missing or not
    writable, or the path is a directory."""
    resolved = Path(path).resolve()
    if resolved.is_dir():
        raise OutputPathError(f"{option} {path}: is a directory")
    if not resolved.parent.is_dir():
        raise OutputPathError(f"{option} {path}: directory {resolved.parent} does not exist")
    if not os.access(resolved.parent, os.W_OK):
        raise OutputPathError(f"{option} {path}: directory {resolved.parent} is not writable")
    if resolved.exists() and not os.access(resolved, os.W_OK):
        raise OutputPathError(f"{option} {path}: the file is not writable")
    return resolved


def output_path(text: str) -> str:
    """An argparse ``type`` for an output file: ``text`` when :func:`writable_output` takes it,
    else a usage error (exit 2) before the command does any work."""
    try:
        writable_output(text, "path")
    except OutputPathError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text
