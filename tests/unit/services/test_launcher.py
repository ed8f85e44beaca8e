"""services.launcher's checks made before and while processes start, and how a host's prefix is
read (the runs themselves: integration)."""

from __future__ import annotations

import socket

import pytest

from swarm.cli import main
from services.launcher.hosts import HostConfig
from services.launcher import Launcher
from swarm.runtime.process import OutputPathError, writable_output


def test_an_output_in_a_writable_directory_is_resolved(tmp_path):
    assert writable_output(tmp_path / "s.rrd", "--record") == (tmp_path / "s.rrd").resolve()


@pytest.mark.parametrize(("name", "problem"), [("missing/s.rrd", "does not exist"), (".", "is a directory")])
def test_an_output_that_cannot_be_written_is_refused(tmp_path, name, problem):
    with pytest.raises(OutputPathError, match=problem):
        writable_output(tmp_path / name, "--record")


@pytest.mark.parametrize("option", ["--record", "--summary"])
def test_launch_refuses_an_unwritable_output_before_starting_anything(tmp_path, capsys, option):
    # The run used to execute in full and lose its results to a traceback at the end.
    with pytest.raises(SystemExit) as exit_info:  # a usage error of argparse, before anything runs
        main(["launch", option, str(tmp_path / "missing" / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"error: argument {option}" in err and "does not exist" in err


@pytest.mark.parametrize(("prefix", "remote", "expected"), [
    ("ssh core.lab", None, True), ("/usr/bin/ssh -p 2222 core.lab", None, True), ("ip netns exec lab-1", None, False),
    ("", None, False), ("env", None, False), ("sudo -n ip netns exec lab-1", None, False),
    ("my-ssh-wrapper core.lab", True, True), ("ssh core.lab", False, False),
])
def test_a_host_runs_its_commands_in_a_remote_shell_when_it_says_so_or_its_prefix_is_ssh(prefix, remote, expected):
    assert HostConfig("h", prefix, remote).runs_remotely is expected


class _Running:
    """A child whose process has not exited."""

    name, log_path = "router", "router.log"

    class process:  # noqa: N801 (the part of Popen the wait uses)
        @staticmethod
        def poll():
            return None


@pytest.mark.parametrize(("family", "host", "form"), [
    (socket.AF_INET, "127.0.0.1", "tcp/127.0.0.1:{port}"),
    (socket.AF_INET, "127.0.0.1", "tls/127.0.0.1:{port}#iface=lo"),
    (socket.AF_INET6, "::1", "tcp/[::1]:{port}"),
])
def test_the_listener_wait_reads_every_endpoint_form(family, host, form):
    try:
        listening = socket.socket(family)
        listening.bind((host, 0))
    except OSError as exc:
        pytest.skip(f"no {host} here: {exc}")
    with listening:
        listening.listen()
        Launcher._wait_listening(_Running, form.format(port=listening.getsockname()[1]), timeout_s=5)


def test_the_listener_wait_leaves_an_endpoint_it_cannot_read_to_the_bus():
    Launcher._wait_listening(_Running, "unixsock-stream//tmp/router.sock", timeout_s=0)


def test_batch_says_incomplete_like_launch_and_checks_its_output_first(tmp_path, capsys):
    assert main(["batch", "--set", "max_ticks=50"]) == 3  # cut short, as swarm launch's exit 3
    assert "stopped at max_ticks" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(["batch", "--json", str(tmp_path / "nodir" / "b.json")])
    assert exit_info.value.code == 2
    assert "--json" in capsys.readouterr().err


@pytest.mark.parametrize("factor", ["-1", "0", "nan", "inf", "fast"])
def test_a_pace_must_be_a_finite_factor_above_zero(factor, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["launch", "--realtime", factor])
    assert exit_info.value.code == 2 and "--realtime" in capsys.readouterr().err
