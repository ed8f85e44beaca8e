"""Each fix scored once, by the process that owns the truth (swarm.wire.protocol)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np

from swarm.core.evaluate import FixRecord, score
from swarm.core.messages import PublishedFix, Reply
from swarm.runtime.process import Rejections


class FixScoring:
    """Joins the fixes robots publish with the truth of their tick, once each.

    A robot's replies count its fixes (``Reply.fixes``); the medium records the truth of a tick
    at which a fresh reply counted new ones (:meth:`replied`), for those robots, and keeps it
    until that many fixes of that tick are scored. A fix usually arrives before its tick's
    replies are all in (a robot publishes it before it answers): it then waits for the truth.
    A fix of ``(robot, index)`` already scored is one sent again after a reconnection.

    ``publish(record)`` sends each record out. Only the medium's main thread calls in.
    """

    def __init__(self, agents: set[str], ids: list[str], dt_s: float, rejections: Rejections,
                 publish: Callable[[FixRecord], None]) -> None:
        self.ids = ids
        self.dt_s = dt_s
        self.rejections = rejections
        self.publish = publish
        self.announced: dict[str, int] = {rid: 0 for rid in agents}  # fixes counted by replies
        self.scored: Counter[str] = Counter()  # records published
        self._settled: dict[str, set[int]] = {rid: set() for rid in agents}  # indices scored or unscorable
        self._truth: dict[int, dict[str, np.ndarray]] = {}  # tick -> robot -> true pose
        self._owed: dict[int, Counter[str]] = {}  # tick -> robot -> fixes of it to score
        self._waiting: dict[tuple[str, int], PublishedFix] = {}

    def fix(self, pose: PublishedFix, now: int) -> None:
        """A fix arrived during tick ``now`` (the tick being collected, or the last one)."""
        key = (pose.robot, pose.index)
        if pose.robot not in self.announced:
            self.rejections.reject("unknown-robot", f"fix of {pose.robot!r}, not an agent of the scenario")
        elif pose.index in self._settled[pose.robot] or key in self._waiting:
            return  # sent again after a reconnection
        elif pose.tick > now:
            self.rejections.reject("future-tick", f"fix {pose.index} of {pose.robot} for tick {pose.tick} during tick {now}")
        elif pose.tick in self._truth and self._owed[pose.tick][pose.robot] > 0:
            self._score(pose)
        elif pose.tick == now:
            self._waiting[key] = pose  # its tick's replies are not all in yet
        else:
            self._unscorable(pose, f"no fix of {pose.robot} is owed at tick {pose.tick} (during tick {now})")

    def replied(self, tick: int, fresh: dict[str, Reply], truth: Callable[[], np.ndarray]) -> bool:
        """Tick ``tick``'s fresh replies are in; ``truth()`` gives every robot's pose at
        ``tick`` (rows in ``ids`` order), asked for only when a reply counted a new fix.
        Scores the fixes waiting for this tick's truth; returns whether a new fix was counted."""
        owed = Counter()
        for rid, reply in fresh.items():
            if rid in self.announced and reply.fixes > self.announced[rid]:
                owed[rid] = reply.fixes - self.announced[rid]
                self.announced[rid] = reply.fixes
        if owed:
            rows = dict(zip(self.ids, truth()))
            self._truth[tick] = {rid: np.array(rows[rid], dtype=float) for rid in owed}
            self._owed[tick] = owed
        for key, pose in list(self._waiting.items()):
            if pose.tick <= tick:
                del self._waiting[key]
                self.fix(pose, tick + 1)  # its tick is over: scored now, or never
        return bool(owed)

    def _score(self, pose: PublishedFix) -> None:
        record = score(pose, self._truth[pose.tick][pose.robot], self.dt_s)
        self._settled[pose.robot].add(pose.index)
        self.scored[pose.robot] += 1
        owed = self._owed[pose.tick]
        owed[pose.robot] -= 1
        if not +owed:  # every fix of this tick is scored: its truth is no longer needed
            del self._owed[pose.tick], self._truth[pose.tick]
        self.publish(record)

    def _unscorable(self, pose: PublishedFix, why: str) -> None:
        self._settled[pose.robot].add(pose.index)
        self.rejections.reject("unscorable", why)

    def published(self) -> dict[str, int]:
        """Records published so far, for every agent."""
        return {rid: self.scored[rid] for rid in self.announced}

    def outstanding(self, robots: set[str]) -> int:
        """How many fixes of ``robots`` the replies counted (indices ``0 .. fixes - 1``) that are
        neither scored nor found unscorable yet."""
        return sum(self.announced[r] - sum(1 for i in self._settled[r] if i < self.announced[r])
                   for r in robots if r in self.announced)
