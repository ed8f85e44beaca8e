"""A fork server for robot processes: one interpreter imports the robot's code once, then forks a
process per robot.

Starting a robot as a fresh interpreter costs 0.15-0.23 s of CPU (the interpreter, numpy, zenoh
and the robot's own modules); 256 robots on two cores need more than 30 s for that alone. A fork
of an interpreter that has already imported all of it costs a few milliseconds, and the children
share its pages copy-on-write. Every robot is still its own process, with its own Zenoh session,
pid, session id (``setsid``), log file and exit code, and it dies with the spawner.

The spawner forks only while it is single-threaded: ``fork`` copies only the calling thread, so
a thread holding a lock at that moment would leave the child deadlocked. Zenoh starts its
threads with the first session (the spawner opens none), and OpenBLAS is told to start none
(``OPENBLAS_NUM_THREADS=1``, set by :class:`Spawner`; robots do only tiny linear algebra).

Protocol, one JSON object per line. Launcher -> spawner (stdin): ``{"name", "argv", "log"}``,
fork ``swarm <argv>`` with stdout and stderr appended to ``log``. Spawner -> launcher (stdout):
``{"name", "pid"}`` (or ``{"name", "error"}``) for each request, and ``{"pid", "exit_code"}``
when a child ends (``exit_code`` as :mod:`subprocess` reports it: negative for a signal). The
spawner exits when its stdin closes; its children then get SIGTERM (their parent-death signal).
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

from .process import die_with_parent

#: Seconds the launcher waits for the spawner to answer a fork request.
SPAWN_TIMEOUT_S = 30.0
#: Seconds the spawner gets to exit once its stdin is closed.
CLOSE_TIMEOUT_S = 5.0
#: Seconds between looks at a child orphaned by the spawner's death (nobody reports its exit).
ORPHAN_POLL_S = 0.05


# --- the spawner process -----------------------------------------------------------------------


def serve_spawner() -> int:
    """Fork a robot process per request on stdin until stdin closes (``swarm spawner``)."""
    from . import cli, node  # noqa: F401  imported once here, shared by every child
    from .estimators import get_estimator

    get_estimator("paper")  # the default localizer (the others load on first use in the child)
    requests, replies = sys.stdin.buffer.fileno(), sys.stdout.buffer
    wake_r, wake_w = os.pipe()
    for fd in (wake_r, wake_w):
        os.set_blocking(fd, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # a handler, so SIGCHLD writes to wake_w
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the launcher's to handle

    def reply(message: dict) -> None:
        replies.write(json.dumps(message).encode() + b"\n")
        replies.flush()

    pending = b""
    while True:
        readable, _, _ = select.select([requests, wake_r], [], [])
        if wake_r in readable:
            while _drain(wake_r):
                pass
            for pid, code in _reap():
                reply({"pid": pid, "exit_code": code})
        if requests in readable:
            data = os.read(requests, 65536)
            if not data:
                return 0
            pending += data
            *lines, pending = pending.split(b"\n")
            for line in lines:
                request = json.loads(line)
                try:
                    pid = _fork(request["argv"], request["log"], close=(wake_r, wake_w))
                except OSError as exc:
                    reply({"name": request["name"], "error": str(exc)})
                else:
                    reply({"name": request["name"], "pid": pid})


def _drain(fd: int) -> bool:
    try:
        return bool(os.read(fd, 4096))
    except BlockingIOError:
        return False


def _reap() -> list[tuple[int, int]]:
    ended = []
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return ended
        if pid == 0:
            return ended
        ended.append((pid, os.waitstatus_to_exitcode(status)))


def _fork(argv: list[str], log: str, close: tuple[int, ...]) -> int:
    """Fork a child that runs ``swarm <argv>``; the parent gets its pid."""
    threads = len(os.listdir("/proc/self/task"))  # native threads too, not only Python's
    if threads != 1:  # see the module docstring
        raise OSError(f"the spawner has {threads} threads; it forks only with one")
    log_fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    ready_r, ready_w = os.pipe()
    pid = os.fork()
    if pid:
        os.close(log_fd)
        os.close(ready_w)
        os.read(ready_r, 1)  # until the child has its own session and its parent-death signal
        os.close(ready_r)
        return pid
    code = 1
    try:
        os.close(ready_r)
        die_with_parent()
        os.close(ready_w)
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a fresh interpreter
        for fd in close:
            os.close(fd)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        os.close(devnull)
        os.close(log_fd)
        from . import cli

        sys.argv = ["swarm", *argv]
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # the child must reach os._exit: never return into the spawner's loop
        traceback.print_exc()
    finally:
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


# --- the launcher's end ------------------------------------------------------------------------


class SpawnedProcess:
    """A robot forked by a :class:`Spawner`: the part of :class:`subprocess.Popen` the launcher uses."""

    def __init__(self, spawner: Spawner, pid: int) -> None:
        self.spawner, self.pid = spawner, pid

    @property
    def returncode(self) -> int | None:
        return self.poll()

    def poll(self) -> int | None:
        return self.spawner.exit_code(self.pid)

    def wait(self, timeout: float | None = None) -> int:
        code = self.spawner.wait_exit(self.pid, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
        return code

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:  # never signal a pid that may have been reused
            os.kill(self.pid, signum)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Spawner:
    """Starts ``swarm spawner`` (behind a host's shell prefix) and forks robots through it."""

    def __init__(self, prefix: list[str], log_path: Path) -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        with open(log_path, "ab") as log:
            self.popen = subprocess.Popen(
                [*prefix, sys.executable, "-m", "swarm.cli", "spawner"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, env=env, preexec_fn=die_with_parent,
            )
        self._changed = threading.Condition()
        self._started: dict[str, int | str] = {}  # name -> pid, or the reason it could not fork
        self._exits: dict[int, int] = {}
        self._gone = False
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
        if self._gone and not _exists(pid):
            return -signal.SIGTERM  # orphaned by the spawner's death: its parent-death signal
        return None

    def _read(self) -> None:
        for line in self.popen.stdout:
            message = json.loads(line)
            with self._changed:
                if "exit_code" in message:
                    self._exits[message["pid"]] = message["exit_code"]
                else:
                    self._started[message["name"]] = message.get("pid", message.get("error"))
                self._changed.notify_all()
        with self._changed:
            self._gone = True
            self._changed.notify_all()

    def close(self) -> None:
        """End the spawner (after its children: any left get SIGTERM from their parent's death)."""
        try:
            self.popen.stdin.close()
        except OSError:
            pass
        try:
            self.popen.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self._reader.join(CLOSE_TIMEOUT_S)


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
