"""Testing real swarms: launch a scenario, wait until it is ready, watch fixes and truth arrive,
inject faults, and always tear down.

    from swarm.testing import launched

    with launched(overrides=["agent.fixes=3"]) as run:
        run.wait_for_fixes(2, robot="r1")
        run.kill("r2")
        run.wait_finished()
    assert run.exit_code == 1          # a robot died: the launcher says so
    assert run.summary["crashed"][0]["name"] == "r2"

Installed as a pytest plugin too: the ``swarm_launch`` fixture starts runs (in ``tmp_path``) and
stops every one of them when the test ends, pass or fail. Runs may share one router, as runs
sharing a network would: :func:`running_router` (the ``swarm_router`` fixture) starts one that
belongs to no run, and each run joins it with ``router=ENDPOINT`` and ``insecure=True`` (that
router knows none of a run's credentials); nothing but their keys (``swarm/<run>/...``) then
keeps them apart.

    with running_router(tmp_path) as endpoint, launched(router=endpoint, insecure=True) as a, \
            launched(router=endpoint, insecure=True) as b:
        ...

Runs are secured by default (per-process credentials and the generated access-control list): a
test session that joins one from outside uses the run's service login,
``Bus(run.launcher.service_bus_config())``.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from services.launcher import Launcher, free_port
from services.launcher.plan import ProcessSpec
from services.launcher.supervision import Supervisor, wait_listening
from swarm.core.evaluate import FixRecord


class SwarmRun:
    """A running swarm (a :class:`Launcher` that has started)."""

    def __init__(self, launcher: Launcher) -> None:
        self.launcher = launcher
        self.exit_code: int | None = None
        self.summary: dict | None = None

    @property
    def run_id(self) -> str:
        return self.launcher.run_id

    @property
    def endpoint(self) -> str:
        return self.launcher.endpoint

    @property
    def record(self) -> Path:
        return self.launcher.record

    @property
    def fixes(self) -> list[FixRecord]:
        """Every fix scored so far (polls the bus first)."""
        self.launcher.poll(0.0)
        return list(self.launcher.records)

    def pid(self, name: str) -> int:
        """Process id of a robot, ``medium``, ``recorder`` or ``router``."""
        return self.launcher.children[name].process.pid

    def wait_for_fixes(self, n: int, robot: str | None = None, timeout_s: float = 60.0) -> list[FixRecord]:
        """Wait until ``n`` fixes (of ``robot``, or in all) are in; returns them."""
        deadline = time.monotonic() + timeout_s
        while True:
            got = [r for r in self.launcher.records if robot is None or r.robot == robot]
            if len(got) >= n:
                return got
            if time.monotonic() > deadline:
                raise TimeoutError(f"{len(got)} of {n} fixes{f' of {robot}' if robot else ''} within {timeout_s} s")
            if self.launcher.infrastructure_failure():
                raise RuntimeError(f"the run broke: {self.launcher.infrastructure_failure()}")
            self.launcher.poll(0.2)

    def wait_finished(self, timeout_s: float = 120.0) -> bool:
        """Wait until the medium announces the end of the run (True) or the timeout passes."""
        return self.launcher.wait_finished(timeout_s)

    def kill(self, name: str) -> None:
        """SIGKILL a process of the run (fault injection)."""
        self.launcher.signal(name, signal.SIGKILL)

    def pause(self, name: str) -> None:
        """SIGSTOP a process: it hangs, holding its sockets, until :meth:`resume`."""
        self.launcher.signal(name, signal.SIGSTOP)

    def resume(self, name: str) -> None:
        self.launcher.signal(name, signal.SIGCONT)

    def stop(self) -> int:
        """Stop every process (idempotent); returns the launcher's exit code."""
        if self.exit_code is None:
            self.exit_code = self.launcher.stop()
            self.summary = self.launcher.write_summary()
        return self.exit_code


@contextmanager
def launched(
    scenario: str | Path | None = None,
    overrides: tuple[str, ...] | list[str] = (),
    record: str | Path = "session.rrd",
    summary: str | Path | None = None,
    start_timeout_s: float = 60.0,
    **launcher_options,
) -> Iterator[SwarmRun]:
    """Launch ``scenario`` (default: the embedded demo), yield once every process is up, and
    stop everything on exit, whatever happened inside."""
    launcher = Launcher(scenario, tuple(overrides), record, summary, **launcher_options)
    run = SwarmRun(launcher)
    try:
        launcher.start(start_timeout_s)
        yield run
    finally:
        run.stop()


@contextmanager
def running_router(log_dir: str | Path, timeout_s: float = 30.0) -> Iterator[str]:
    """Start a router of no run on a free loopback port (its log in ``log_dir``); yield its
    endpoint once it listens, for runs to join (``launched(router=endpoint, insecure=True)``); stop it on exit."""
    Path(log_dir).mkdir(parents=True, exist_ok=True)
    supervisor = Supervisor(Path(log_dir))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = supervisor.start(ProcessSpec("router", "router", ("router", "--listen", endpoint)))
    try:
        wait_listening(router, endpoint, timeout_s)
        yield endpoint
    finally:
        supervisor.stop_group([router], terminate=True)


try:
    import pytest
except ImportError:  # the fixture is only for pytest users
    pytest = None

if pytest is not None:

    @pytest.fixture
    def swarm_launch(tmp_path):
        """Start swarms: ``run = swarm_launch(scenario=None, overrides=(), **options)``.

        Each run records and logs into ``tmp_path``; all are stopped when the test ends."""
        contexts = []

        def start(scenario=None, overrides=(), **options) -> SwarmRun:
            n = len(contexts)
            options.setdefault("record", tmp_path / f"session-{n}.rrd")
            options.setdefault("summary", tmp_path / f"summary-{n}.json")
            options.setdefault("log_dir", tmp_path / f"logs-{n}")
            context = launched(scenario, overrides, **options)
            run = context.__enter__()
            contexts.append(context)
            return run

        yield start
        # Every run is stopped even when stopping one fails; the first failure is raised after.
        failures = []
        for context in reversed(contexts):
            try:
                context.__exit__(None, None, None)
            except Exception as exc:  # noqa: BLE001 - kept, and raised once the others are down
                failures.append(exc)
        if failures:
            raise failures[0]

    @pytest.fixture
    def swarm_router(tmp_path):
        """The endpoint of a router of no run (:func:`running_router`), for runs started with
        ``swarm_launch(router=swarm_router, insecure=True)``; stopped when the test ends. Ask for it before
        ``swarm_launch`` (``def test_x(swarm_router, swarm_launch)``): fixtures end in reverse
        order, so the runs stop while their router still runs."""
        with running_router(tmp_path / "shared-router") as endpoint:
            yield endpoint
