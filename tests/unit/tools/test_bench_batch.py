"""tools/bench_batch.py: what it counts and how it splits a tick's cost (no timing asserted)."""

from __future__ import annotations

import json

import pytest

from helpers.tools import load_tool

tool = load_tool("bench_batch")


def test_a_tick_counts_every_agents_readings_of_its_beacons_burst():
    # N - 3 agents, each tuned to one beacon's channel, hear its 10-packet burst on 5 receivers.
    rows = tool.measure([4, 8, 20], seconds=0.0)
    assert [r["n"] for r in rows] == [4, 8, 20]
    for row in rows:
        n = row["n"]
        assert row["windows"] >= 3 and row["ticks"] % row["windows"] == 0
        assert row["receptions"] == row["ticks"] * (n - 3) * 5 * 10
        assert row["ns_per_reception"] > 0
        assert row["receptions_per_s"] == pytest.approx(1e9 / row["ns_per_reception"])
        assert row["ms_per_tick"] == pytest.approx(row["ns_per_reception"] * (n - 3) * 50 / 1e6)
        assert 0 < row["reading_ns_per_reception"] < row["ns_per_reception"]  # a part of the tick


def test_the_arithmetic_timer_sees_every_call_and_is_taken_out_again(monkeypatch):
    calls = {name: 0 for name in tool._TimedArithmetic.ARITHMETIC}

    def counting(name):
        original = getattr(tool.delivery_module, name)

        def counted(*args):
            calls[name] += 1
            return original(*args)
        return counted

    for name in calls:
        monkeypatch.setattr(tool.delivery_module, name, counting(name))
    patched = {name: getattr(tool.delivery_module, name) for name in calls}
    rows = tool.measure([5], seconds=0.0)
    assert {name: getattr(tool.delivery_module, name) for name in calls} == patched
    # Powers once per listening stretch (a new plan), read once per stretch of noise drawn ahead.
    stretches = (tool.WARMUP_TICKS + rows[0]["ticks"] + rows[0]["windows"] * tool.LISTEN_TICKS) // tool.LISTEN_TICKS
    assert calls == {"received_powers": stretches, "read_powers": stretches}


def test_the_fit_recovers_a_fixed_and_a_per_reception_cost():
    # ms_per_tick = 0.1 ms + 150 ns x receptions, exactly.
    rows = [{"receptions": 100 * k, "ticks": 10, "ms_per_tick": 0.1 + 150e-6 * 10 * k} for k in (1, 4, 20, 300)]
    fixed_ms, ns = tool.tick_cost_fit(rows)
    assert fixed_ms == pytest.approx(0.1, rel=1e-9) and ns == pytest.approx(150.0, rel=1e-9)
    with pytest.raises(ValueError, match="two Ns"):
        tool.tick_cost_fit(rows[:1])


def test_main_prints_the_table_and_the_fit_and_writes_json(tmp_path, capsys):
    path = tmp_path / "batch.json"
    assert tool.main(["--ns", "4", "8", "--seconds", "0", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ns/reception" in out and "fixed +" in out and "the arithmetic's alone" in out
    document = json.loads(path.read_text())
    assert [r["n"] for r in document["rows"]] == [4, 8]
    assert document["rows"][0]["cost_ratio"] == 1.0
    assert document["cost_span"] >= 1.0 and document["reading_cost_span"] >= 1.0 and document["fit_ns_per_reception"] != 0


def test_an_output_it_cannot_write_is_refused_before_measuring(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        tool.main(["--json", str(tmp_path / "nodir" / "b.json")])
    assert exit_info.value.code == 2 and "does not exist" in capsys.readouterr().err
