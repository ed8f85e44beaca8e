"""Who is in the run: robots and services by their liveliness tokens, and the beacon roles."""

from __future__ import annotations

import time
from enum import Enum

from swarm.core.plugins import load_localizer, needs_beacon_coordinates
from swarm.core.scenario import BUILTIN_PROGRAMS, Scenario


class Change(Enum):
    """What a robot's token coming or going means for the run."""

    NONE = "none"  # nothing to do (a service, a leaver after the end, a repeat)
    JOINED = "joined"  # a robot of the scenario is up
    BACK = "back"  # back within the grace period: send it again what it may have missed
    REJOINED = "rejoined"  # an agent that was dropped is back: let it in again
    REFUSED = "refused"  # a dropped beacon (or stand-in for one) is back: not let in
    UNKNOWN = "unknown"  # a robot that is not in the scenario
    GOING = "going"  # its token went: dropped if not back within the grace period
    LOST = "lost"  # its token went with no grace period: dropped now


class Membership:
    """Live robots and services, robots gone for good (``lost``) and those whose token went
    less than ``grace_s`` ago (``going``), and who may send as each beacon role.

    A dropped agent may come back (it did not move); a dropped beacon may not, and neither may
    an agent dropped while it stood in for one (``stood_in``): its role went to another agent,
    and it still holds it itself (it never hears of its own loss), so a second transmitter of
    that role would split the frame, and its beacon bursts, refused, would stall every tick it
    answers. Elections follow the agents' programs (swarm.core.programs): the agent with the
    smallest id among those never dropped (the roster the programs keep; a rejoined agent is not
    back on it) that hold no beacon role yet.

    The caller serialises access (the medium holds its lock around every call).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = {r.id for r in scenario.robots}
        self.agents = {r.id for r in scenario.robots if r.role == "agent"}
        self.alive_robots: set[str] = set()
        self.alive_services: set[str] = set()
        self.lost: set[str] = set()
        self.dropped: set[str] = set()  # every robot dropped in this run, back in or not
        self.stood_in: dict[str, str] = {}  # agent -> the beacon role it held when dropped
        self.grace_s = scenario.reconnect_grace_ms / 1000.0
        self.going: dict[str, float] = {}  # robot -> when its token went (monotonic seconds)
        # The built-in agents elect a stand-in for a lost beacon when they localize against the
        # beacons' coordinates (swarm.core.programs); a swarm of other programs elects nobody.
        self.elects = (needs_beacon_coordinates(load_localizer(scenario.agent.localizer))
                       and all(scenario.program_of(r)[0] == BUILTIN_PROGRAMS["agent"] for r in scenario.robots
                               if r.role == "agent"))
        #: Who may send as each beacon role: its scenario robot, then whom the agents elect when
        #: it is lost (swarm.core.programs: the live agent with the smallest id, surveyed runs only).
        self.beacon_holders: dict[str, str | None] = {r.role[-1]: r.id for r in scenario.robots if r.role != "agent"}

    def service(self, name: str, alive: bool) -> None:
        (self.alive_services.add if alive else self.alive_services.discard)(name)

    def robot(self, name: str, alive: bool, run_over: bool) -> Change:
        """Note robot ``name``'s token coming (``alive``) or going; returns what it means."""
        if name not in self.ids:
            return Change.UNKNOWN if alive else Change.NONE
        if alive:
            return self._arrived(name)
        if run_over:
            self.alive_robots.discard(name)  # leaving after the end of the run is no loss
            return Change.NONE
        if name in self.alive_robots and self.grace_s > 0 and name not in self.going:
            self.going[name] = time.monotonic()
            return Change.GOING
        return Change.LOST if name in self.alive_robots else Change.NONE

    def _arrived(self, name: str) -> Change:
        if name in self.going:
            # Back within the grace period (a router restart, a short cut): as if never gone.
            del self.going[name]
            return Change.BACK
        if name in self.lost and name in self.agents and name not in self.stood_in:
            # Back after a cut link: an agent picks up where it was (it did not move).
            self.lost.discard(name)
            self.alive_robots.add(name)
            return Change.REJOINED
        if name in self.lost:
            return Change.REFUSED
        self.alive_robots.add(name)
        return Change.JOINED

    def drop(self, name: str) -> None:
        """``name`` is gone for good: out of the run, and its beacon role to the electee."""
        self.going.pop(name, None)
        self.alive_robots.discard(name)
        self.lost.add(name)
        self.dropped.add(name)
        for role, holder in self.beacon_holders.items():
            if holder == name:
                if name in self.agents:
                    self.stood_in[name] = role
                candidates = self.agents - self.dropped - set(self.beacon_holders.values())
                electing = self.elects and candidates
                self.beacon_holders[role] = min(candidates) if electing else None

    def expired(self) -> list[str]:
        """The robots whose tokens have been gone for longer than the grace period."""
        now = time.monotonic()
        return [name for name, since in self.going.items() if now - since > self.grace_s]

    @property
    def live_agents(self) -> set[str]:
        return self.agents & self.alive_robots
