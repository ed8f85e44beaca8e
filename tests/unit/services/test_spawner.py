"""The fork server: children that behave like ``subprocess.Popen`` processes of ``swarm``."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from services.launcher import free_port
from services.launcher.plan import forks_robots
from services.launcher.spawner_client import Spawner, process_running


@pytest.fixture
def spawner(tmp_path):
    spawner = Spawner([], tmp_path / "spawner.log")
    yield spawner
    spawner.close()


def parent_of(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def wait_for_log(path: Path, text: str, timeout_s: float = 30.0) -> None:
    """Readiness from the child's own log (its signal handlers are installed by then)."""
    deadline = time.monotonic() + timeout_s
    while text not in (path.read_text() if path.exists() else ""):
        assert time.monotonic() < deadline, f"{text!r} not in {path} within {timeout_s} s"
        time.sleep(0.02)


def router_argv() -> list[str]:
    """A child that runs until it is signalled: a router on a free loopback port."""
    return ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"]


def test_a_child_runs_the_command_line_and_reports_its_exit_code(spawner, tmp_path):
    ok = spawner.spawn("help", ["robot", "--help"], tmp_path / "help.log")
    bad = spawner.spawn("bad", ["robot"], tmp_path / "bad.log")  # --id is required: usage error
    assert ok.wait(30) == 0
    assert bad.wait(30) == 2
    assert "usage: swarm robot" in (tmp_path / "help.log").read_text()
    assert "--id" in (tmp_path / "bad.log").read_text()


def test_a_child_is_its_own_process_in_its_own_session(spawner, tmp_path):
    child = spawner.spawn("router", router_argv(), tmp_path / "router.log")
    assert child.poll() is None
    assert child.pid != spawner.popen.pid and parent_of(child.pid) == spawner.popen.pid
    assert os.getsid(child.pid) == child.pid  # a terminal's Ctrl-C does not reach it
    with pytest.raises(subprocess.TimeoutExpired):
        child.wait(0.2)
    child.kill()
    assert child.wait(30) == -signal.SIGKILL
    child.kill()  # a child that has ended is never signalled again (its pid may be reused)


def test_closing_the_spawner_stops_its_children_and_reports_how_they_ended(tmp_path):
    spawner = Spawner([], tmp_path / "spawner.log")
    try:
        first = spawner.spawn("first", router_argv(), tmp_path / "first.log")
        second = spawner.spawn("second", router_argv(), tmp_path / "second.log")
        wait_for_log(tmp_path / "first.log", "listening on")
        wait_for_log(tmp_path / "second.log", "listening on")
        first.send_signal(signal.SIGTERM)
        assert first.wait(30) == 0  # a clean stop, as a fresh process would make
    finally:
        spawner.close()
    assert second.wait(30) == 0  # the spawner's SIGTERM on close, and its real exit code
    with pytest.raises(ProcessLookupError):
        os.kill(second.pid, 0)


def test_children_die_with_a_killed_spawner(tmp_path):
    spawner = Spawner([], tmp_path / "spawner.log")
    try:
        child = spawner.spawn("child", router_argv(), tmp_path / "child.log")
        spawner.popen.kill()  # no chance to stop them: their parent-death signal does
        # With the spawner gone nobody reports the child's status (wait() then stands in
        # -SIGTERM for any vanished pid): what is checked is that the process is gone.
        assert child.wait(30) is not None
        assert spawner.died
    finally:
        spawner.close()
    assert not process_running(child.pid)  # gone, or a zombie of whoever adopted it


def test_robots_are_forked_only_where_pids_and_files_are_this_machine_s():
    assert forks_robots([]) and forks_robots(["ip", "netns", "exec", "lab-1"])
    assert not forks_robots(["ssh", "core.lab"])


def test_a_spawner_that_is_gone_refuses_new_children(tmp_path):
    spawner = Spawner([], tmp_path / "spawner.log")
    spawner.popen.kill()
    spawner.popen.wait()
    try:
        with pytest.raises(RuntimeError, match="spawner"):
            spawner.spawn("late", ["robot", "--help"], tmp_path / "late.log")
    finally:
        spawner.close()
