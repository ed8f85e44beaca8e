"""One place for each boundary, and a robot process that imports only what it runs.

Every robot is its own process, so each module the robot's import closure drags in is paid for
once per robot: ``hashlib`` alone maps OpenSSL (~3.6 MiB resident), ``importlib.resources``
pulls in ``tempfile``, ``shutil``, ``bz2`` and ``lzma``.
"""

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted(p for d in ("swarm", "services", "tools") for p in (ROOT / d).rglob("*.py"))

#: third-party module -> the only project module allowed to import it
OWNERS = {"zenoh": "swarm/wire/bus.py", "msgpack": "swarm/wire/codec.py", "rerun": "services/recorder/rrd.py"}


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
    """``sys.modules`` of the spawner before its first fork (``python -m services.spawner``):
    what every robot forked from it carries."""
    code = ("import json, sys; from services.spawner import preload; preload();"
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    return set(json.loads(out.stdout))


def test_a_robot_process_imports_no_recorder_no_openssl_and_no_unused_localizer():
    modules = robot_import_closure()
    assert {"services.robot", "swarm.core.programs", "services.spawner", "swarm.processes",
            "swarm.core.estimators.paper"} <= modules
    forbidden = {
        "swarm.cli",  # a robot runs through the process table, never the whole command line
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


# --- the architecture: a pure core, no cycles, small units -------------------------------------

PACKAGE_SOURCES = sorted(p for d in ("swarm", "services") for p in (ROOT / d).rglob("*.py"))
CORE = ROOT / "swarm" / "core"
#: What the pure core may import besides itself: numpy and the standard library's pure parts.
CORE_FORBIDDEN = {"zenoh", "msgpack", "rerun", "subprocess", "socket", "threading", "multiprocessing",
                  "asyncio", "signal", "services"}


def module_of(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_imports(path: Path) -> set[str]:
    """The project modules ``path`` imports, at any depth of its code (lazy imports count)."""
    tree = ast.parse(path.read_text(), str(path))
    package = module_of(path) if path.name == "__init__.py" else module_of(path).rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.add(module)
            found |= {f"{module}.{alias.name}" for alias in node.names}
    known = {module_of(p) for p in PACKAGE_SOURCES}
    return {m for m in found if m in known} - {module_of(path)}


def test_the_core_imports_no_transport_no_recorder_no_processes():
    for path in sorted(CORE.rglob("*.py")):
        roots = imported_roots(path)
        assert roots & CORE_FORBIDDEN == set(), path.relative_to(ROOT)
        outside = {m for m in project_imports(path) if not m.startswith("swarm.core")}
        assert outside == set(), path.relative_to(ROOT)


def test_no_import_cycles_among_the_project_modules():
    graph = {module_of(p): project_imports(p) for p in PACKAGE_SOURCES}
    # A package's __init__ is imported with each of its modules: that edge is not a cycle.
    for module in graph:
        graph[module] = {m for m in graph[module] if not module.startswith(m + ".")}
    visiting, done, cycles = set(), set(), []

    def visit(module: str, trail: list[str]) -> None:
        visiting.add(module)
        for target in sorted(graph.get(module, ())):
            if target in visiting:
                cycles.append(trail[trail.index(target):] + [target])
            elif target not in done:
                visit(target, trail + [target])
        visiting.discard(module)
        done.add(module)

    for module in sorted(graph):
        if module not in done:
            visit(module, [module])
    assert cycles == []


MAX_CLASS_LINES, MAX_FUNCTION_LINES = 300, 80


def test_no_class_over_300_lines_and_no_function_over_80():
    too_long = []
    for path in PACKAGE_SOURCES:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            limit = {ast.ClassDef: MAX_CLASS_LINES, ast.FunctionDef: MAX_FUNCTION_LINES}.get(type(node))
            if limit and node.end_lineno - node.lineno + 1 > limit:
                too_long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert too_long == []


def test_exit_codes_are_defined_once():
    from swarm.runtime.exits import ExitCode

    assert len({int(code) for code in ExitCode}) == len(ExitCode)
    elsewhere = []
    for path in PACKAGE_SOURCES:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = node.targets if isinstance(node, ast.Assign) else []
            names = [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
            elsewhere += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.startswith("EXIT_") and not n.endswith("_S")]
    assert elsewhere == []


#: A file named in text: a path going up (``../x``) or any name ending in ``.md``.
FILE_REFERENCE = re.compile(r"(?<![\w/.:-])((?:\.\./)+[\w./-]+|[\w./-]*\w\.md)\b")


def test_no_file_refers_to_a_file_outside_the_project():
    """Every markdown file a source, test or document names exists in the repository (by its
    path, or by its name for a bare one), and nothing points above the repository."""
    files = [p for d in ("swarm", "services", "tools", "tests", "docs", "configs") for p in (ROOT / d).rglob("*")
             if p.is_file() and p.suffix in {".py", ".md", ".toml"}] + [ROOT / "README.md", ROOT / "pyproject.toml"]
    names = {p.name for p in ROOT.rglob("*.md")}
    missing = []
    for path in files:
        for reference in FILE_REFERENCE.findall(path.read_text()):
            inside = (path.parent / reference).resolve()
            if reference.startswith("../") and not inside.is_relative_to(ROOT):
                missing.append(f"{path.relative_to(ROOT)}: {reference}")
            elif reference.endswith(".md") and Path(reference).name not in names:
                missing.append(f"{path.relative_to(ROOT)}: {reference}")
    assert missing == []
