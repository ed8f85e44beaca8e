"""Import a script of tools/ as a module, for the tests of the tools."""

import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def load_tool(name: str):
    """The module ``tools/<name>.py``, imported by name so that worker processes can unpickle
    its functions."""
    if str(ROOT / "tools") not in sys.path:
        sys.path.insert(0, str(ROOT / "tools"))
    return importlib.import_module(name)
