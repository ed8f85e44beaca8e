"""swarm.launcher's checks made before any process starts (the runs themselves: integration)."""

from __future__ import annotations

import pytest

from swarm.cli import main
from swarm.launcher import OutputPathError, writable_output


def test_an_output_in_a_writable_directory_is_resolved(tmp_path):
    assert writable_output(tmp_path / "s.rrd", "--record") == (tmp_path / "s.rrd").resolve()


@pytest.mark.parametrize(("name", "problem"), [("missing/s.rrd", "does not exist"), (".", "is a directory")])
def test_an_output_that_cannot_be_written_is_refused(tmp_path, name, problem):
    with pytest.raises(OutputPathError, match=problem):
        writable_output(tmp_path / name, "--record")


@pytest.mark.parametrize("option", ["--record", "--summary"])
def test_launch_refuses_an_unwritable_output_before_starting_anything(tmp_path, capsys, option):
    # The run used to execute in full and lose its results to a traceback at the end.
    assert main(["launch", option, str(tmp_path / "missing" / "out")]) == 2
    err = capsys.readouterr().err
    assert f"swarm: error: {option}" in err and "does not exist" in err
