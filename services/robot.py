"""The robot process: a thin shell that moves messages between Zenoh and a robot program.

It asks the medium for its :class:`RobotSpec`, makes its program (:class:`ProgramHost`: the
built-in of its role or the user's), then for every batch of inboxes on its rx key (one per
tick it was asked, or the ticks it had committed to) steps the program through each, publishes
any fix (``pose/<id>``) and events, and answers the last tick with its bursts
(``tx/<channel>/<id>``) and reply (``reply/<id>``). It subscribes to nothing else but the
run's control key and the medium's liveliness: ground truth never reaches it, by wiring.

A program that raises ends the process with the traceback in its log (exit 7); one whose
``step`` runs past ``spec.step_timeout_s`` is taken for hung: the process logs where it hangs
and exits at once, so its liveliness token goes and the swarm drops it as a frozen robot.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field

from swarm.runtime.exits import ExitCode
from swarm.wire import codec
from swarm.wire.bus import Bus, BusConfig, open_bus
from swarm.wire.keys import Keys
from swarm.wire.protocol import RESEND_BATCHES
from swarm.runtime.process import Mailbox, Rejections, setup_logging, stop_on_signals
from swarm.core.messages import Inbox, Reply
from swarm.core.plugins import PluginError
from swarm.core.programs import ProgramHost

#: How long a robot waits for a medium it lost sight of before it stops, seconds.
MEDIUM_GRACE_S = 10.0
#: Seconds between spec queries that reached no queryable (see fetch_spec).
SPEC_RETRY_S = 0.05
#: Fixes kept to publish again after the medium was briefly out of reach.
RESEND_POSES = 8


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
        rejections = Rejections(log)
        try:
            host = ProgramHost(spec, on_refusal=rejections.reject)
        except PluginError as exc:
            log.error("cannot load its program %s: %s", spec.program, exc)
            return ExitCode.PROGRAM_FAILED
        except Exception:
            log.exception("its program %s failed to start", spec.program)
            return ExitCode.PROGRAM_FAILED
        robot = Robot(keys, robot_id, host, bus, mailbox, log, rejections)
        robot.declare()
        log.info("ready as %s", spec.role)
        code = robot.serve(medium_grace_s)
        robot.report_rejections()
        return code


class Robot:
    """One robot process around its program: inbox batches in, fixes, events and answers out.

    Inbox batches are stepped on Zenoh's thread as they arrive (:meth:`on_inbox`: one tick's
    work without waking the main thread); everything else (signals, control, the medium's
    liveliness, a crash of the program) is a mailbox item the main thread's loop
    (:meth:`serve`) handles, and which decides the exit code.
    """

    def __init__(self, keys: Keys, robot_id: str, host: ProgramHost, bus: Bus, mailbox: Mailbox, log,
                 rejections: Rejections | None = None) -> None:
        self.keys = keys
        self.id = robot_id
        self.host = host
        self.bus = bus
        self.mailbox = mailbox
        self.log = log
        self.rejections = rejections or Rejections(log)
        # When the step under way started (None between steps) and on which thread: a step
        # that runs past the spec's timeout is a hung program (serve).
        self.stepping_since: float | None = None
        self.stepping_thread: int | None = None
        self.stepping_tick = -1
        self.expected_tick = 0  # the first tick of the next batch to run
        self.outbox = Outbox()
        self.batch_ends: deque[int] = deque(maxlen=RESEND_BATCHES)  # last ticks of recent batches
        self.held: dict[int, tuple] = {}  # batches that arrived ahead of a missing one, by first tick
        self.standing: Reply | None = None  # its last reply sent, whose commitment the medium relies on

    def declare(self) -> None:
        keys, bus = self.keys, self.bus
        bus.subscribe(keys.rx(self.id), self.on_inbox)
        bus.subscribe(keys.control, lambda _k, p: self.mailbox.post("control", p))
        bus.serve(keys.introspect(self.id), lambda _k: codec.encode_names("introspect", bus.subscriptions))
        bus.declare_token(keys.alive("robot", self.id))

    # -- inboxes (on Zenoh's thread) ---------------------------------------------------------

    def on_inbox(self, _key: str, payload: bytes) -> None:
        # A bug in the program must end the process visibly, not leave the swarm waiting.
        try:
            self.handle_inbox(payload)
        except Exception:
            self.log.exception("the robot program failed")
            self.mailbox.post("crash")

    def handle_inbox(self, payload: bytes) -> None:
        """Run a batch of inboxes in tick order: at once when it is the next one, later when
        it arrived ahead of one still on its way, never when it is stale or no batch of the
        medium's."""
        try:
            inboxes, answer, resync = codec.decode_inboxes(payload)
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, str(exc))
            return
        if resync:  # dropped and let in again: it carries on from here, what it missed is gone
            if not self._within_commitment(inboxes, answer):
                return
            self.held.clear()
            self.expected_tick = inboxes[0].tick
        if inboxes[-1].tick < self.expected_tick:
            if inboxes[-1].tick not in self.batch_ends:  # else a batch sent again after a reconnection
                self.rejections.reject("stale-tick", f"inbox of tick {inboxes[0].tick} after {self.expected_tick - 1}")
            return
        inboxes = [inbox for inbox in inboxes if inbox.tick >= self.expected_tick]
        if inboxes[0].tick > self.expected_tick > 0:
            # Ahead of a batch that is still on its way (sent again after a reconnection, it
            # can arrive after a newer one): hold it until the gap is filled. The medium keeps
            # at most RESEND_BATCHES unconfirmed: more ahead than that is no batch of its.
            if len(self.held) >= RESEND_BATCHES and inboxes[0].tick not in self.held:
                self.rejections.reject("future-tick", f"inbox of tick {inboxes[0].tick} while {self.expected_tick} is due")
                return
            self.held[inboxes[0].tick] = (inboxes, answer)
            return
        self._run_batch(inboxes, answer)
        while self.expected_tick in self.held:
            self._run_batch(*self.held.pop(self.expected_tick))

    def _within_commitment(self, inboxes: list[Inbox], answer: bool) -> bool:
        """Ticks it is to run unanswered must lie within its standing commitment: the medium
        sends no others, so a batch that claims more is no batch of the medium's."""
        unanswered = inboxes if not answer else inboxes[:-1]
        promise = self.standing
        if unanswered and (promise is None or promise.committed_until < unanswered[-1].tick):
            committed = "nothing" if promise is None else f"up to tick {promise.committed_until}"
            self.rejections.reject("uncommitted-tick", f"batch to run unanswered up to tick {unanswered[-1].tick}; it committed to {committed}")
            return False
        return True

    def _run_batch(self, inboxes: list[Inbox], answer: bool) -> None:
        if not self._within_commitment(inboxes, answer):
            return
        self.expected_tick = inboxes[-1].tick + 1
        self.batch_ends.append(inboxes[-1].tick)
        self.stepping_thread = threading.get_ident()
        for inbox in inboxes:
            self.stepping_tick, self.stepping_since = inbox.tick, time.monotonic()
            step = self.host.step(inbox)
            self.stepping_since = None
            self._publish(inbox.tick, step)
            if inbox is inboxes[-1] and answer:
                self._answer(inbox.tick, step.reply)
            # Else a tick it committed to: the medium already acted on its standing reply, and
            # the host keeps the program to it (a changed action is refused).

    def _publish(self, tick: int, step) -> None:
        """A step's fix (kept to send again) and events."""
        if step.pose is not None:
            pose = (self.keys.pose(self.id), codec.encode_pose(step.pose))
            self.bus.put(*pose)
            self.outbox.poses.append(pose)
        for event_kind, text in step.events:
            self.log.info("%s: %s", event_kind, text)
            self.bus.put(self.keys.event(self.id), codec.encode_event(tick, event_kind, self.id, text))

    def _answer(self, tick: int, reply: Reply) -> None:
        """Answer tick ``tick``: its bursts, then the reply that announces them."""
        answer = [(self.keys.tx(burst.channel, self.id), codec.encode_burst(self.id, tick, seq, burst))
                  for seq, burst in enumerate(reply.bursts)]
        answer.append((self.keys.reply(self.id), codec.encode_reply(reply)))
        for key, data in answer:
            self.bus.put(key, data)
        self.outbox.answer = answer
        self.standing = reply

    # -- the main thread ---------------------------------------------------------------------

    def serve(self, medium_grace_s: float) -> int:
        """Signals, control, crashes and the medium's liveliness, until it stops; returns the
        exit code."""
        medium_lost_at = None
        while True:
            item = self.mailbox.take(timeout_s=0.5)
            self._check_hung()
            if medium_lost_at is not None and time.monotonic() - medium_lost_at > medium_grace_s:
                self.log.error("the medium has been gone for %.0f s; stopping", medium_grace_s)
                return ExitCode.MEDIUM_LOST
            kind = item[0] if item is not None else None
            if kind == "signal":
                return ExitCode.OK
            if kind == "crash":
                return ExitCode.PROGRAM_FAILED
            if kind == "control" and self._told_to_stop(item[1]):
                return ExitCode.OK
            if kind == "medium":
                # Its token also goes when only the link to it does: wait for it to come back.
                if not item[1] and medium_lost_at is None:
                    self.log.warning("lost sight of the medium; waiting up to %.0f s for it", medium_grace_s)
                    medium_lost_at = time.monotonic()
                elif item[1] and medium_lost_at is not None:
                    self.log.info("the medium is back; sending again what it may have missed")
                    medium_lost_at = None
                    self.outbox.resend(self.bus)

    def _check_hung(self) -> None:
        """End the process at once if the program's step has run past its timeout: the thread
        it hangs on cannot be stopped, and a clean close would wait for it."""
        since, timeout = self.stepping_since, self.host.spec.step_timeout_s
        if since is None or time.monotonic() - since <= timeout:
            return
        frame = sys._current_frames().get(self.stepping_thread)
        where = "".join(traceback.format_stack(frame)) if frame is not None else "(its stack is gone)\n"
        self.log.error("the robot program hung: its step of tick %d has run for more than %.1f s; leaving the "
                       "swarm. It is at\n%s", self.stepping_tick, timeout, where)
        logging.shutdown()  # flush the log: nothing else gets out of a process that cannot close
        os._exit(ExitCode.PROGRAM_FAILED)

    def _told_to_stop(self, payload: bytes) -> bool:
        try:
            return codec.decode_control(payload) == "shutdown"
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, str(exc))
            return False

    def report_rejections(self) -> None:
        """Publish what it rejected, per kind (never silent: the launcher and the recorder
        collect these)."""
        counts = dict(self.rejections.counts)  # the host's refusals included (on_refusal)
        if self.host.rejected_readings:
            counts["bad-reading"] = self.host.rejected_readings
        if counts:
            self.bus.put(self.keys.event(self.id), codec.encode_event(
                self.expected_tick, "rejections", self.id, f"{sum(counts.values())} inputs rejected", rejections=counts))


@dataclass
class Outbox:
    """What a robot sent last: its answer to the tick it was last asked, and its latest fixes,
    to send again when the medium comes back after a short absence (they may have been lost)."""

    answer: list[tuple[str, bytes]] = field(default_factory=list)
    poses: deque = field(default_factory=lambda: deque(maxlen=RESEND_POSES))

    def resend(self, bus: Bus) -> None:
        for key, data in [*self.answer, *self.poses]:
            bus.put(key, data)

