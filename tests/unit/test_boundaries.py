"""One place for each boundary, and a robot process that imports only what it runs.

Every robot is its own process, so each module the robot's import closure drags in is paid for
once per robot: ``hashlib`` alone maps OpenSSL (~3.6 MiB resident), ``importlib.resources``
pulls in ``tempfile``, ``shutil``, ``bz2`` and ``lzma``.
"""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted(p for d in ("swarm", "services", "tools") for p in (ROOT / d).rglob("*.py"))

#: third-party module -> the only project module allowed to import it
OWNERS = {"zenoh": "swarm/wire/bus.py", "msgpack": "swarm/wire/codec.py", "rerun": "services/recorder.py"}


def imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("module", sorted(OWNERS))
def test_each_boundary_library_is_imported_by_one_module(module):
    importers = [str(p.relative_to(ROOT)) for p in SOURCES if module in imported_roots(p)]
    assert importers == [OWNERS[module]]


def robot_import_closure() -> set[str]:
    """``sys.modules`` of the spawner before its first fork (``swarm spawner``): what every robot
    forked from it carries."""
    code = ("import json, sys; import swarm.cli; from services.spawner import preload; preload();"
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    return set(json.loads(out.stdout))


def test_a_robot_process_imports_no_recorder_no_openssl_and_no_unused_localizer():
    modules = robot_import_closure()
    assert {"services.robot", "swarm.core.programs", "services.spawner", "swarm.core.estimators.paper"} <= modules
    forbidden = {
        "rerun", "services.recorder",  # only the recorder logs
        "_hashlib", "ssl",  # OpenSSL
        "tempfile", "shutil", "subprocess",  # importlib.resources, security's key generation
        "swarm.runtime.security", "services.launcher", "swarm.core.sim", "swarm.core.crlb",
        "swarm.core.estimators.ml", "swarm.core.estimators.surveyed",  # loaded on first use (paper: the default)
    }
    assert modules & forbidden == set()


def test_the_localizer_a_scenario_names_is_loaded_on_first_use():
    code = (
        "import sys; from swarm.core.estimators import get_estimator; get_estimator('paper');"
        "print(sorted(m for m in sys.modules if m.startswith('swarm.core.estimators.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "['swarm.core.estimators.base', 'swarm.core.estimators.paper']"
