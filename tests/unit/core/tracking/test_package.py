"""The tracking package's exports (swarm.core.tracking)."""

import subprocess
import sys
from importlib import import_module

import swarm.core.tracking as tracking


def test_every_export_is_its_modules_object():
    for name in tracking.__all__:
        module = import_module(f"swarm.core.tracking.{tracking._EXPORTS[name]}")
        assert getattr(tracking, name) is getattr(module, name), name


def test_importing_the_package_loads_none_of_its_modules():
    code = "import sys, swarm.core.tracking; print(sorted(m for m in sys.modules if m.startswith('swarm.core.tracking.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"
