"""Scoring fixes against truth, and the medium's tick-latency percentiles (swarm.core.evaluate)."""

import numpy as np
import pytest

from swarm.core.estimators import Fix
from swarm.core.evaluate import FixRecord, FixScorer, LatencyHistogram, ScoredFixes
from swarm.core.messages import PublishedFix

IDS = ("A", "r1")
POSES = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 0.0, 0.5]])


def pose(tick: int, index: int, x: float = 1.5) -> PublishedFix:
    return PublishedFix("r1", tick, index, Fix("ml", np.array([x, 2.0, 0.0]), 0.5))


@pytest.mark.parametrize("truth_first", [True, False])
def test_a_fix_is_scored_once_its_truth_is_in_whichever_comes_first(truth_first):
    scorer = FixScorer(dt_s=0.01)
    if truth_first:
        assert scorer.add_truth(40, IDS, POSES) == []
        records = scorer.add_pose(pose(40, 0))
    else:
        assert scorer.add_pose(pose(40, 0)) == []
        records = scorer.add_truth(40, IDS, POSES)
    assert [(r.robot, r.tick, r.error_m, r.sim_time_s) for r in records] == [("r1", 40, 0.5, 0.4)]
    assert scorer.scored("r1") == 1 and scorer.scored("A") == 0


def test_a_fix_sent_again_is_scored_once():
    scorer = FixScorer(dt_s=0.01)
    scorer.add_truth(40, IDS, POSES)
    assert len(scorer.add_pose(pose(40, 0))) == 1
    assert scorer.add_pose(pose(40, 0)) == []  # resent after a reconnection
    assert scorer.scored("r1") == 1 and len(scorer.records) == 1


def test_truth_is_kept_for_a_bounded_number_of_ticks():
    scorer = FixScorer(dt_s=0.01, history=100)
    for tick in range(0, 1000, 10):
        scorer.add_truth(tick, IDS, POSES)
    assert scorer.add_pose(pose(500, 0)) == []  # its truth is long gone: it waits...
    assert len(scorer.add_pose(pose(950, 1))) == 1
    scorer.add_truth(1000, IDS, POSES)
    assert scorer.unscorable == 1 and scorer.scored("r1") == 1  # ...until it is counted unscorable


def test_a_fix_of_a_tick_far_beyond_the_truth_is_unscorable_at_once():
    scorer = FixScorer(dt_s=0.01, history=100)
    scorer.add_truth(40, IDS, POSES)
    assert scorer.add_pose(pose(140, 0)) == []  # within the history of the last truth: it waits
    assert scorer.unscorable == 0
    assert scorer.add_pose(pose(10**9, 1)) == [] and scorer.unscorable == 1  # never kept
    assert len(scorer.add_truth(140, IDS, POSES)) == 1 and scorer.unscorable == 1


def test_what_a_scorer_remembers_of_fixes_is_bounded_too():
    scorer = FixScorer(dt_s=0.01, history=100, keep_records=False)
    for k in range(1000):
        scorer.add_truth(10 * k, IDS, POSES)
        scorer.add_pose(pose(10 * k, k))
    assert scorer.scored("r1") == 1000
    assert len(scorer._known) <= 11 and len(scorer._truth) <= 10  # the last 100 ticks' worth


def test_a_scorer_that_keeps_no_records_still_counts():
    scorer = FixScorer(dt_s=0.01, keep_records=False)
    scorer.add_truth(40, IDS, POSES)
    assert len(scorer.add_pose(pose(40, 0))) == 1  # returned to be logged, then forgotten
    assert scorer.records == [] and scorer.scored("r1") == 1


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
