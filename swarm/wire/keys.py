"""Every Zenoh key expression of a run, built and parsed here and nowhere else.

All keys start with ``swarm/<run>/`` so that concurrent runs on one machine (or one router)
never hear each other. Robot ids and run ids are ``[A-Za-z0-9_-]+``.

==================================  =============================  ==============================
key                                 publisher                      meaning
==================================  =============================  ==============================
``swarm/<run>/rx/<robot>``          medium                         robot's Inbox for a tick
``swarm/<run>/reply/<robot>``      robot                          robot's Reply for a tick
``swarm/<run>/tx/<channel>/<robot>`` robot                         a Burst sent on ``channel``
``swarm/<run>/pose/<robot>``        robot                          a fix the robot made
``swarm/<run>/truth``               medium                         every robot's true pose, a tick
``swarm/<run>/fix/<robot>``         medium                         a fix scored against truth
``swarm/<run>/ack/<service>``       launcher, recorder             it holds the final status and
                                                                   every scored fix it counts
``swarm/<run>/spec/<robot>``        medium (queryable)             what a robot is told at start
``swarm/<run>/status``              medium                         running / finished / aborted
``swarm/<run>/event/<source>``      any process                    events for the log
``swarm/<run>/control``             launcher                       shutdown
``swarm/<run>/introspect/<name>``   every process (queryable)      keys it subscribes to
``swarm/<run>/alive/<kind>/<name>`` every process (liveliness)     ``kind``: robot or service
==================================  =============================  ==============================
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "swarm"
NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class KeyExprError(ValueError):
    """A key expression that is not one of this run's keys."""

    #: The rejection kind a receiving process counts it under.
    reason = "key"


class SenderMismatch(KeyExprError):
    """A key of this run on which a payload claims to come from someone else than the sender
    the key names (a process publishes only on its own keys)."""

    reason = "mismatch"


def _name(value: str, what: str) -> str:
    if not NAME.match(value):
        raise KeyExprError(f"{what} {value!r} is not [A-Za-z0-9_-]{{1,64}}")
    return value


@dataclass(frozen=True)
class Keys:
    """The key expressions of run ``run``."""

    run: str

    def __post_init__(self) -> None:
        _name(self.run, "run id")

    @property
    def root(self) -> str:
        """``swarm/<run>``."""
        return f"{PREFIX}/{self.run}"

    def _key(self, *parts: str, what: str = "name") -> str:
        """``swarm/<run>/<parts...>``; the last part is a name (or ``*``, any)."""
        *head, last = parts
        return "/".join([self.root, *head, last if last == "*" else _name(last, what)])

    def rx(self, robot: str = "*") -> str:
        return self._key("rx", robot, what="robot")

    def reply(self, robot: str = "*") -> str:
        return self._key("reply", robot, what="robot")

    def tx(self, channel: int | str = "*", robot: str = "*") -> str:
        return self._key("tx", channel if channel == "*" else str(int(channel)), robot, what="robot")

    def pose(self, robot: str = "*") -> str:
        return self._key("pose", robot, what="robot")

    def fix(self, robot: str = "*") -> str:
        """A fix of ``robot`` scored by the medium (truth inside: services only)."""
        return self._key("fix", robot, what="robot")

    def ack(self, service: str = "*") -> str:
        """A consumer's acknowledgement of the end of the run (swarm.wire.protocol)."""
        return self._key("ack", service, what="service")

    def spec(self, robot: str = "*") -> str:
        return self._key("spec", robot, what="robot")

    @property
    def truth(self) -> str:
        return f"{self.root}/truth"

    @property
    def status(self) -> str:
        return f"{self.root}/status"

    @property
    def control(self) -> str:
        return f"{self.root}/control"

    def event(self, source: str = "*") -> str:
        return self._key("event", source, what="source")

    def introspect(self, name: str = "*") -> str:
        return self._key("introspect", name)

    def alive(self, kind: str = "*", name: str = "*") -> str:
        if kind not in ("*", "robot", "service"):
            raise KeyExprError(f"liveliness kind {kind!r} is neither robot nor service")
        return self._key("alive", kind, name)

    @property
    def everything(self) -> str:
        """``swarm/<run>/**``."""
        return f"{self.root}/**"

    def parse(self, key: str) -> tuple[str, ...]:
        """Split one of this run's concrete keys into ``(kind, *fields)``.

        ``parse("swarm/r/tx/2/B") == ("tx", "2", "B")``; ``parse("swarm/r/truth") == ("truth",)``.

        Raises
        ------
        KeyExprError
            When ``key`` is not a well-formed key of this run.
        """
        parts = str(key).split("/")
        if parts[:2] != [PREFIX, self.run] or len(parts) < 3:
            raise KeyExprError(f"{key!r} is not a key of run {self.run!r}")
        kind, fields = parts[2], parts[3:]
        arity = {
            "rx": 1, "reply": 1, "tx": 2, "pose": 1, "fix": 1, "ack": 1, "spec": 1, "truth": 0,
            "status": 0, "control": 0, "event": 1, "introspect": 1, "alive": 2,
        }
        if kind not in arity or len(fields) != arity[kind] or not all(NAME.match(f) for f in fields):
            raise KeyExprError(f"{key!r} is not a well-formed {kind!r} key")
        if kind == "tx" and not fields[0].isdigit():
            raise KeyExprError(f"{key!r}: channel {fields[0]!r} is not a number")
        return (kind, *fields)

    def sender(self, key: str, claimed: str) -> str:
        """The sender a concrete key names (its last field), checked against the one its
        payload claims; ``sender("swarm/r/pose/r1", "r1") == "r1"``.

        Raises
        ------
        KeyExprError
            When ``key`` is not a well-formed key of this run (``reason`` ``"key"``).
        SenderMismatch
            When the payload claims another sender (``reason`` ``"mismatch"``).
        """
        kind, *fields = self.parse(key)
        if not fields or fields[-1] != claimed:
            raise SenderMismatch(f"{kind} on {key} claims to be from {claimed!r}")
        return fields[-1]
