"""Output claims and atomic writes (swarm.runtime.outputs): one live run per path, files whole."""

import subprocess
import sys

import pytest

from swarm.runtime.outputs import OutputInUseError, claim_output, partial_path, write_atomically


def test_a_second_claim_on_a_live_path_names_the_run_that_holds_it(tmp_path):
    target = tmp_path / "session.rrd"
    first = claim_output(target, "run-a")
    with pytest.raises(OutputInUseError, match=r"session\.rrd: run run-a \(pid \d+\) is writing it"):
        claim_output(target, "run-b")
    first.release()
    claim_output(target, "run-b").release()  # free again once released


def test_a_claim_ends_with_the_process_that_held_it(tmp_path):
    target = tmp_path / "session.rrd"
    code = ("import sys, os; from swarm.runtime.outputs import claim_output;"
            f"claim_output({str(target)!r}, 'dead-run'); print('held', flush=True); os._exit(0)")
    holder = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert holder.stdout.strip() == "held"
    claim_output(target, "next-run").release()  # the kernel dropped the lock with its process


def test_partial_files_are_hidden_beside_the_target_and_per_run(tmp_path):
    target = tmp_path / "session.rrd"
    assert partial_path(target, "r1") == tmp_path / ".session.r1.partial.rrd"
    assert partial_path(target, "r1") != partial_path(target, "r2")


def test_write_atomically_replaces_the_whole_file_and_leaves_nothing_aside(tmp_path):
    target = tmp_path / "run.json"
    target.write_text("old")
    write_atomically(target, '{"new": true}')
    assert target.read_text() == '{"new": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json"]
