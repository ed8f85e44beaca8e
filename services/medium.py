"""The radio-medium service: owns ground truth and the sim clock, runs the lockstep ticks.

Per tick ``k``: publish the truth of tick ``k``, send every live robot its Inbox, wait until
every live robot's reply for ``k`` (and the bursts it announced) is in, then
:meth:`swarm.core.world.World.step` computes the deliveries and motion. A robot whose last reply
committed to the same actions up to a later tick (``Reply.until``) is not asked before then:
its inboxes are kept and sent in one batch when its answer is due, which is what lets many
robot processes keep up (a beacon answers once, an agent once per averaging or per segment). Membership comes from
liveliness tokens: a robot whose token goes (killed, or hung past its lease) is dropped and the
run goes on. The run ends when every live agent replies done (or at ``max_ticks``); the medium
then announces ``finished`` (``incomplete`` at ``max_ticks`` with agents not done) and serves
until the launcher's shutdown.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field


from swarm.runtime.exits import ExitCode
from swarm.wire import codec
from swarm.wire.bus import Bus, BusConfig, open_bus
from swarm.core.scenario import Scenario
from swarm.core.evaluate import LatencyHistogram
from swarm.wire.keys import Keys, KeyExprError
from swarm.core.messages import Burst, Inbox, Reply
from swarm.runtime.process import Mailbox, Rejections, setup_logging, stop_on_signals
from swarm.core.programs import robot_spec
from swarm.core.world import World

#: Publish a progress status at most this often (seconds of wall time).
STATUS_INTERVAL_S = 0.25
#: Publish the truth every this many ticks (and at every tick with a fix, and the last one).
TRUTH_EVERY = 10
#: A robot under a long commitment gets its inboxes at least every this many ticks.
MAX_BATCH = 100
#: Truth messages kept to send again to a robot back within the grace period, and batches
#: per robot (those it has not confirmed by answering).
RECENT_TRUTH = 8
RESEND_BATCHES = 16


@dataclass
class _TickAnswers:
    """Replies and bursts received for one tick, per robot."""

    replies: dict[str, tuple[Reply, int]] = field(default_factory=dict)
    bursts: dict[str, dict[int, Burst]] = field(default_factory=dict)
    completed: set[str] = field(default_factory=set)

    def update(self, robot: str) -> bool:
        """Note that ``robot`` may now be complete (its reply and every burst it announced are
        in); returns whether it is."""
        entry = self.replies.get(robot)
        # Only bursts numbered below the count the reply announced fill it (others are dropped).
        if entry is not None and sum(1 for i in self.bursts.get(robot, {}) if i < entry[1]) >= entry[1]:
            self.completed.add(robot)
            return True
        return False

    def reply(self, robot: str) -> Reply:
        reply, n = self.replies[robot]
        bursts = self.bursts.get(robot, {})
        return Reply(
            robot=reply.robot, tick=reply.tick, channel=reply.channel,
            bursts=tuple(bursts[i] for i in sorted(bursts) if i < n),
            command=reply.command, fixes=reply.fixes, done=reply.done, until=reply.until,
        )


class Medium:
    """The medium's state machine around a :class:`World`; :meth:`run` is its main loop."""

    def __init__(self, scenario: Scenario, run: str, bus: Bus, wait_for: tuple[str, ...], realtime: float | None):
        self.scenario = scenario
        self.keys = Keys(run)
        self.bus = bus
        self.wait_for = set(wait_for)
        self.realtime = realtime
        self.world = World(scenario)
        self.log = setup_logging("medium")
        self.rejections = Rejections(self.log)
        self.mailbox = Mailbox()
        self.alive_robots: set[str] = set()
        self.alive_services: set[str] = set()
        self.agents = {r.id for r in scenario.robots if r.role == "agent"}
        #: Who may send as each beacon role: its scenario robot, then whom the agents elect when
        #: it is lost (swarm.core.programs: the live agent with the smallest id, surveyed runs only).
        self.beacon_holders: dict[str, str | None] = {r.role[-1]: r.id for r in scenario.robots if r.role != "agent"}
        self.roles = [r.role for r in scenario.robots]
        self.done: set[str] = set()
        self.fixes: dict[str, int] = {rid: 0 for rid in self.agents}
        self.lost: set[str] = set()
        self.answers: dict[int, _TickAnswers] = {}
        # Commitments (Reply.until): a robot's last fresh reply stands until commit_until, so
        # it answers only when that runs out, and gets the inboxes in between in one batch.
        self.standing: dict[str, Reply] = {}
        self.commit_until: dict[str, int] = {}
        self.pending: dict[str, list[Inbox]] = {}
        self.needed: set[str] = set()  # robots whose fresh reply the current tick waits for
        self.membership_changed_at: int | None = None
        self.ended = False  # the run is over: robots now leave because they were told to
        #: Robots whose token went less than ``grace_s`` ago, and since when.
        self.grace_s = scenario.reconnect_grace_ms / 1000.0
        self.going: dict[str, float] = {}
        self.unconfirmed: dict[str, deque[bytes]] = {}  # batches sent since its last answer
        self.recent_truth: deque[bytes] = deque(maxlen=RECENT_TRUTH)
        self._lock = threading.Lock()  # answers, alive sets and rejections, shared with callbacks
        self.stopping = False
        self.signalled = False
        #: Hosting the router, the medium outlives the others' shutdown: they need it to leave.
        self.hosts_router = bus.hosts_router

    # -- wiring -----------------------------------------------------------------------------

    def declare(self) -> None:
        keys, post = self.keys, self.mailbox.post
        self.bus.serve(keys.spec("*"), self._serve_spec)
        # Replies and bursts are filed on Zenoh's threads; the main thread wakes once per tick.
        self.bus.subscribe(keys.reply("*"), lambda k, p: self._answer(self._on_reply, k, p))
        self.bus.subscribe(keys.tx("*", "*"), lambda k, p: self._answer(self._on_burst, k, p))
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
        self.bus.put(self.keys.status, codec.encode_status(state, self.world.tick, dict(self.fixes), detail))

    # -- mailbox handling -------------------------------------------------------------------

    def handle(self, item: tuple) -> None:
        kind = item[0]
        if kind == "signal":
            self.stopping = self.signalled = True
        elif kind == "control":
            try:
                if codec.decode_control(item[2]) == "shutdown":
                    self.stopping = True
            except codec.CodecError as exc:
                self.rejections.reject(exc.reason, str(exc))
        elif kind == "alive":
            with self._lock:
                self._on_liveliness(item[1], item[2])

    def _answer(self, handler, key: str, payload: bytes) -> None:
        """File a reply or burst (on a Zenoh thread); wake the main thread when the tick is in."""
        with self._lock:
            robot = handler(key, payload)
            answers = self.answers.get(self.world.tick)
            if robot is not None and answers is not None and answers.update(robot):
                if self.needed <= answers.completed:
                    self.mailbox.post("complete")

    def _on_liveliness(self, key: str, alive: bool) -> None:
        try:
            _, who, name = self.keys.parse(key)
        except KeyExprError as exc:
            self.rejections.reject("key", str(exc))
            return
        if who == "service":
            (self.alive_services.add if alive else self.alive_services.discard)(name)
            return
        if name not in self.world.index:
            if alive:
                self.rejections.reject("unknown-robot", f"liveliness of {name!r}, not in the scenario")
            return
        if alive and name in self.going:
            # Back within the grace period (a router restart, a short cut): as if never gone,
            # but what it missed is sent again (duplicates are ignored at both ends).
            del self.going[name]
            self._resend(name)
            return
        if alive:
            if name in self.lost and name in self.agents:
                # Back after a cut link: an agent picks up where it was (it did not move).
                self.lost.discard(name)
                self.alive_robots.add(name)
                self.world.rejoin(name)
                self.event("robot-rejoined", name, f"{name} is back in the swarm")
                # This tick's inboxes went out while it was away: it hears nothing this tick,
                # and answers it.
                self.pending[name], self.commit_until[name] = [], -1
                self.needed.add(name)
                self.bus.put(self.keys.rx(name), codec.encode_inboxes([Inbox(tick=self.world.tick)], resync=True))
            elif name in self.lost:
                # A beacon's role may have been taken over: a second one would split the frame.
                self.rejections.reject("rejoin", f"beacon {name} came back after it was dropped; not let in")
            else:
                self.alive_robots.add(name)
        elif self.ended:
            self.alive_robots.discard(name)  # leaving after the end of the run is no loss
        elif name in self.alive_robots and self.grace_s > 0 and name not in self.going:
            self.going[name] = time.monotonic()  # dropped only if not back within the grace period
        elif name in self.alive_robots:
            self._drop(name)

    def _drop(self, name: str) -> None:
        self.going.pop(name, None)
        self.alive_robots.discard(name)
        self.lost.add(name)
        self.world.remove(name)
        for role, holder in self.beacon_holders.items():
            if holder == name:
                live_agents = self.agents - self.lost
                electing = self.scenario.agent.localizer == "surveyed" and live_agents
                self.beacon_holders[role] = min(live_agents) if electing else None
        self.needed.discard(name)
        # Everyone hears of it in the next inbox and may change course: commitments end
        # with this tick (applied once this tick's fresh replies are in).
        self.membership_changed_at = self.world.tick
        self.event("robot-lost", name, f"{name} left the swarm (liveliness token gone)")

    def _expire_going(self) -> None:
        """Drop the robots whose tokens have been gone for longer than the grace period."""
        now = time.monotonic()
        for name in [n for n, since in self.going.items() if now - since > self.grace_s]:
            with self._lock:
                self._drop(name)

    def _resend(self, name: str) -> None:
        """Send a robot that was briefly out of reach the batches it has not confirmed again,
        and everyone the latest truth messages (a fix's truth may have been lost on the way)."""
        for payload in self.unconfirmed.get(name, ()):
            self.bus.put(self.keys.rx(name), payload)
        for payload in self.recent_truth:
            self.bus.put(self.keys.truth, payload)

    def _sender(self, key: str, payload_robot: str, kind: str) -> str | None:
        try:
            parts = self.keys.parse(key)
        except KeyExprError as exc:
            self.rejections.reject("key", str(exc))
            return None
        robot = parts[-1]
        if robot != payload_robot:
            self.rejections.reject("mismatch", f"{kind} on {key} claims to be from {payload_robot!r}")
            return None
        if robot not in self.alive_robots:
            self.rejections.reject("unknown-robot", f"{kind} from {robot!r}, not a live robot of the scenario")
            return None
        return robot

    def _check_tick(self, tick: int, robot: str, kind: str) -> bool:
        standing = self.standing.get(robot)
        if standing is not None and tick == standing.tick < self.world.tick:
            return False  # its last answer sent again after a reconnection: already acted on
        if tick < self.world.tick:
            self.rejections.reject("stale-tick", f"{kind} of {robot} for tick {tick} during tick {self.world.tick}")
            return False
        if tick > self.world.tick:
            self.rejections.reject("future-tick", f"{kind} of {robot} for tick {tick} during tick {self.world.tick}")
            return False
        return True

    def _on_reply(self, key: str, payload: bytes) -> str | None:
        """File a reply; returns its robot, or None when it was rejected."""
        try:
            reply, n_bursts = codec.decode_reply(payload)
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, f"reply on {key}: {exc}")
            return None
        robot = self._sender(key, reply.robot, "reply")
        if robot is None or not self._check_tick(reply.tick, robot, "reply"):
            return None
        answers = self.answers.setdefault(reply.tick, _TickAnswers())
        if robot in answers.replies:
            if answers.replies[robot][0] != reply:  # the same one again is a resend, not an error
                self.rejections.reject("duplicate", f"second reply of {robot} for tick {reply.tick}")
            return None
        answers.replies[robot] = (reply, n_bursts)
        return robot

    def _on_burst(self, key: str, payload: bytes) -> str | None:
        """File a burst; returns its robot, or None when it was rejected."""
        try:
            robot_claim, tick, seq, burst = codec.decode_burst(payload)
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, f"tx on {key}: {exc}")
            return None
        robot = self._sender(key, robot_claim, "tx")
        if robot is None:
            return None
        # What a burst says is checked before its tick: a forged one is counted as such.
        if self.keys.parse(key)[1] != str(burst.channel):
            self.rejections.reject("mismatch", f"tx on {key} claims channel {burst.channel}")
            return None
        if burst.channel not in self.scenario.channels or any(s >= self.scenario.slots_per_tick for s in burst.slots):
            self.rejections.reject("field", f"tx of {robot}: channel {burst.channel} or slots {burst.slots} out of range")
            return None
        if burst.kind not in ("beacon", "chatter"):
            self.rejections.reject("field", f"tx of {robot}: kind {burst.kind!r} is neither beacon nor chatter")
            return None
        if burst.kind == "beacon" and self.beacon_holders.get(burst.role) != robot:
            self.rejections.reject("impersonation", f"tx of {robot} as beacon {burst.role!r}, held by {self.beacon_holders.get(burst.role)!r}")
            return None
        if burst.kind != "beacon" and (burst.role or burst.coordinates is not None or burst.ranges is not None):
            self.rejections.reject("impersonation", f"{burst.kind} tx of {robot} carries a beacon's role or coordinates")
            return None
        if not self._check_tick(tick, robot, "tx"):
            return None
        mine = self.answers.setdefault(tick, _TickAnswers()).bursts.setdefault(robot, {})
        # One radio sends at most one packet per slot: more than slots_per_tick packets in a
        # tick is no transmitter's (and would cost the tick's arrays their size).
        sent = sum(len(b.slots) for i, b in mine.items() if i != seq) + len(burst.slots)
        if seq >= self.scenario.slots_per_tick or sent > self.scenario.slots_per_tick:
            self.rejections.reject("field", f"tx of {robot}: burst {seq} makes {sent} packets in tick {tick}, more than slots_per_tick")
            return None
        mine[seq] = burst
        return robot

    def _deliver(self, rid: str, queue: list[Inbox], answer: bool) -> None:
        """Send ``queue``'s inboxes to ``rid``: in one payload when it fits ``MAX_PAYLOAD``,
        else in consecutive parts of which only the last carries ``answer`` (a robot refuses an
        oversized payload, and would then never answer)."""
        if answer and len(queue) == 1:
            payload = codec.encode_inbox(queue[0])
        else:
            payload = codec.encode_inboxes(queue, answer=answer)
        if len(payload) > codec.MAX_PAYLOAD and len(queue) > 1:
            half = len(queue) // 2
            self._deliver(rid, queue[:half], answer=False)
            self._deliver(rid, queue[half:], answer)
            return
        self.bus.put(self.keys.rx(rid), payload)
        self.unconfirmed.setdefault(rid, deque(maxlen=RESEND_BATCHES)).append(payload)

    # -- the run ----------------------------------------------------------------------------

    def wait_for_members(self, timeout_s: float) -> bool:
        """Wait until every robot of the scenario and every awaited service holds its token."""
        deadline = time.monotonic() + timeout_s
        everyone = set(self.world.ids)
        while not self.stopping:
            if everyone <= self.alive_robots and self.wait_for <= self.alive_services:
                return True
            if time.monotonic() > deadline:
                missing = sorted((everyone - self.alive_robots) | (self.wait_for - self.alive_services))
                self.status("aborted", f"not ready within {timeout_s:.0f} s: missing {', '.join(missing)}")
                self.log.error("not ready: missing %s", missing)
                return False
            item = self.mailbox.take(0.5)
            if item is not None:
                self.handle(item)
        return False

    def run(self, start_timeout_s: float) -> int:
        self.declare()
        if not self.wait_for_members(start_timeout_s):
            return ExitCode.OK if self.stopping else ExitCode.START_TIMEOUT
        self.event("start", "medium", f"{len(self.world.ids)} robots, seed {self.scenario.seed}")
        self.status("running")
        inboxes = self.world.initial_inboxes()
        last_status = time.monotonic()
        wall_start = time.monotonic()
        latencies = LatencyHistogram()  # per tick: first inbox sent -> last reply in
        state, detail = "finished", ""
        while not self.stopping:
            tick = self.world.tick
            live = [rid for rid in self.world.ids if rid in self.alive_robots]
            sent = time.perf_counter()
            with self._lock:
                self.needed = {rid for rid in live if self.commit_until.get(rid, -1) < tick}
            for rid in live:
                queue = self.pending.setdefault(rid, [])
                queue.append(inboxes[rid])
                if rid in self.needed:
                    self._deliver(rid, queue, answer=True)
                    queue.clear()
                elif len(queue) >= MAX_BATCH:  # a long commitment, delivered in parts
                    self._deliver(rid, queue, answer=False)
                    queue.clear()
            fresh = self._collect(tick)
            if fresh is None:
                break
            latencies.add(time.perf_counter() - sent)
            fixes_before = dict(self.fixes)
            for rid, reply in fresh.items():
                self.standing[rid] = reply
                self.commit_until[rid] = reply.committed_until
                self.unconfirmed.pop(rid, None)  # its answer says it has had everything so far
                if rid in self.agents:
                    self.fixes[rid] = reply.fixes
                    if reply.done:
                        self.done.add(rid)
            with self._lock:
                if self.membership_changed_at is not None:
                    for rid in self.commit_until:
                        self.commit_until[rid] = min(self.commit_until[rid], self.membership_changed_at)
                    self.membership_changed_at = None
            replies = {rid: self.standing[rid] for rid in self.world.ids if rid in self.alive_robots}
            # Truth every TRUTH_EVERY ticks and at every tick a fix was made (fixes come with fresh
            # replies), so every fix can be scored without flooding the recorder and launcher.
            fixed = any(rid in self.agents and reply.fixes > fixes_before.get(rid, 0) for rid, reply in fresh.items())
            if fixed or tick % TRUTH_EVERY == 0 or self._finishing(tick):
                payload = codec.encode_truth(tick, self.world.ids, self.roles, self.world.truth())
                self.bus.put(self.keys.truth, payload)
                self.recent_truth.append(payload)
            with self._lock:
                self.answers.pop(tick, None)
            if self._finishing(tick):
                live_agents = self.agents & self.alive_robots
                detail = "every agent is done" if live_agents else "no agent left"
                if tick + 1 >= self.scenario.max_ticks and not live_agents <= self.done:
                    state = "incomplete"
                    detail = f"max_ticks {self.scenario.max_ticks} reached with {len(live_agents - self.done)} of {len(live_agents)} agents not done"
                if not live_agents:
                    state = "aborted"  # nobody finished the job (or they were all told to stop)
                break
            inboxes = self.world.step(replies)
            for robot, command in self.world.clamped:
                self.rejections.reject("command", f"{robot} commanded (v, omega) = {command}: clamped to the scenario's limits")
            if self.realtime:
                delay = wall_start + self.world.tick * self.scenario.dt_s / self.realtime - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if time.monotonic() - last_status > STATUS_INTERVAL_S:
                last_status = time.monotonic()
                self.status("running")
        if self.stopping:
            state, detail = "aborted", "stopped before the run finished"
        wall = time.monotonic() - wall_start
        ticks = latencies.total
        timing = {"ticks": ticks, "wall_s": wall, "ticks_per_s": ticks / wall if wall > 0 else 0.0}
        if ticks:
            timing.update(p50_ms=1e3 * latencies.percentile(50), p99_ms=1e3 * latencies.percentile(99))
        with self._lock:
            self.ended = True
        self.event(state, "medium", detail, rejections=dict(self.rejections.counts), timing=timing)
        self.status(state, detail)
        self.log.info("%s at tick %d: %s", state, self.world.tick, detail)
        while not self._may_exit():  # serve (liveliness, specs) until the launcher's shutdown
            item = self.mailbox.take(0.5)
            if item is not None:
                self.handle(item)
        return ExitCode.OK

    def _finishing(self, tick: int) -> bool:
        """Whether the run ends with ``tick``: every live agent done, or ``max_ticks``."""
        return (self.agents & self.alive_robots) <= self.done or tick + 1 >= self.scenario.max_ticks

    def _may_exit(self) -> bool:
        if self.signalled or not self.stopping:
            return self.signalled
        return not self.hosts_router or not (self.alive_robots or self.alive_services - {"medium", "launcher"})

    def _collect(self, tick: int) -> dict[str, Reply] | None:
        """Block until every robot due to answer ``tick`` did; its fresh replies (None when
        stopping)."""
        while not self.stopping:
            with self._lock:
                answers = self.answers.setdefault(tick, _TickAnswers())
                if self.needed <= answers.completed:
                    return {rid: answers.reply(rid) for rid in self.world.ids if rid in self.needed}
            item = self.mailbox.take(0.5)
            if item is not None:
                self.handle(item)
            if self.going:
                self._expire_going()
        return None


def run_medium(
    scenario: Scenario,
    run: str,
    bus_config: BusConfig,
    wait_for: tuple[str, ...] = (),
    realtime: float | None = None,
    start_timeout_s: float = 60.0,
) -> int:
    """Run the medium of ``scenario`` for run ``run``; returns the exit code."""
    bus = open_bus(bus_config, setup_logging("medium"))
    if bus is None:
        return ExitCode.BUS
    with bus:
        medium = Medium(scenario, run, bus, wait_for, realtime)
        stop_on_signals(medium.mailbox)
        return medium.run(start_timeout_s)
