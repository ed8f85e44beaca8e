"""The end-of-run handshake, the medium's side (the protocol: swarm.wire.protocol)."""

from __future__ import annotations


class Acknowledgements:
    """The consumers the medium waits for before it exits, and what each acknowledged.

    A consumer is released once it acknowledged at least the final status's scored counts,
    or once it is gone (its liveliness token went: a dead consumer is not waited for). One that
    acknowledged needs nothing more through the medium: a medium hosting the router does not
    wait for it to leave either, so a consumer acknowledges only once it has all it needs.
    """

    def __init__(self, consumers: tuple[str, ...] = ()) -> None:
        self.consumers = set(consumers)
        self.final: dict[str, int] | None = None  # the scored counts of the final status
        self._acks: dict[str, dict[str, int]] = {}

    def final_status(self, scored: dict[str, int]) -> None:
        self.final = dict(scored)

    def acknowledged(self, service: str, scored: dict[str, int]) -> None:
        """``service`` says it holds ``scored`` records per robot (others are not asked)."""
        if service in self.consumers:
            self._acks[service] = dict(scored)

    def done(self) -> set[str]:
        """The consumers that acknowledged the final counts (none before the final status)."""
        if self.final is None:
            return set()
        return {service for service, held in self._acks.items()
                if all(held.get(robot, 0) >= n for robot, n in self.final.items())}

    def waiting_for(self, alive_services: set[str]) -> set[str]:
        """The live consumers that have not acknowledged the final counts."""
        return (self.consumers & alive_services) - self.done()


class FixLog:
    """Every scored fix the medium published, per robot, as the payloads it put: what a consumer
    that lost some on the way (a router restart drops what is in flight) gets again."""

    def __init__(self) -> None:
        self._payloads: dict[str, list[bytes]] = {}

    def add(self, robot: str, payload: bytes) -> None:
        self._payloads.setdefault(robot, []).append(payload)

    def lost_by(self, held: dict[str, int], published: dict[str, int]) -> list[tuple[str, bytes]]:
        """``(robot, payload)`` of every record of each robot a consumer holding ``held`` lacks
        some of (all of that robot's: the consumer keeps each once)."""
        short = sorted(robot for robot, n in published.items() if held.get(robot, 0) < n)
        return [(robot, payload) for robot in short for payload in self._payloads.get(robot, ())]
