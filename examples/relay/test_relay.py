"""The relay example, run for real: messages cross the swarm hop by hop, through loss, with the same
deliveries in ``swarm launch`` as in ``swarm batch``."""

from pathlib import Path

import pytest

from services.recorder import read_session
from swarm import load_scenario, run_batch

SCENARIO = Path(__file__).with_name("scenario.toml")
pytestmark = pytest.mark.integration


def received(events: list[dict]) -> list[tuple]:
    return sorted((e["tick"], e["robot"], e["text"]) for e in events if e["kind"] == "received")


def test_messages_cross_the_swarm_hop_by_hop_as_in_the_batch_run(swarm_launch):
    scenario = load_scenario(SCENARIO)
    batch = run_batch(scenario)
    run = swarm_launch(SCENARIO)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    summary = run.summary

    # The same deliveries: who heard whom, how often, and when each robot first heard each message.
    links = {(link["sender"], link["receiver"]): link["messages"] for link in summary["message_links"]}
    assert links == batch.links
    assert received(summary["events"]) == received(batch.events)

    # 2.5 m of range over a line of robots 2 m apart: only neighbours hear each other, so every
    # message reaches the far end in exactly five hops, and some packets were lost on the way.
    assert set(links) == {(f"r{i}", f"r{j}") for i in range(1, 7) for j in (i - 1, i + 1) if 1 <= j <= 6}
    far_end = [text for _, robot, text in received(batch.events) if robot == "r6"]
    assert far_end == [f"message {k} of r1 from r5 after 5 hops" for k in range(3)]
    # Each robot sends each of the three messages `repeats` times, to its one or two neighbours.
    every_send_heard = (1 + 2 + 2 + 2 + 2 + 1) * 3 * scenario.agent.params["repeats"]
    assert every_send_heard * 0.75 < sum(links.values()) < every_send_heard  # 10 % loss
    assert summary["rejections"] == {}

    # The recording shows the links and the messages per link.
    session = read_session(str(run.record))
    assert session.rows("/world/links") >= 1
    assert session.children("/metrics/messages/r6") == ["/metrics/messages/r6/r5"]
