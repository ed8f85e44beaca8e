"""The robot process: a thin shell that moves messages between Zenoh and a robot program.

It asks the medium for its :class:`RobotSpec`, then for every batch of inboxes on its rx key
(one per tick it was asked, or the ticks it had committed to) steps the program through each,
publishes any fix (``pose/<id>``) and events, checks the program kept its commitment, and
answers the last tick with its bursts (``tx/<channel>/<id>``) and reply (``reply/<id>``).
It subscribes to nothing else but the run's control key and the medium's liveliness: ground
truth never reaches it, by wiring.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

from swarm.runtime.exits import ExitCode
from swarm.wire import codec
from swarm.wire.bus import Bus, BusConfig, open_bus
from swarm.wire.keys import Keys
from swarm.runtime.process import Mailbox, Rejections, setup_logging, stop_on_signals
from swarm.core.programs import make_program

#: How long a robot waits for a medium it lost sight of before it stops, seconds.
MEDIUM_GRACE_S = 10.0
#: Seconds between spec queries that reached no queryable (see fetch_spec).
SPEC_RETRY_S = 0.05
#: Fixes kept to publish again after the medium was briefly out of reach.
RESEND_POSES = 8
#: Batches the medium may send again after a reconnection (it keeps as many).
RESEND_BATCHES = 16


def wait_for_medium(mailbox: Mailbox, timeout_s: float) -> str | None:
    """Wait for the medium's liveliness token; returns None when it is up, else why not."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        item = mailbox.take(left)
        if item is None:
            break
        if item[0] == "signal":
            return "stopped before the medium came up"
        if item[0] == "medium" and item[1]:
            return None
    return f"no medium within {timeout_s:.0f} s"


def fetch_spec(bus: Bus, keys: Keys, robot_id: str, timeout_s: float = 5.0):
    """Ask the medium (which serves specs before it declares its token) for this robot's spec.

    Across routers its token can reach this robot before its queryable's declaration does; a
    query sent in between reaches nobody and comes back empty at once, so ask again (every
    ``SPEC_RETRY_S``) until ``timeout_s``. (A querier's matching status would say when the
    queryable is known, but the run's access control does not let it through.)"""
    deadline = time.monotonic() + timeout_s
    while True:
        for _key, payload in bus.query(keys.spec(robot_id), timeout_s=max(deadline - time.monotonic(), SPEC_RETRY_S)):
            return codec.decode_spec(payload)
        if time.monotonic() + SPEC_RETRY_S >= deadline:
            return None
        time.sleep(SPEC_RETRY_S)


def run_robot(
    run: str, robot_id: str, bus_config: BusConfig, spec_timeout_s: float = 30.0, medium_grace_s: float = MEDIUM_GRACE_S
) -> int:
    """Run robot ``robot_id`` of run ``run`` until shutdown; returns the exit code.

    A robot that loses sight of the medium (its liveliness token goes) waits ``medium_grace_s``
    for it to come back, as it does when only the network link was cut, then stops."""
    log = setup_logging(f"robot {robot_id}")
    keys = Keys(run)
    mailbox = Mailbox()
    stop_on_signals(mailbox)
    rejections = Rejections(log)
    bus = open_bus(bus_config, log)
    if bus is None:
        return ExitCode.BUS
    with bus:
        bus.watch_liveliness(keys.alive("service", "medium"), lambda _k, alive: mailbox.post("medium", alive))
        problem = wait_for_medium(mailbox, spec_timeout_s)
        if problem:
            log.error("%s", problem)
            return ExitCode.NO_SPEC
        try:
            spec = fetch_spec(bus, keys, robot_id)
        except codec.CodecError as exc:
            log.error("the medium's spec is unreadable: %s", exc)
            return ExitCode.NO_SPEC
        if spec is None:
            log.error("the medium has no spec for %r", robot_id)
            return ExitCode.NO_SPEC
        program = make_program(spec)
        expected_tick = [0]
        outbox = Outbox()
        batch_ends: deque[int] = deque(maxlen=RESEND_BATCHES)  # last ticks of recent batches
        held: dict[int, tuple] = {}  # batches that arrived ahead of a missing one, by first tick
        standing: list = [None]  # its last reply sent, whose commitment the medium relies on

        def on_inbox(_key: str, payload: bytes) -> None:
            # Runs on Zenoh's thread: one tick's work without waking the main thread. A bug in
            # the program must end the process visibly, not leave the swarm waiting.
            try:
                handle_inbox(payload)
            except Exception:
                log.exception("the robot program failed")
                mailbox.post("crash")

        def handle_inbox(payload: bytes) -> None:
            try:
                inboxes, answer, resync = codec.decode_inboxes(payload)
            except codec.CodecError as exc:
                rejections.reject(exc.reason, str(exc))
                return
            if resync:  # dropped and let in again: it carries on from here, what it missed is gone
                if not within_commitment(inboxes, answer):
                    return
                held.clear()
                expected_tick[0] = inboxes[0].tick
            if inboxes[-1].tick < expected_tick[0]:
                if inboxes[-1].tick not in batch_ends:  # else a batch sent again after a reconnection
                    rejections.reject("stale-tick", f"inbox of tick {inboxes[0].tick} after {expected_tick[0] - 1}")
                return
            inboxes = [inbox for inbox in inboxes if inbox.tick >= expected_tick[0]]
            if inboxes[0].tick > expected_tick[0] > 0:
                # Ahead of a batch that is still on its way (sent again after a reconnection,
                # it can arrive after a newer one): hold it until the gap is filled. The medium
                # keeps at most RESEND_BATCHES unconfirmed: more ahead than that is no batch of its.
                if len(held) >= RESEND_BATCHES and inboxes[0].tick not in held:
                    rejections.reject("future-tick", f"inbox of tick {inboxes[0].tick} while {expected_tick[0]} is due")
                    return
                held[inboxes[0].tick] = (inboxes, answer)
                return
            run_batch_of(inboxes, answer)
            while expected_tick[0] in held:
                run_batch_of(*held.pop(expected_tick[0]))

        def within_commitment(inboxes, answer: bool) -> bool:
            # Ticks it is to run unanswered must lie within its standing commitment: the medium
            # sends no others, so a batch that claims more is no batch of the medium's.
            unanswered = inboxes if not answer else inboxes[:-1]
            promise = standing[0]
            if unanswered and (promise is None or promise.committed_until < unanswered[-1].tick):
                committed = "nothing" if promise is None else f"up to tick {promise.committed_until}"
                rejections.reject("uncommitted-tick", f"batch to run unanswered up to tick {unanswered[-1].tick}; it committed to {committed}")
                return False
            return True

        def run_batch_of(inboxes, answer: bool) -> None:
            if not within_commitment(inboxes, answer):
                return
            expected_tick[0] = inboxes[-1].tick + 1
            batch_ends.append(inboxes[-1].tick)
            for inbox in inboxes:
                step = program.step(inbox)
                if step.pose is not None:
                    pose = (keys.pose(robot_id), codec.encode_pose(step.pose))
                    bus.put(*pose)
                    outbox.poses.append(pose)
                for event_kind, text in step.events:
                    log.info("%s: %s", event_kind, text)
                    bus.put(keys.event(robot_id), codec.encode_event(inbox.tick, event_kind, robot_id, text))
                if inbox is not inboxes[-1] or not answer:
                    # A tick it committed to: the medium already acted on its standing reply.
                    promise = standing[0]
                    if promise is None or promise.committed_until < inbox.tick or not step.reply.acts_as(promise):
                        raise RuntimeError(f"the program broke its commitment at tick {inbox.tick}")
                    continue
                answer_out = [(keys.tx(burst.channel, robot_id), codec.encode_burst(robot_id, inbox.tick, seq, burst))
                              for seq, burst in enumerate(step.reply.bursts)]
                answer_out.append((keys.reply(robot_id), codec.encode_reply(step.reply)))
                for key, data in answer_out:
                    bus.put(key, data)
                outbox.answer = answer_out
                standing[0] = step.reply

        bus.subscribe(keys.rx(robot_id), on_inbox)
        bus.subscribe(keys.control, lambda _k, p: mailbox.post("control", p))
        bus.serve(keys.introspect(robot_id), lambda _k: codec.encode_names("introspect", bus.subscriptions))
        bus.declare_token(keys.alive("robot", robot_id))
        log.info("ready as %s", spec.role)
        code = serve(log, mailbox, rejections, medium_grace_s, lambda: outbox.resend(bus))
        counts = dict(rejections.counts)
        if program.rejected_readings:
            counts["bad-reading"] = program.rejected_readings
        if counts:  # never silent: the launcher and the recorder collect these
            bus.put(keys.event(robot_id), codec.encode_event(expected_tick[0], "rejections", robot_id,
                                                            f"{sum(counts.values())} inputs rejected", rejections=counts))
        return code


@dataclass
class Outbox:
    """What a robot sent last: its answer to the tick it was last asked, and its latest fixes,
    to send again when the medium comes back after a short absence (they may have been lost)."""

    answer: list[tuple[str, bytes]] = field(default_factory=list)
    poses: deque = field(default_factory=lambda: deque(maxlen=RESEND_POSES))

    def resend(self, bus: Bus) -> None:
        for key, data in [*self.answer, *self.poses]:
            bus.put(key, data)


def serve(log, mailbox: Mailbox, rejections: Rejections, medium_grace_s: float, on_medium_back) -> int:
    """The robot's main thread: signals, control and the medium's liveliness, until it stops."""
    medium_lost_at = None
    while True:
        item = mailbox.take(timeout_s=0.5)
        if medium_lost_at is not None and time.monotonic() - medium_lost_at > medium_grace_s:
            log.error("the medium has been gone for %.0f s; stopping", medium_grace_s)
            return ExitCode.MEDIUM_LOST
        if item is None:
            continue
        kind = item[0]
        if kind == "signal":
            return ExitCode.OK
        if kind == "crash":
            return ExitCode.PROGRAM_FAILED
        if kind == "medium":
            # Its token also goes when only the link to it does: wait for it to come back.
            if not item[1] and medium_lost_at is None:
                log.warning("lost sight of the medium; waiting up to %.0f s for it", medium_grace_s)
                medium_lost_at = time.monotonic()
            elif item[1] and medium_lost_at is not None:
                log.info("the medium is back; sending again what it may have missed")
                medium_lost_at = None
                on_medium_back()
            continue
        if kind == "control":
            try:
                if codec.decode_control(item[1]) == "shutdown":
                    return ExitCode.OK
            except codec.CodecError as exc:
                rejections.reject(exc.reason, str(exc))
