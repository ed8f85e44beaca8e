"""The medium: its state, wiring and main loop, around the parts of this package."""

from __future__ import annotations

import threading
import time

from swarm.core.messages import Reply
from swarm.core.programs import robot_spec
from swarm.core.scenario import Scenario
from swarm.core.world import World
from swarm.runtime.exits import ExitCode
from swarm.runtime.process import Mailbox, Rejections, setup_logging
from swarm.wire import codec
from swarm.wire.bus import Bus
from swarm.wire.keys import KeyExprError, Keys

from services.medium.answers import Answers
from services.medium.delivery import Delivery
from services.medium.handshake import Acknowledgements, FixLog
from services.medium.membership import Change, Membership
from services.medium.pacing import TickClock
from services.medium.scoring import FixScoring
from services.medium.state import RunState, end_state

#: Publish the truth every this many ticks (and at every tick with a fix, and the last one).
TRUTH_EVERY = 10


class Medium:
    """Runs one scenario's lockstep ticks over ``bus``; :meth:`run` is its main loop.

    ``wait_for``: services whose tokens tick 0 waits for; ``ack_from``: consumers whose
    acknowledgement of the end of the run it waits for before it exits (swarm.wire.protocol).
    """

    def __init__(self, scenario: Scenario, run: str, bus: Bus, wait_for: tuple[str, ...], realtime: float | None,
                 ack_from: tuple[str, ...] = ()) -> None:
        self.scenario = scenario
        self.keys = Keys(run)
        self.bus = bus
        self.wait_for = set(wait_for)
        self.world = World(scenario)
        self.log = setup_logging("medium")
        self.rejections = Rejections(self.log)
        self.mailbox = Mailbox()
        self.state = RunState.STARTING
        self.clock = TickClock(scenario.dt_s, realtime)
        self.members = Membership(scenario)
        self.answers = Answers(scenario, self.keys, self.members, self.rejections)
        self.delivery = Delivery(self.keys, bus)
        self.scoring = FixScoring(self.members.agents, self.world.ids, scenario.dt_s, self.rejections, self._publish_fix)
        self.roles = [r.role for r in scenario.robots]
        self.done: set[str] = set()
        self.needed: set[str] = set()  # robots whose fresh reply the current tick waits for
        self.acks = Acknowledgements(ack_from)
        self.fix_log = FixLog()
        self._final: tuple[str, str] | None = None  # the final status's state and detail
        self._lock = threading.Lock()  # answers, membership and rejections, shared with callbacks
        #: Hosting the router, the medium outlives the others' shutdown: they need it to leave.
        self.hosts_router = bus.hosts_router

    # -- wiring -----------------------------------------------------------------------------

    def declare(self) -> None:
        keys, post = self.keys, self.mailbox.post
        self.bus.serve(keys.spec("*"), self._serve_spec)
        # Replies and bursts are filed on Zenoh's threads; the main thread wakes once per tick.
        self.bus.subscribe(keys.reply("*"), lambda k, p: self._answer(self.answers.file_reply, k, p))
        self.bus.subscribe(keys.tx("*", "*"), lambda k, p: self._answer(self.answers.file_burst, k, p))
        self.bus.subscribe(keys.pose("*"), lambda k, p: post("pose", k, p))
        self.bus.subscribe(keys.ack("*"), lambda k, p: post("ack", k, p))
        self.bus.subscribe(keys.control, lambda k, p: post("control", k, p))
        self.bus.watch_liveliness(keys.alive("*", "*"), lambda k, alive: post("alive", k, alive))
        self.bus.serve(keys.introspect("medium"), lambda _k: codec.encode_names("introspect", self.bus.subscriptions))
        self.bus.declare_token(keys.alive("service", "medium"))

    def _serve_spec(self, key: str) -> bytes | None:
        try:
            _, robot = self.keys.parse(key)
            return codec.encode_spec(robot_spec(self.scenario, robot))
        except (KeyExprError, KeyError, ValueError):
            return None

    def event(self, kind: str, robot: str, text: str, **extra) -> None:
        self.log.info("%s %s: %s", kind, robot, text)
        self.bus.put(self.keys.event("medium"), codec.encode_event(self.world.tick, kind, robot, text, **extra))

    def status(self, state: str, detail: str = "") -> None:
        counted, scored, links = dict(self.scoring.announced), self.scoring.published(), self.world.message_links
        self.bus.put(self.keys.status, codec.encode_status(state, self.world.tick, counted, detail, scored, links))

    def _publish_fix(self, record) -> None:
        payload = codec.encode_fix_record(record)
        self.fix_log.add(record.robot, payload)
        self.bus.put(self.keys.fix(record.robot), payload)

    # -- what arrives -----------------------------------------------------------------------

    def _answer(self, file, key: str, payload: bytes) -> None:
        """File a reply or burst (on a Zenoh thread); wake the main thread when the tick is in."""
        with self._lock:
            robot = file(key, payload, self.world.tick)
            answers = self.answers.by_tick.get(self.world.tick)
            if robot is not None and answers is not None and answers.update(robot):
                if self.needed <= answers.completed:
                    self.mailbox.post("complete")

    def handle(self, item: tuple) -> None:
        """Act on one mailbox item (on the main thread)."""
        kind = item[0]
        if kind == "signal":
            self.state = self.state.on_signal()
        elif kind == "alive":
            with self._lock:
                self._on_liveliness(item[1], item[2])
        elif kind in ("control", "pose", "ack"):
            key, payload = item[1], item[2]
            try:
                if kind == "control":
                    self._on_control(payload)
                elif kind == "pose":
                    self._on_pose(key, payload)
                else:
                    self._on_ack(key, payload)
            except codec.CodecError as exc:
                self.rejections.reject(exc.reason, f"{kind} on {item[1]}: {exc}")
            except KeyExprError as exc:
                self.rejections.reject(exc.reason, str(exc))

    def _on_control(self, payload: bytes) -> None:
        if codec.decode_control(payload) == "shutdown":
            self.state = self.state.on_shutdown()

    def _on_pose(self, key: str, payload: bytes) -> None:
        """A fix a robot published: scored against the truth of its tick (once)."""
        pose = codec.decode_pose(payload)
        self.keys.sender(key, pose.robot)
        self.scoring.fix(pose, self.world.tick)

    def _on_ack(self, key: str, payload: bytes) -> None:
        """A consumer's acknowledgement of the end of the run (swarm.wire.protocol)."""
        service, scored = codec.decode_ack(payload)
        self.keys.sender(key, service)
        self.acks.acknowledged(service, scored)
        lost = self.fix_log.lost_by(scored, self.scoring.published())
        if self._final is not None and lost:  # on the way (a router restart): again, then the status
            for robot, record in lost:
                self.bus.put(self.keys.fix(robot), record)
            self.status(*self._final)

    def _on_liveliness(self, key: str, alive: bool) -> None:
        try:
            _, who, name = self.keys.parse(key)
        except KeyExprError as exc:
            self.rejections.reject(exc.reason, str(exc))
            return
        if who == "service":
            self.members.service(name, alive)
            return
        change = self.members.robot(name, alive, self.state.run_over)
        if change is Change.UNKNOWN:
            self.rejections.reject("unknown-robot", f"liveliness of {name!r}, not in the scenario")
        elif change is Change.BACK:
            self.delivery.resend(name)  # what it missed (duplicates are ignored at both ends)
        elif change is Change.REJOINED:
            self.world.rejoin(name)
            self.event("robot-rejoined", name, f"{name} is back in the swarm")
            self.delivery.resync(name, self.world.tick, tuple(r for r in self.world.ids if r in self.members.dropped))
            self.needed.add(name)
        elif change is Change.REFUSED:
            self._refuse(name)
        elif change is Change.LOST:
            self._drop(name)

    def _refuse(self, name: str) -> None:
        """A dropped beacon, or an agent dropped while it stood in for one, is back: not let in
        (a second transmitter of its role would split the frame); said, and counted."""
        role = self.members.stood_in.get(name)
        if role is None:
            text = f"beacon {name} came back after it was dropped; not let in"
        else:
            holder = self.members.beacon_holders.get(role)
            text = (f"agent {name} came back after it was dropped while standing in for beacon {role} "
                    f"(now {holder or 'nobody'}'s); not let in")
        self.rejections.reject("rejoin", text)
        self.event("robot-refused", name, text)

    def _drop(self, name: str) -> None:
        self.members.drop(name)
        self.world.remove(name)
        self.needed.discard(name)
        # Everyone hears of it in the next inbox and may change course: commitments end with
        # this tick (applied once this tick's fresh replies are in).
        self.delivery.membership_changed_at = self.world.tick
        self.event("robot-lost", name, f"{name} left the swarm (liveliness token gone)")

    def _wait(self) -> None:
        """Handle what arrives for up to half a second; while the run goes on, drop the robots
        gone for longer than their grace period."""
        item = self.mailbox.take(0.5)
        if item is not None:
            self.handle(item)
        if self.members.going and self.state.ticking:
            for name in self.members.expired():
                with self._lock:
                    self._drop(name)

    # -- the run ----------------------------------------------------------------------------

    def run(self, start_timeout_s: float) -> int:
        self.declare()
        if not self._wait_for_members(start_timeout_s):
            return ExitCode.OK if self.state is RunState.EXITING else ExitCode.START_TIMEOUT
        self.state = self.state.on_started()
        self.clock.start()
        self.event("start", "medium", f"{len(self.world.ids)} robots, seed {self.scenario.seed}")
        self.status("running")
        state, detail = self._tick_loop()
        timing = self.clock.timing()  # of the ticks: the wait for the last fixes is not ticking
        while self.state.ticking and self.scoring.outstanding(self.members.live_agents):
            self._wait()  # the last fixes the replies counted (bounded by their robots' tokens)
        self._announce_end(state, detail, timing)
        while self.state is not RunState.EXITING:  # serve (liveliness, specs) until shutdown
            if self.state is RunState.LEAVING and self._released():
                self.state = self.state.on_released()
            else:
                self._wait()
                self._repeat_final_status()
        return ExitCode.OK

    def _repeat_final_status(self) -> None:
        """Until the awaited consumers answer complete, the final status again (every
        STATUS_INTERVAL_S): else a status or an answer lost in an outage leaves both waiting."""
        if self.acks.waiting_for(self.members.alive_services) and self.clock.status_due():
            self.status(*self._final)

    def _wait_for_members(self, timeout_s: float) -> bool:
        """Wait until every robot of the scenario and every awaited service holds its token."""
        deadline = time.monotonic() + timeout_s
        everyone = set(self.world.ids)
        while self.state is RunState.STARTING:
            if everyone <= self.members.alive_robots and self.wait_for <= self.members.alive_services:
                return True
            if time.monotonic() > deadline:
                missing = sorted((everyone - self.members.alive_robots) | (self.wait_for - self.members.alive_services))
                self.status("aborted", f"not ready within {timeout_s:.0f} s: missing {', '.join(missing)}")
                self.log.error("not ready: missing %s", missing)
                return False
            item = self.mailbox.take(0.5)
            if item is not None:
                self.handle(item)
        return False

    def _tick_loop(self) -> tuple[str, str]:
        """Tick until the run ends; returns its end state and why."""
        inboxes = self.world.initial_inboxes()
        while self.state.ticking:
            tick = self.world.tick
            live = [rid for rid in self.world.ids if rid in self.members.alive_robots]
            sent = time.perf_counter()
            with self._lock:
                self.needed = self.delivery.due(live, tick)
            self.delivery.send(live, inboxes, self.needed)
            fresh = self._collect(tick)
            if fresh is None:
                break
            self.clock.answered(time.perf_counter() - sent)
            replies = self._take_replies(tick, fresh)
            if self._finishing(tick):
                return end_state(self.members.live_agents, self.done, tick, self.scenario.max_ticks)
            inboxes = self.world.step(replies)
            for robot, command in self.world.clamped:
                self.rejections.reject("command", f"{robot} commanded (v, omega) = {command}: clamped to the scenario's limits")
            self.clock.pace(self.world.tick)
            if self.clock.status_due():
                self.status("running")
        return "aborted", "stopped before the run finished"

    def _collect(self, tick: int) -> dict[str, Reply] | None:
        """Block until every robot due to answer ``tick`` did; its fresh replies (None when
        the run was stopped)."""
        while self.state.ticking:
            with self._lock:
                answers = self.answers.of(tick)
                if self.needed <= answers.completed:
                    return {rid: answers.reply(rid) for rid in self.world.ids if rid in self.needed}
            self._wait()
        return None

    def _take_replies(self, tick: int, fresh: dict[str, Reply]) -> dict[str, Reply]:
        """Act on tick ``tick``'s fresh replies: commitments, fixes to score, the truth; returns
        every live robot's standing reply, which the world steps with."""
        for rid, reply in fresh.items():
            self.answers.standing[rid] = reply
            self.delivery.confirmed(rid, reply)
            if rid in self.members.agents and reply.done:
                self.done.add(rid)
        with self._lock:
            self.delivery.end_commitments()
        self.scoring.replied(tick, fresh, self.world.truth)
        # Truth every TRUTH_EVERY ticks (the recorder's trails, the launcher's fault schedule) and
        # at the last: fixes are scored here, so no consumer needs the truth of a fix's tick.
        if tick % TRUTH_EVERY == 0 or self._finishing(tick):
            self.delivery.truth(codec.encode_truth(tick, self.world.ids, self.roles, self.world.truth()))
        with self._lock:
            self.answers.by_tick.pop(tick, None)
        return {rid: self.answers.standing[rid] for rid in self.world.ids if rid in self.members.alive_robots}

    def _finishing(self, tick: int) -> bool:
        """Whether the run ends with ``tick``: every live agent done, or ``max_ticks``."""
        return self.members.live_agents <= self.done or tick + 1 >= self.scenario.max_ticks

    def _announce_end(self, state: str, detail: str, timing: dict) -> None:
        """The closing event (with the ticks' ``timing``) and the final status, after every fix
        scored so far."""
        self.acks.final_status(self.scoring.published())
        self.event(state, "medium", detail, rejections=dict(self.rejections.counts), timing=timing)
        self.status(state, detail)
        self._final = (state, detail)
        self.log.info("%s at tick %d: %s", state, self.world.tick, detail)
        self.state = self.state.on_final_status()

    def _released(self) -> bool:
        """After shutdown: every awaited consumer still alive acknowledged the final counts,
        and, hosting the router, nobody else needs it to leave (robots, services that did not
        acknowledge)."""
        others = self.members.alive_robots or self.members.alive_services - {"medium", "launcher"} - self.acks.done()
        return not self.acks.waiting_for(self.members.alive_services) and not (self.hosts_router and others)
