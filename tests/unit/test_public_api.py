"""The curated public API: every name ``swarm`` exports resolves, lazily, to the core's object."""

import subprocess
import sys

import swarm


def test_every_exported_name_resolves():
    for name in swarm.__all__:
        assert getattr(swarm, name) is not None, name


def test_the_batch_simulator_runs_from_the_top_level_package():
    result = swarm.run_batch(swarm.load_scenario("demo", ["agent.fixes=1"]))
    assert result.completed and len(result.fixes) == 2


def test_importing_swarm_loads_none_of_the_core():
    code = "import sys, swarm; print(sorted(m for m in sys.modules if m.startswith('swarm.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"
