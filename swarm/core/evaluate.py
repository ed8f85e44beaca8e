"""Scoring fixes against ground truth (done outside the robots, which never see truth)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from swarm.core.messages import PublishedFix


@dataclass(frozen=True)
class FixRecord:
    """One fix next to the truth at its tick, global frame; the unit of every summary."""

    robot: str
    tick: int
    index: int
    sim_time_s: float
    method: str
    truth: tuple[float, float, float]
    truth_heading_rad: float
    estimate: tuple[float, float, float] | None
    heading_rad: float | None
    error_m: float | None
    heading_error_rad: float | None
    reason: str | None
    covariance: tuple[tuple[float, ...], ...] | None = None

    def to_dict(self) -> dict:
        """Plain data for JSON (``summary["fixes"]`` format)."""
        return {
            "robot": self.robot,
            "tick": self.tick,
            "index": self.index,
            "sim_time_s": self.sim_time_s,
            "method": self.method,
            "truth": list(self.truth),
            "truth_heading_rad": self.truth_heading_rad,
            "estimate": None if self.estimate is None else list(self.estimate),
            "heading_rad": self.heading_rad,
            "error_m": self.error_m,
            "heading_error_rad": self.heading_error_rad,
            "reason": self.reason,
            "covariance": None if self.covariance is None else [list(r) for r in self.covariance],
        }


def score(pose: PublishedFix, truth: np.ndarray, dt_s: float) -> FixRecord:
    """Compare a published fix with the robot's true global pose ``(x, y, z, heading)``."""
    fix = pose.fix
    truth = np.asarray(truth, dtype=float)
    estimate = heading = error = heading_error = covariance = None
    if fix.ok:
        estimate = tuple(float(v) for v in fix.position)
        heading = float(fix.heading)
        error = float(np.linalg.norm(fix.position - truth[:3]))
        heading_error = float(np.remainder(heading - truth[3] + np.pi, 2 * np.pi) - np.pi)
        if fix.covariance is not None:
            covariance = tuple(tuple(float(v) for v in row) for row in fix.covariance)
    return FixRecord(
        robot=pose.robot,
        tick=pose.tick,
        index=pose.index,
        sim_time_s=pose.tick * dt_s,
        method=fix.method,
        truth=tuple(float(v) for v in truth[:3]),
        truth_heading_rad=float(truth[3]),
        estimate=estimate,
        heading_rad=heading,
        error_m=error,
        heading_error_rad=heading_error,
        reason=fix.reason,
        covariance=covariance,
    )


def per_robot_table(records: list[FixRecord]) -> list[dict]:
    """Per robot: fixes, failed fixes, mean and max position error (metres)."""
    rows = []
    for robot in sorted({r.robot for r in records}):
        mine = [r for r in records if r.robot == robot]
        errors = [r.error_m for r in mine if r.error_m is not None]
        rows.append(
            {
                "robot": robot,
                "fixes": len(mine),
                "failed": len(mine) - len(errors),
                "mean_error_m": float(np.mean(errors)) if errors else None,
                "max_error_m": float(np.max(errors)) if errors else None,
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """The per-robot table as aligned text."""
    lines = [f"{'robot':<10} {'fixes':>5} {'failed':>6} {'mean err m':>10} {'max err m':>9}"]
    for row in rows:
        mean = "-" if row["mean_error_m"] is None else f"{row['mean_error_m']:.3f}"
        worst = "-" if row["max_error_m"] is None else f"{row['max_error_m']:.3f}"
        lines.append(f"{row['robot']:<10} {row['fixes']:>5} {row['failed']:>6} {mean:>10} {worst:>9}")
    return "\n".join(lines)


class ScoredFixes:
    """The scored fixes a consumer of the medium's ``fix/<robot>`` key has, once each.

    The medium scores every fix once and announces in its final status how many it published
    per robot (swarm.wire.protocol); a record that arrives again (after a reconnection) has the
    same ``(robot, index)`` and is not counted twice. :meth:`complete` says whether the counts
    announced have been reached, which is when the consumer may acknowledge the end of the run.
    """

    def __init__(self, keep_records: bool = True) -> None:
        #: Whether :attr:`records` keeps every record (a summary lists them) or stays empty (a
        #: consumer that handles each record once only needs the counts).
        self.keep_records = keep_records
        self.records: list[FixRecord] = []
        self.counts: Counter[str] = Counter()
        self._seen: set[tuple[str, int]] = set()

    def add(self, record: FixRecord) -> bool:
        """Keep ``record``; False when it was already there (the same fix sent again)."""
        key = (record.robot, record.index)
        if key in self._seen:
            return False
        self._seen.add(key)
        self.counts[record.robot] += 1
        if self.keep_records:
            self.records.append(record)
        return True

    def scored(self, robot: str) -> int:
        """How many records of ``robot`` are in."""
        return self.counts[robot]

    def complete(self, announced: dict[str, int]) -> bool:
        """Whether every robot's count in ``announced`` (the final status's ``scored``) is in."""
        return all(self.counts[robot] >= n for robot, n in announced.items())


class LatencyHistogram:
    """Percentiles of a run's tick latencies in constant memory (a run may last days).

    Latencies fall into geometric bins ``[LOW * RATIO**k, LOW * RATIO**(k+1))`` from ``LOW`` =
    1 us to ``HIGH`` = 1000 s; a percentile is read as its bin's geometric centre, within
    ``sqrt(RATIO) - 1`` = 0.25 % of the exact value (values outside the range, inf included,
    are clamped; a NaN is no latency and counts in ``rejected``).
    """

    LOW, HIGH, RATIO = 1e-6, 1e3, 1.005

    def __init__(self) -> None:
        self._log_ratio = math.log(self.RATIO)
        self.counts = np.zeros(int(np.ceil(np.log(self.HIGH / self.LOW) / self._log_ratio)), dtype=np.int64)
        self.total = 0
        self.rejected = 0

    def add(self, seconds: float) -> None:
        if math.isnan(seconds):
            self.rejected += 1
            return
        clamped = min(max(seconds, self.LOW), self.HIGH)
        k = int(math.log(clamped / self.LOW) / self._log_ratio)  # once per tick: no numpy
        self.counts[min(k, len(self.counts) - 1)] += 1
        self.total += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0-100) in seconds; NaN when empty."""
        if self.total == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(self.counts), max(q / 100.0 * self.total, 1)))
        return float(self.LOW * self.RATIO ** (min(k, len(self.counts) - 1) + 0.5))
