"""tools/reproduce_paper.py: row structure, sanity against the paper's trends, JSON output."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from swarm.core.scenario import load_scenario
from helpers.tools import load_tool

ROOT = Path(__file__).resolve().parents[3]


tool = load_tool("reproduce_paper")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """One real run of main (1 run per experiment, 2 processes) and its JSON."""
    path = tmp_path_factory.mktemp("reproduce") / "paper.json"
    assert tool.main(["--json", str(path), "--runs", "1", "--jobs", "2"]) == 0
    return json.loads(path.read_text())


def test_shipped_scenarios_load_and_configs_are_links_to_them():
    for name in ("demo", "paper-noise", "paper-distance", "paper-swarm"):
        shipped = load_scenario(name)
        link = ROOT / "configs" / f"{name}.toml"
        assert link.is_symlink()
        assert os.readlink(link) == f"../swarm/core/scenario/shipped/{name}.toml"
        assert load_scenario(link) == shipped
        assert (ROOT / "swarm" / "core" / "scenario" / "shipped" / f"{name}.toml").read_text().startswith("#")


def test_json_has_the_keys(report):
    assert report["runs"] == 1
    assert [row["sigma"] for row in report["noise"]] == list(tool.SIGMAS)
    for row in report["noise"]:
        assert {"sigma", "mean_error_m", "crlb_m", "paper_m", "fixes", "rmse_m"} <= set(row)
    for row in report["distance"]:
        assert {"distance_m", "mean_error_m", "crlb_m", "fixes"} <= set(row)
    assert [row["robot"] for row in report["swarm"]] == ["far", "near-two", "near-three"]
    for row in report["swarm"]:
        assert {"robot", "mean_error_m", "mean_error_m_no_chatter", "crlb_m", "fixes"} <= set(row)


def test_noise_rows_sanity(report):
    rows = report["noise"]
    assert all(row["fixes"] == 10 and row["failed"] == 0 for row in rows)
    noiseless = rows[0]
    assert noiseless["sigma"] == 0.0 and noiseless["mean_error_m"] < 1e-6 and noiseless["crlb_m"] == 0.0
    errors = [row["mean_error_m"] for row in rows]
    low, high = sum(errors[1:3]) / 2, sum(errors[4:6]) / 2  # 10-20 % vs 40-50 %
    assert errors[1] > 0.05 and high > low
    # The bound grows with the noise too and never exceeds the error it bounds by much.
    bounds = [row["crlb_m"] for row in rows]
    assert bounds[1] > 0 and bounds[5] > bounds[1]
    assert all(row["crlb_m"] <= 1.5 * row["rmse_xy_m"] for row in rows[1:])


def test_distance_rows_sanity(report):
    rows = report["distance"]
    scenario = load_scenario("paper-distance")
    per_stop = scenario.agent.motion.fixes_per_stop
    assert len(rows) == scenario.agent.fixes // per_stop
    assert all(row["fixes"] == per_stop for row in rows)
    distances = [row["distance_m"] for row in rows]
    assert distances[0] == pytest.approx(2.0, abs=1e-6)  # the midpoint of AB
    assert 7.5 < distances[-1] < 8.5
    assert all(b > a for a, b in zip(distances, distances[1:]))
    step = scenario.agent.motion.step_m
    assert distances == pytest.approx([math.hypot(2.0, k * step) for k in range(len(rows))], abs=1e-6)
    errors = [row["mean_error_m"] for row in rows]
    assert sum(errors[:4]) < sum(errors[-4:])  # farther is worse
    assert rows[0]["paper_m"] == tool.PAPER_DISTANCE_CLOSE_M


def test_swarm_rows_sanity(report):
    rows = {row["robot"]: row for row in report["swarm"]}
    assert all(row["fixes"] == 10 and row["fixes_no_chatter"] == 10 for row in rows.values())
    assert rows["far"]["mean_error_m"] > rows["near-two"]["mean_error_m"]
    assert rows["far"]["crlb_m"] > rows["near-two"]["crlb_m"] > 0


def test_row_functions_match_main_and_do_not_depend_on_jobs(report):
    swarm = tool.swarm_rows(runs=1, jobs=1)
    for direct, saved in zip(swarm, report["swarm"]):
        for key, value in direct.items():
            if isinstance(value, float):
                assert saved[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
            elif isinstance(value, list):
                assert saved[key] == pytest.approx(value), key
            else:
                assert saved[key] == value, key
    noise = tool.noise_rows(runs=1, sigmas=(0.1,), jobs=1)
    assert noise[0]["mean_error_m"] == pytest.approx(report["noise"][1]["mean_error_m"], rel=1e-12)


def test_runs_and_seed_select_consecutive_seeds():
    scenario = load_scenario("paper-swarm")
    assert tool.seeds(scenario, 3, None) == [scenario.seed, scenario.seed + 1, scenario.seed + 2]
    assert tool.seeds(scenario, 2, 40) == [40, 41]
    with pytest.raises(ValueError):
        tool.seeds(scenario, 0, None)
    two = tool.swarm_rows(runs=2, seed=5, jobs=1)
    assert all(row["fixes"] == 20 and row["runs"] == 2 for row in two)


def test_main_rejects_zero_runs():
    with pytest.raises(SystemExit):
        tool.main(["--runs", "0"])
