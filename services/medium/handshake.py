"""The end-of-run handshake, the medium's side (the protocol: swarm.wire.protocol)."""

from __future__ import annotations


class Acknowledgements:
    """The consumers the medium waits for before it exits, and what each acknowledged.

    A consumer is released once it acknowledged at least the final status's scored counts,
    or once it is gone (its liveliness token went: a dead consumer is not waited for).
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

    def waiting_for(self, alive_services: set[str]) -> set[str]:
        """The live consumers that have not acknowledged the final counts (all of them before
        the final status)."""
        def done(service: str) -> bool:
            held = self._acks.get(service)
            return self.final is not None and held is not None and all(
                held.get(robot, 0) >= n for robot, n in self.final.items())

        return {s for s in self.consumers & alive_services if not done(s)}
