"""User programs in real robot processes: the ones that misbehave are contained and named, and the
rest of the swarm goes on; a program that cannot be loaded stops the launch before it starts."""

import subprocess
import sys
from pathlib import Path

import pytest

from swarm import load_scenario, run_batch
from swarm.core.scenario import scenario_text

pytestmark = pytest.mark.integration

#: Loaded by file path, as a user's program is (robot processes do not have tests/ on sys.path).
PROGRAMS = Path(__file__).resolve().parents[1] / "helpers" / "programs.py"
FEW = ["agent.fixes=3"]


def r2_runs(what: str, ticks: int, *more: str) -> list[str]:
    return [*FEW, f'robots.r2.program="{PROGRAMS}:Misbehaving"', f'robots.r2.params={{what = "{what}", ticks = {ticks}}}', *more]


def robot_log(run, robot: str) -> str:
    return (run.launcher.log_dir / f"{robot}.log").read_text()


def test_a_program_that_raises_ends_its_robot_with_the_traceback_and_the_swarm_goes_on(swarm_launch):
    run = swarm_launch(overrides=r2_runs("raise", 40))
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 1  # a robot died: the launcher says so
    crashed = run.summary["crashed"]
    assert [(c["name"], c["exit_code"]) for c in crashed] == [("r2", 7)]
    log = robot_log(run, "r2")
    assert "the robot program failed" in log and "Traceback" in log and "RuntimeError: the program's own bug" in log
    assert run.summary["state"] == "finished"
    assert len([f for f in run.summary["fixes"] if f["robot"] == "r1"]) == 3  # r1 made all its fixes


def test_a_program_that_hangs_is_dropped_like_a_frozen_robot(swarm_launch):
    run = swarm_launch(overrides=r2_runs("hang", 40, "step_timeout_ms=1500"))
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 1
    assert [(c["name"], c["exit_code"]) for c in run.summary["crashed"]] == [("r2", 7)]
    log = robot_log(run, "r2")
    assert "the robot program hung: its step of tick 40" in log and "time.sleep(3600)" in log  # where it hangs
    assert ("r2", "robot-lost") in {(e["robot"], e["kind"]) for e in run.summary["events"]}
    assert len([f for f in run.summary["fixes"] if f["robot"] == "r1"]) == 3


@pytest.mark.parametrize(("what", "refusal"), [("oversize-message", "oversize-message"), ("beyond-limits", "beyond-limits"),
                                               ("unknown-channel", "unknown-channel")])
def test_actions_a_robot_cannot_do_are_refused_and_counted_as_in_the_batch_run(swarm_launch, what, refusal):
    overrides = r2_runs(what, 30)
    run = swarm_launch(overrides=overrides)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    batch = run_batch(load_scenario(overrides=overrides))
    assert run.summary["rejections_by_source"]["r2"] == batch.refused["r2"] == {refusal: 30}
    assert run.summary["message_links"] == []  # nothing refused went out
    assert sorted(f["tick"] for f in run.summary["fixes"]) == sorted(f.tick for f in batch.fixes)


def test_a_launch_whose_program_cannot_be_imported_exits_2_naming_the_file_and_key(tmp_path):
    scenario = tmp_path / "mine.toml"
    scenario.write_text(scenario_text().replace("[agent]\n", '[agent]\nprogram = "nosuch_module_xyz:Robot"\n'))
    swarm = [sys.executable, "-m", "swarm.cli"]
    done = subprocess.run([*swarm, "launch", str(scenario), "--record", str(tmp_path / "s.rrd")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f"{scenario}: agent.program: cannot import 'nosuch_module_xyz'" in done.stderr
    assert not (tmp_path / "s.rrd").exists()
