"""Scoring fixes against truth, and the medium's tick-latency percentiles (swarm.core.evaluate)."""

import numpy as np
import pytest

from swarm.core.estimators import Fix
from swarm.core.evaluate import FixRecord, LatencyHistogram, ScoredFixes
from swarm.core.messages import PublishedFix

IDS = ("A", "r1")
POSES = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 0.0, 0.5]])


def pose(tick: int, index: int, x: float = 1.5) -> PublishedFix:
    return PublishedFix("r1", tick, index, Fix("ml", np.array([x, 2.0, 0.0]), 0.5))


def test_latency_percentiles_are_within_the_bin_width_of_the_exact_ones():
    rng = np.random.default_rng(3)
    samples = rng.lognormal(mean=np.log(2e-3), sigma=1.0, size=20_000)  # seconds, heavy right tail
    histogram = LatencyHistogram()
    for value in samples:
        histogram.add(float(value))
    assert histogram.total == len(samples)
    for q in (50, 99):
        exact = np.percentile(samples, q)
        assert abs(histogram.percentile(q) / exact - 1) < 0.006
    assert histogram.counts.nbytes < 64 * 1024  # constant memory, whatever the run's length


def test_latencies_outside_the_range_are_clamped_and_an_empty_histogram_says_nan():
    histogram = LatencyHistogram()
    assert np.isnan(histogram.percentile(50))
    histogram.add(0.0)
    histogram.add(1e9)
    assert histogram.percentile(1) == pytest.approx(LatencyHistogram.LOW, rel=0.01)
    assert histogram.percentile(100) == pytest.approx(LatencyHistogram.HIGH, rel=0.01)
    histogram.add(float("inf"))
    histogram.add(-1.0)
    histogram.add(float("nan"))  # no latency at all: rejected, counted
    assert histogram.total == 4 and histogram.rejected == 1
    assert histogram.percentile(100) == pytest.approx(LatencyHistogram.HIGH, rel=0.01)


def _record(robot: str, index: int, tick: int = 10) -> FixRecord:
    return FixRecord(robot, tick, index, tick * 0.01, "paper", (0.0, 0.0, 0.0), 0.0, (0.1, 0.0, 0.0), 0.0, 0.1, 0.0, None)


def test_scored_fixes_count_each_fix_once_and_tell_when_the_announced_counts_are_in():
    fixes = ScoredFixes()
    assert fixes.complete({})
    assert fixes.add(_record("r1", 0)) and fixes.add(_record("r2", 0))
    assert not fixes.add(_record("r1", 0))  # the same fix again, after a reconnection
    assert fixes.scored("r1") == 1 and [r.robot for r in fixes.records] == ["r1", "r2"]
    assert not fixes.complete({"r1": 2, "r2": 1})
    assert fixes.add(_record("r1", 1, tick=20))
    assert fixes.complete({"r1": 2, "r2": 1})


def test_scored_fixes_can_keep_only_the_counts():
    fixes = ScoredFixes(keep_records=False)
    fixes.add(_record("r1", 0))
    assert fixes.records == [] and fixes.complete({"r1": 1})
