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
(``OPENBLAS_NUM_THREADS=1``, set by :class:`services.launcher.spawner_client.Spawner`; robots do
only tiny linear algebra).

It is started as ``python -m services.spawner`` (never through the command line: the robots it
forks carry only what this module imports), and each child runs its command line through the
process table of :mod:`swarm.processes`, which the ``swarm`` command line uses too.

Protocol, one JSON object per line. Launcher -> spawner (stdin): ``{"name", "argv", "log"}``,
fork a process running ``swarm <argv>`` (a command of :data:`swarm.processes.PROCESSES`, such as
``robot --run R --id r1 ...``) with stdout and stderr appended to ``log``. Spawner -> launcher
(stdout): ``{"name", "pid"}`` (or ``{"name", "error"}``) for each request, and
``{"pid", "exit_code"}`` when a child ends (``exit_code`` as :mod:`subprocess` reports it:
negative for a signal). When its stdin closes, the spawner stops the children it still has
(SIGTERM, then SIGKILL after ``STOP_GRACE_S``), reports their exit codes and exits. The
launcher's end is :class:`services.launcher.spawner_client.Spawner`; this module holds only
what the spawner process (and so every robot) imports.
"""

from __future__ import annotations

import json
import logging
import os
import select
import signal
import sys
import time
import traceback

from swarm.runtime.exits import ExitCode
from swarm.runtime.process import STOP_GRACE_S, die_with_parent


# --- the spawner process -----------------------------------------------------------------------


def preload() -> None:
    """Import what every robot runs, once, before the first fork: the process table, the robot
    process, the built-in programs and the default localizer, found as every localizer is
    (another one loads in the robot that uses it). Each forked robot then shares these pages
    instead of making its own."""
    from swarm import processes  # noqa: F401
    from services import robot  # noqa: F401
    from swarm.core.plugins import load_localizer
    from swarm.core.programs import AgentProgram, BeaconProgram  # noqa: F401

    load_localizer("paper")


def serve_spawner() -> int:
    """Fork a robot process per request on stdin until stdin closes (``swarm spawner``)."""
    preload()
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

    pending, children = b"", set()
    while True:
        readable, _, _ = select.select([requests, wake_r], [], [])
        if wake_r in readable:
            while _drain(wake_r):
                pass
            for pid, code in _reap():
                children.discard(pid)
                reply({"pid": pid, "exit_code": code})
        if requests in readable:
            data = os.read(requests, 65536)
            if not data:
                for pid, code in _stop_children(children):
                    reply({"pid": pid, "exit_code": code})
                return ExitCode.OK
            pending += data
            *lines, pending = pending.split(b"\n")
            for line in lines:
                request = json.loads(line)
                try:
                    pid = _fork(request["argv"], request["log"], close=(wake_r, wake_w))
                except OSError as exc:
                    reply({"name": request["name"], "error": str(exc)})
                else:
                    children.add(pid)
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


def _stop_children(children: set[int]) -> list[tuple[int, int]]:
    """SIGTERM the children still running, SIGKILL those left after ``STOP_GRACE_S``; their exit
    codes. (The launcher stops its robots before it closes the spawner: normally none are left.)"""
    ended = []
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in children:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        while children and time.monotonic() < deadline:
            for pid, code in _reap():
                children.discard(pid)
                ended.append((pid, code))
            time.sleep(0.01)
    return ended


def _fork(argv: list[str], log: str, close: tuple[int, ...]) -> int:
    """Fork a child that runs the process ``argv`` names (``robot ...``); the parent gets its pid."""
    threads = len(os.listdir("/proc/self/task"))  # native threads too, not only Python's
    if threads != 1:  # see the module docstring
        raise OSError(f"the spawner has {threads} threads; it forks only with one")
    spawner = os.getpid()
    log_fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        ready_r, ready_w = os.pipe()
    except OSError:
        os.close(log_fd)
        raise
    try:
        pid = os.fork()
    except OSError:
        for fd in (log_fd, ready_r, ready_w):
            os.close(fd)
        raise
    if pid:
        os.close(log_fd)
        os.close(ready_w)
        os.read(ready_r, 1)  # until the child has its own session and its parent-death signal
        os.close(ready_r)
        return pid
    code = ExitCode.FAILED
    try:
        os.close(ready_r)
        die_with_parent(spawner)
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
        from swarm import processes

        sys.argv = ["swarm", *argv]
        code = processes.main(argv)
    except SystemExit as exc:  # argparse's usage errors (2) and --help (0)
        code = exc.code if isinstance(exc.code, int) else (ExitCode.OK if exc.code is None else ExitCode.FAILED)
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


if __name__ == "__main__":
    raise SystemExit(serve_spawner())
