"""The formation example, run for real: ``swarm launch`` gives the fixes ``swarm batch`` gives, and
every agent ends in its slot."""

from pathlib import Path

import numpy as np
import pytest

from services.recorder import read_session
from swarm import load_scenario, run_batch

SCENARIO = Path(__file__).with_name("scenario.toml")
pytestmark = pytest.mark.integration


def by_tick(fixes: list[dict]) -> list[dict]:
    return sorted(fixes, key=lambda f: (f["tick"], f["robot"]))


def test_the_agents_take_their_slots_and_launch_matches_batch(swarm_launch):
    scenario = load_scenario(SCENARIO)
    batch = run_batch(scenario)
    run = swarm_launch(SCENARIO)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    assert run.summary["state"] == "finished" and run.summary["ticks"] == batch.ticks
    assert by_tick(run.summary["fixes"]) == by_tick([r.to_dict() for r in batch.fixes])  # every bit

    # Each agent drove from its start to its slot, steering by its own fixes: its last fix put
    # it within tolerance_m, and so is it, up to that fix's error.
    slots, tolerance = scenario.agent.params["slots"], scenario.agent.params["tolerance_m"]
    last = {f["robot"]: f for f in by_tick(run.summary["fixes"])}
    for robot, slot in slots.items():
        start = np.array(scenario.robot(robot).position[:2])
        truth = np.array(last[robot]["truth"][:2])
        assert np.hypot(*(start - slot)) > 1.0
        assert np.hypot(*(truth - slot)) <= tolerance + last[robot]["error_m"] + 1e-9
    assert read_session(str(run.record)).rows("/world/robots/r1/estimate") == len([f for f in batch.fixes if f.robot == "r1"])
