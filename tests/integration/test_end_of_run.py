"""The end of a run under load: no fix is lost to timing.

The last fixes reach the summary and the recording through the end-of-run handshake
(swarm.wire.protocol), not through bounded waits: the medium's final status announces how many
scored fixes it published, each consumer acknowledges once it holds them, and the medium leaves
only then. So a run beside processes that take every core still loses nothing: every run's
summary and recording hold every fix the batch run makes, bit for bit.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.recorder import read_session
from services.report import load_fixes
from swarm.core.scenario import load_scenario
from swarm.core.sim import run_batch

RUNS = 50
OVERRIDES = ["agent.fixes=2"]


@pytest.fixture
def busy_cores():
    """A process per core that spins for as long as the test runs (stopped when it ends)."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for spinner in spinners:
        spinner.kill()
        spinner.wait(timeout=30)


def test_runs_beside_busy_cores_lose_no_fix(busy_cores, swarm_launch):
    batch = sorted((f.robot, f.index, f.error_m) for f in run_batch(load_scenario(overrides=OVERRIDES)).fixes)
    for attempt in range(RUNS):
        run = swarm_launch(overrides=OVERRIDES)
        assert run.wait_finished(timeout_s=300), f"run {attempt} did not finish"
        assert run.stop() == 0, f"run {attempt}: {run.summary['crashed']}"
        summary = sorted((f["robot"], f["index"], f["error_m"]) for f in run.summary["fixes"])
        assert summary == batch, f"run {attempt}: the summary lost or changed fixes"
        recorded = sorted((f.robot, f.index, f.error_m) for f in load_fixes(read_session(str(run.record))))
        assert recorded == batch, f"run {attempt}: the recording lost or changed fixes"
