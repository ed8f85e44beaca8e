from pathlib import Path

import numpy as np

from swarm import load_scenario, run_batch

SCENARIO = Path(__file__).with_name("scenario.toml")


def test_my_robots_reach_the_goal_the_same_way_launched_and_in_batch(swarm_launch):
    run = swarm_launch(SCENARIO)                 # router, medium, recorder, one process per robot
    assert run.wait_finished(timeout_s=120) and run.stop() == 0
    batch = [f.to_dict() for f in run_batch(load_scenario(SCENARIO)).fixes]
    assert sorted(run.summary["fixes"], key=str) == sorted(batch, key=str)  # bit for bit
    for robot in ("r1", "r2"):
        last = [f for f in batch if f["robot"] == robot][-1]
        assert np.hypot(last["truth"][0] - 2.0, last["truth"][1] - 1.2) < 0.3
