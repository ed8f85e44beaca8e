"""The launcher's end of a spawner (:mod:`services.spawner` is the other end): robots forked by
one interpreter per host instead of started as fresh interpreters, each still its own process.

:class:`Spawner` starts ``python -m services.spawner`` behind a host's shell prefix and asks it,
one JSON line per robot, to fork ``swarm <argv>``; :class:`SpawnedProcess` is the part of
:class:`subprocess.Popen` the launcher uses (``poll``, ``wait``, ``send_signal``, ``kill``),
answered from the exit codes the spawner reports.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from swarm.runtime.process import STOP_GRACE_S, die_with_parent

#: Seconds the launcher waits for a spawner to answer a fork request.
SPAWN_TIMEOUT_S = 30.0
#: Seconds a spawner gets to stop what is left of its children and exit once its stdin closes.
SPAWNER_CLOSE_S = 2 * STOP_GRACE_S + 2.0
#: Seconds between looks at a robot orphaned by its spawner's death (nobody reports its exit).
ORPHAN_POLL_S = 0.05


class SpawnedProcess:
    """A robot forked by a :class:`Spawner`: the part of :class:`subprocess.Popen` the launcher uses."""

    def __init__(self, spawner: Spawner, pid: int) -> None:
        self.spawner, self.pid = spawner, pid

    def poll(self) -> int | None:
        return self.spawner.exit_code(self.pid)

    def wait(self, timeout: float | None = None) -> int:
        code = self.spawner.wait_exit(self.pid, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
        return code

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:  # never signal a pid whose exit is known (it may be reused)
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:
                pass  # reaped by the spawner; its exit code is on the way

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Spawner:
    """Starts ``python -m services.spawner`` (behind a host's shell prefix) and forks robots through it."""

    def __init__(self, prefix: list[str], log_path: Path) -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")  # see services/spawner.py: fork single-threaded
        with open(log_path, "ab") as log:
            self.popen = subprocess.Popen(
                [*prefix, sys.executable, "-m", "services.spawner"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=log, env=env, preexec_fn=functools.partial(die_with_parent, os.getpid()),
            )
        self._changed = threading.Condition()
        self._started: dict[str, int | str] = {}  # name -> pid, or the reason it could not fork
        self._exits: dict[int, int] = {}
        self._gone = False
        self.closing = False
        self._reader = threading.Thread(target=self._read, name="spawner-replies", daemon=True)
        self._reader.start()

    def spawn(self, name: str, argv: list[str], log_path: Path) -> SpawnedProcess:
        """Fork ``swarm <argv>`` as process ``name``; returns once it has a pid."""
        request = json.dumps({"name": name, "argv": argv, "log": str(log_path)}).encode() + b"\n"
        with self._changed:
            self._started.pop(name, None)
        try:
            self.popen.stdin.write(request)
            self.popen.stdin.flush()
        except (BrokenPipeError, ValueError):
            raise RuntimeError(f"the spawner has exited (code {self.popen.poll()}); cannot start {name}") from None
        with self._changed:
            if not self._changed.wait_for(lambda: name in self._started or self._gone, SPAWN_TIMEOUT_S):
                raise RuntimeError(f"the spawner did not start {name} within {SPAWN_TIMEOUT_S:.0f} s")
            started = self._started.get(name)
        if not isinstance(started, int):
            raise RuntimeError(f"the spawner could not start {name}: {started or 'it exited'}")
        return SpawnedProcess(self, started)

    @property
    def died(self) -> bool:
        """The spawner process ended while the launcher still needed it."""
        return not self.closing and self.popen.poll() is not None

    def exit_code(self, pid: int) -> int | None:
        with self._changed:
            return self._exit_code(pid)

    def wait_exit(self, pid: int, timeout: float | None) -> int | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._changed:
            while self._exit_code(pid) is None:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                step = left
                if self._gone:  # nobody reports exits any more: look again now and then
                    step = ORPHAN_POLL_S if left is None else min(left, ORPHAN_POLL_S)
                self._changed.wait(step)
            return self._exit_code(pid)

    def _exit_code(self, pid: int) -> int | None:
        if pid in self._exits:
            return self._exits[pid]
        if self._gone and not process_running(pid):
            return -signal.SIGTERM  # orphaned by the spawner's death: its parent-death signal
        return None

    def _read(self) -> None:
        try:
            for line in self.popen.stdout:
                try:
                    message = json.loads(line)
                except ValueError:
                    continue  # not the protocol (a library writing to stdout): never fatal
                with self._changed:
                    if "exit_code" in message:
                        self._exits[message["pid"]] = message["exit_code"]
                    else:
                        if "pid" in message:  # a pid the kernel reused: its old exit is not this one's
                            self._exits.pop(message["pid"], None)
                        self._started[message["name"]] = message.get("pid", message.get("error"))
                    self._changed.notify_all()
        finally:
            with self._changed:
                self._gone = True
                self._changed.notify_all()

    def close(self) -> None:
        """End the spawner: it stops the children it still has, reports them and exits."""
        self.closing = True
        try:
            self.popen.stdin.close()
        except OSError:
            pass
        try:
            self.popen.wait(SPAWNER_CLOSE_S)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self._reader.join(SPAWNER_CLOSE_S)
        self.popen.stdout.close()


def process_running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie has ended: only its parent has not reaped it)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z"
