"""The tools refuse what they cannot do before doing any work: outputs they could not write at
the end, and swarm sizes with no agent (tools/*.py; their work: the tests of each tool)."""

from __future__ import annotations

import pytest

from helpers.tools import load_tool


@pytest.mark.parametrize("name", ["reproduce_paper", "bench_accuracy", "bench_runtime", "soak", "bench_tracking",
                                  "bench_cooperative"])
def test_a_json_output_it_cannot_write_is_refused_up_front(name, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        load_tool(name).main(["--json", str(tmp_path / "nodir" / "out.json")])
    assert exit_info.value.code == 2 and "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize(("name", "argv", "problem"), [
    ("bench_runtime", ["--n", "3"], "--n must be at least 4"), ("bench_runtime", ["--n", "0"], "--n must be at least 4"),
    ("soak", ["--n", "3"], "needs --n >= 4"), ("soak", ["--ticks", "0"], "--ticks >= 1"),
])
def test_a_swarm_with_no_agent_or_no_tick_is_refused(name, argv, problem, capsys):
    # They raised from the scenario check (no agent, max_ticks 0) or divided by zero.
    with pytest.raises(SystemExit) as exit_info:
        load_tool(name).main(argv)
    assert exit_info.value.code == 2 and problem in capsys.readouterr().err


def test_reproduce_paper_makes_its_plot_directory_before_running(tmp_path, capsys):
    blocked = tmp_path / "file"
    blocked.write_text("")
    with pytest.raises(SystemExit) as exit_info:
        load_tool("reproduce_paper").main(["--plots", str(blocked / "plots")])
    assert exit_info.value.code == 2 and "--plots" in capsys.readouterr().err
