"""services.launcher's checks made before and while processes start, and how a host's prefix is
read (the plan: test_launch_plan.py; the runs themselves: integration)."""

from __future__ import annotations

import json
import os
import socket

import pytest

from services.launcher.faults import FaultSchedule
from services.launcher.hosts import HostConfig
from services.launcher.outputs import RunOutputs
from services.launcher.plan import LaunchRequest, plan_launch
from services.launcher.summary import run_exit_code
from services.launcher.supervision import wait_listening
from swarm.cli import build_parser, main
from swarm.core.scenario import FaultConfig, load_scenario
from swarm.processes import bus_config, router_config
from swarm.runtime.exits import ExitCode
from swarm.runtime.outputs import claim_output, partial_path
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
        wait_listening(_Running, form.format(port=listening.getsockname()[1]), timeout_s=5)


def test_the_listener_wait_leaves_an_endpoint_it_cannot_read_to_the_bus():
    wait_listening(_Running, "unixsock-stream//tmp/router.sock", timeout_s=0)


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


def test_launch_joins_a_running_router_only_on_one_host_and_says_so_in_its_help(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["launch", "--help"])
    assert exit_info.value.code == 0 and "--router ENDPOINT" in capsys.readouterr().out
    for other in (["--transport", "embedded"], ["--hosts", "hosts.toml"]):
        with pytest.raises(SystemExit) as exit_info:
            main(["launch", "--router", "tcp/127.0.0.1:7447", *other])
        assert exit_info.value.code == 2 and "--router" in capsys.readouterr().err


def test_a_secured_run_cannot_join_a_router_it_did_not_start(tmp_path, capsys):
    # That router knows neither the run's passwords nor its certificates: refused before anything starts.
    code = main(["launch", "--router", "tcp/127.0.0.1:7447", "--set", "security.enabled=true",
                 "--record", str(tmp_path / "s.rrd")])
    assert code == ExitCode.USAGE
    assert "security" in capsys.readouterr().err and not (tmp_path / "s.rrd").exists()


def test_every_session_reads_its_user_and_password_from_its_credentials_file(tmp_path):
    credentials = tmp_path / "r1.credentials.json"
    credentials.write_text('{"user": "r1", "password": "secret"}')
    given = ["--credentials", str(credentials)]
    robot = build_parser().parse_args(["robot", "--run", "x", "--id", "r1", *given])
    router = build_parser().parse_args(["router", *given])
    medium = build_parser().parse_args(["medium", "--run", "x", "--listen", "tcp/127.0.0.1:7447", *given])
    configs = [bus_config(robot), router_config(router, ("tcp/127.0.0.1:7447",)),
               router_config(medium, (medium.listen,))]
    assert [(c.user, c.password) for c in configs] == [("r1", "secret")] * 3
    assert bus_config(build_parser().parse_args(["robot", "--run", "x", "--id", "r1"])).user is None


def test_the_fault_schedule_gives_each_fault_once_in_tick_order():
    kill, pause, resume = FaultConfig(30, "kill", "r1"), FaultConfig(10, "pause", "B"), FaultConfig(10, "resume", "B")
    schedule = FaultSchedule([kill, pause, resume])
    assert schedule.due(9) == []
    assert schedule.due(12) == [pause, resume]  # one tick's faults in the scenario's order
    assert schedule.due(12) == []
    assert schedule.due(1000) == [kill]
    assert schedule.due(2000) == []


@pytest.mark.parametrize(("state", "crashed", "code"), [
    ("finished", [], ExitCode.OK), ("incomplete", [], ExitCode.INCOMPLETE),
    ("finished", [{"name": "r2", "kind": "robot", "exit_code": -9}], ExitCode.FAILED),
    ("aborted", [], ExitCode.FAILED), ("starting", [], ExitCode.FAILED),
])
def test_the_launchers_exit_code_says_how_the_run_ended(state, crashed, code):
    assert run_exit_code(state, crashed) == code


def test_joining_a_router_needs_insecure_since_runs_are_secured_by_default(tmp_path, capsys):
    code = main(["launch", "--router", "tcp/127.0.0.1:7447", "--record", str(tmp_path / "s.rrd")])
    assert code == ExitCode.USAGE
    err = capsys.readouterr().err
    assert "--router" in err and "--insecure" in err and not (tmp_path / "s.rrd").exists()
    with pytest.raises(SystemExit):
        main(["launch", "--help"])
    assert "--insecure" in capsys.readouterr().out


@pytest.mark.parametrize("option", ["--record", "--summary"])
def test_a_launch_at_a_path_a_live_run_holds_exits_2_naming_the_path_and_the_run(tmp_path, capsys, option):
    path = tmp_path / ("s.json" if option == "--summary" else "s.rrd")
    held = claim_output(path, "live-run")
    try:
        code = main(["launch", "--record", str(tmp_path / "other.rrd"), option, str(path)])
    finally:
        held.release()
    assert code == ExitCode.USAGE
    err = capsys.readouterr().err
    assert f"{option} {path.resolve()}" in err and "run live-run" in err
    # It started nothing and left every path free: the same launch now gets both.
    assert not (tmp_path / "other.rrd").exists() and not path.exists()
    RunOutputs(tmp_path / "other.rrd", path if option == "--summary" else None, "next").release()


def test_the_summary_is_replaced_whole_never_rewritten_in_place(tmp_path):
    summary = tmp_path / "s.json"
    summary.write_text('{"run_id": "older"}')
    os.link(summary, tmp_path / "older.json")  # the older file's own inode, as a reader holding it sees it
    outputs = RunOutputs(tmp_path / "s.rrd", summary, "new")
    outputs.write_summary({"run_id": "new", "fixes": list(range(1000))})
    assert json.loads((tmp_path / "older.json").read_text()) == {"run_id": "older"}  # never truncated or mixed
    assert json.loads(summary.read_text()) == {"run_id": "new", "fixes": list(range(1000))}
    RunOutputs(tmp_path / "s.rrd", summary, "after").release()  # written, the paths are free


def test_a_recording_is_placed_by_the_recorder_or_from_the_partial_file_it_left(tmp_path):
    record = tmp_path / "s.rrd"
    record.write_bytes(b"older")
    left = RunOutputs(record, None, "killed")
    left.partial.write_bytes(b"what a killed recorder wrote")
    assert left.place_recording() == "unfinalized" and record.read_bytes() == b"what a killed recorder wrote"
    assert not left.partial.exists() and "did not finish" in left.recording_text
    nothing = RunOutputs(record, None, "failed-to-start")
    assert nothing.place_recording() == "none" and record.read_bytes() == b"what a killed recorder wrote"
    finished = RunOutputs(record, None, "finished")
    os.replace(_written(finished.partial, b"complete"), record)  # what the recorder does once it is done
    assert finished.place_recording() == "complete" and finished.recording_text == f"recorded {record}"
    with pytest.raises(OutputPathError, match="--record file too"):
        RunOutputs(record, record, "same")


def _written(path, data: bytes):
    path.write_bytes(data)
    return path


def test_the_recorder_is_told_the_target_and_its_runs_partial_file(tmp_path):
    record = tmp_path / "s.rrd"
    outputs = RunOutputs(record, None, "run1")
    try:
        request = LaunchRequest("run1", str(record), str(outputs.partial))
        recorder = next(s for s in plan_launch(load_scenario(), request, port=7000).members if s.kind == "recorder")
    finally:
        outputs.release()
    argv = list(recorder.argv)
    assert argv[argv.index("--output") + 1] == str(record)
    assert argv[argv.index("--partial") + 1] == str(partial_path(record, "run1"))
    assert partial_path(record, "run1").parent == record.parent  # one rename within one directory
    parsed = build_parser().parse_args(argv)
    assert (parsed.output, parsed.partial) == (str(record), str(partial_path(record, "run1")))
