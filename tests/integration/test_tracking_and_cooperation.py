"""The tracking and the cooperative agents as real processes: the same results as the batch
simulator, and a recording that shows the filter's ellipses and who used whom."""

import pytest

from services.recorder import read_session
from swarm import load_scenario, run_batch

pytestmark = pytest.mark.integration


def by_tick(fixes: list[dict]) -> list[dict]:
    return sorted(fixes, key=lambda f: (f["tick"], f["robot"]))


def test_tracking_agents_run_distributed_exactly_as_in_batch_with_their_ellipses_recorded(swarm_launch):
    overrides = ["agent.params.duration_s=3.0"]
    run = swarm_launch("tracking", overrides)
    assert run.wait_finished(timeout_s=180)
    assert run.stop() == 0
    batch = run_batch(load_scenario("tracking", overrides))
    assert by_tick(run.summary["fixes"]) == by_tick([f.to_dict() for f in batch.fixes])
    session = read_session(str(run.record))
    r1 = [f for f in batch.fixes if f.robot == "r1"]
    assert len(r1) == 1 + 3 * 20 - 1 and {f.method for f in r1[1:]} == {"tracking"}
    assert session.rows("/world/robots/r1/uncertainty") == len(r1)  # every pose has its ellipse


def test_cooperative_agents_run_distributed_exactly_as_in_batch_and_the_recording_shows_who_used_whom(swarm_launch):
    overrides = ["agent.params.cycles=10"]
    run = swarm_launch("cooperative", overrides)
    assert run.wait_finished(timeout_s=300)
    assert run.stop() == 0
    summary, batch = run.summary, run_batch(load_scenario("cooperative", overrides))
    assert by_tick(summary["fixes"]) == by_tick([f.to_dict() for f in batch.fixes])
    assert {(link["sender"], link["receiver"]): link["messages"] for link in summary["message_links"]} == batch.links
    used = sorted((e["tick"], e["robot"], e["text"]) for e in summary["events"] if e["kind"] == "cooperative-fix")
    assert used == sorted((e["tick"], e["robot"], e["text"]) for e in batch.events if e["kind"] == "cooperative-fix")
    session = read_session(str(run.record))
    assert session.rows("/world/links") >= 1
    logged = " ".join(text for row in session.column("/events", "TextLog:text") for text in row)
    assert "[cooperative-fix]" in logged and " used " in logged
