"""Inboxes out: per tick to the robots due to answer, in batches to those under a commitment,
and again after a reconnection."""

from __future__ import annotations

from collections import deque

from swarm.core.messages import Inbox, Reply
from swarm.wire import codec
from swarm.wire.bus import Bus
from swarm.wire.keys import Keys
from swarm.wire.protocol import RESEND_BATCHES

#: A robot under a long commitment gets its inboxes at least every this many ticks.
MAX_BATCH = 100
#: Truth messages kept to send again when a robot is back within the grace period.
RECENT_TRUTH = 8


class Delivery:
    """What each robot is sent, and when.

    A robot whose last fresh reply committed to the same actions up to a later tick
    (``Reply.until``) is not asked before then: its inboxes are kept and sent in one batch
    when its answer is due (or every :data:`MAX_BATCH` ticks of a long commitment). The
    batches a robot has not confirmed by answering are kept to send again, as are the latest
    truth messages.
    """

    def __init__(self, keys: Keys, bus: Bus) -> None:
        self.keys = keys
        self.bus = bus
        self.commit_until: dict[str, int] = {}
        self.pending: dict[str, list[Inbox]] = {}
        self.unconfirmed: dict[str, deque[bytes]] = {}  # batches sent since its last answer
        self.recent_truth: deque[bytes] = deque(maxlen=RECENT_TRUTH)
        #: The tick of the last membership change not yet applied to the commitments.
        self.membership_changed_at: int | None = None

    def due(self, live: list[str], tick: int) -> set[str]:
        """The robots whose fresh reply tick ``tick`` waits for."""
        return {rid for rid in live if self.commit_until.get(rid, -1) < tick}

    def send(self, live: list[str], inboxes: dict[str, Inbox], due: set[str]) -> None:
        """Queue every live robot's inbox of the tick; send the queues of those due."""
        for rid in live:
            queue = self.pending.setdefault(rid, [])
            queue.append(inboxes[rid])
            if rid in due:
                self._deliver(rid, queue, answer=True)
                queue.clear()
            elif len(queue) >= MAX_BATCH:  # a long commitment, delivered in parts
                self._deliver(rid, queue, answer=False)
                queue.clear()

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

    def confirmed(self, rid: str, reply: Reply) -> None:
        """``rid`` answered with ``reply``: it has had everything so far, and stands by it."""
        self.commit_until[rid] = reply.committed_until
        self.unconfirmed.pop(rid, None)

    def end_commitments(self) -> None:
        """After a membership change everyone hears of it in the next inbox and may change
        course: commitments end with the tick of the change."""
        if self.membership_changed_at is not None:
            for rid in self.commit_until:
                self.commit_until[rid] = min(self.commit_until[rid], self.membership_changed_at)
            self.membership_changed_at = None

    def resync(self, rid: str, tick: int, dropped: tuple[str, ...]) -> None:
        """Let ``rid`` in again at ``tick``: this tick's inboxes went out while it was away, so
        it hears nothing this tick, and answers it. It hears of every robot ``dropped`` so far,
        itself included, which it never heard of while it was away: every other agent's roster
        lacks them for good, and so must its own, or it would elect itself, or someone gone,
        when a beacon leaves (swarm.core.programs)."""
        self.pending[rid], self.commit_until[rid] = [], -1
        self.bus.put(self.keys.rx(rid), codec.encode_inboxes([Inbox(tick=tick, lost=dropped)], resync=True))

    def truth(self, payload: bytes) -> None:
        self.bus.put(self.keys.truth, payload)
        self.recent_truth.append(payload)

    def resend(self, rid: str) -> None:
        """Send a robot that was briefly out of reach the batches it has not confirmed again,
        and everyone the latest truth messages (a fix's truth may have been lost on the way)."""
        for payload in self.unconfirmed.get(rid, ()):
            self.bus.put(self.keys.rx(rid), payload)
        for payload in self.recent_truth:
            self.bus.put(self.keys.truth, payload)
