"""The measuring tools run for real, small: tools/bench_runtime.py and tools/soak.py.

Their figures are timings and belong to the tools' output, never to a test: these check that
every pattern runs to the end and reports what it says it measures.
"""

from __future__ import annotations

import io
import json

import pytest

from helpers.tools import load_tool

bench_runtime = load_tool("bench_runtime")
soak = load_tool("soak")


def test_bench_runtime_runs_the_swarm_and_both_null_patterns_side_by_side(tmp_path):
    out = io.StringIO()
    rows = bench_runtime.bench([4], workdir=tmp_path, out=out, ticks=150)
    assert [(r["n"], r["pattern"]) for r in rows] == [(4, "runtime"), (4, "null"), (4, "naive")]
    runtime, null, naive = rows
    for row in rows:
        assert row["ticks"] == 150 and row["ticks_per_s"] > 0
        assert 0 <= row["p50_ms"] <= row["p99_ms"]
        assert row["cpu_s_per_robot_tick"] > 0 and row["rss_mib_robot"] > 0
    assert runtime["ratio_to_null"] == pytest.approx(runtime["ticks_per_s"] / null["ticks_per_s"])
    assert runtime["ratio_to_naive"] == pytest.approx(runtime["ticks_per_s"] / naive["ticks_per_s"])
    assert null["ratio_to_naive"] == pytest.approx(null["ticks_per_s"] / naive["ticks_per_s"])
    assert [r["transport"] for r in rows] == ["embedded", "embedded", "router"]
    assert 0 < runtime["pss_mib_robot"] <= runtime["rss_mib_robot"]  # forked robots share pages
    assert runtime["rss_mib_medium"] > 0 and runtime["rss_mib_recorder"] > 0 and runtime["start_s"] > 0
    assert len(out.getvalue().splitlines()) == 3
    json.dumps(rows)  # what --json writes


def test_under_the_router_transport_the_null_swarm_goes_through_a_router_too(tmp_path):
    # Side by side means over the same transport: it used to be embedded whatever the runtime's.
    rows = bench_runtime.bench([4], transport="router", workdir=tmp_path, out=io.StringIO(), ticks=50)
    assert [(r["pattern"], r["transport"]) for r in rows] == [("runtime", "router"), ("null", "router"), ("naive", "router")]


def test_soak_runs_every_tick_and_scores_every_fix(tmp_path):
    result = soak.soak(4, 400, tmp_path)
    # Its agents never finish: the run ends at its tick budget, which the launcher calls
    # incomplete (exit 3), with every tick run and every fix scored.
    assert result["ended"] and result["state"] == "incomplete" and result["exit_code"] == 3
    assert result["ticks_run"] == 400 and result["no_tick_lost"]
    assert result["fixes_scored"] == result["fixes_counted"] > 0
    assert {r["process"] for r in result["processes"]} >= {"medium", "recorder", "A", "B", "C", "r0"}
    assert all(r["rss_end_mib"] > 0 for r in result["processes"])
