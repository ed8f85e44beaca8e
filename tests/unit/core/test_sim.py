"""The in-process batch simulator (swarm.core.sim.run_batch): determinism and the noiseless limit."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from swarm.core.scenario import load_scenario, parse_scenario, scenario_text
from swarm.core.sim import run_batch

FAST = ["agent.fixes=3"]


def fixes_of(result, robot):
    return [f for f in result.fixes if f.robot == robot]


@pytest.mark.parametrize(
    "overrides",
    [FAST, ["agent.fixes=2", "chatter.enabled=true", "radio.adjacent_leak=0.1", "radio.loss_probability=0.05"]],
    ids=["demo", "cross-talk"],
)
def test_same_scenario_and_seed_give_bit_identical_fixes(overrides):
    first = run_batch(load_scenario(overrides=overrides))
    second = run_batch(load_scenario(overrides=overrides))
    assert first.completed and first.ticks == second.ticks
    assert len(first.fixes) == 2 * int(overrides[0].split("=")[1])
    assert first.fixes == second.fixes  # FixRecord equality: every float bit-identical
    for a, b in zip(first.fixes, second.fixes):
        assert a.estimate is not None and a.estimate == b.estimate and a.heading_rad == b.heading_rad


def test_another_seed_gives_other_fixes():
    a = run_batch(load_scenario(overrides=FAST))
    b = run_batch(load_scenario(overrides=[*FAST, "seed=8"]))
    assert [f.estimate for f in a.fixes] != [f.estimate for f in b.fixes]


def test_an_extra_silent_robot_changes_no_one_else_s_fixes():
    # Noise is keyed by link and packet, never by how many robots exist.
    data = tomllib.loads(scenario_text("demo"))
    data["agent"]["fixes"] = 3
    more = copy.deepcopy(data)
    more["robots"].insert(3, {"id": "r0", "role": "agent", "position": [2.5, 0.5, 0.0], "heading_deg": 100.0})
    base, crowded = run_batch(parse_scenario(data)), run_batch(parse_scenario(more))
    for robot in ("r1", "r2"):
        assert fixes_of(base, robot) == fixes_of(crowded, robot)
    assert len(fixes_of(crowded, "r0")) == 3


@pytest.mark.parametrize(
    "overrides",
    [
        ["radio.sigma=0"],
        ["radio.model=log-distance", "radio.sigma_db=0"],
        ["radio.sigma=0", "agent.localizer=surveyed", "beacons.survey=true"],
        # Beacons louder than radio.power: the robots invert with the beacons' power.
        ["radio.sigma=0", "beacons.tx_power=4.0", "agent.localizer=ml"],
        ["radio.model=log-distance", "radio.sigma_db=0", "beacons.tx_power=0.5"],
        ["radio.sigma=0", "beacons.tx_power=2.5", "agent.localizer=surveyed", "beacons.survey=true"],
    ],
    ids=["paper-webots", "paper-log-distance", "surveyed", "ml-loud-beacons", "paper-log-quiet-beacons", "surveyed-loud-beacons"],
)
def test_noiseless_runs_give_exact_fixes(overrides):
    # The paper: "0 when noiseless". Every fix of every robot, as the robots move around.
    result = run_batch(load_scenario(overrides=[*FAST, *overrides]))
    assert result.completed and len(result.fixes) == 6
    for record in result.fixes:
        assert record.reason is None, record
        assert record.error_m < 1e-9, record
        assert abs(record.heading_error_rad) < 1e-9, record


def test_noisy_fixes_are_finite_and_near_the_truth():
    result = run_batch(load_scenario(overrides=FAST))
    for record in result.fixes:
        assert record.reason is None
        assert np.all(np.isfinite(record.estimate)) and np.isfinite(record.heading_rad)
        assert record.error_m < 2.0  # 10 % noise, K = 100: the paper replies ~0.6 m mean error
