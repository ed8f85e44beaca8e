"""Finding the code a scenario names: robot programs and localizers.

A reference is ``"package.module:Name"`` (imported like any module) or
``"path/to/file.py:Name"`` (a file, relative to the scenario's folder until
:func:`absolute_reference` makes it absolute). A localizer may also be a bare name: one of the
entry points of the group :data:`LOCALIZER_GROUP` that installed packages declare, as this package
declares the built-in ``paper``, ``ml`` and ``surveyed`` (their names are reserved)::

    [project.entry-points."rssi_swarm.localizers"]
    my-localizer = "my_package.localize:estimate"

Every problem is a :class:`PluginError` whose message says what could not be found; the scenario
checks add the file and the key path (``agent.program: cannot import 'nosuch_module_xyz'``).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import inspect
import sys
import zlib
from pathlib import Path
from typing import Any

#: The entry point group installed packages add localizers to.
LOCALIZER_GROUP = "rssi_swarm.localizers"
#: The localizers this package ships, as its entry points declare them (pyproject.toml): the
#: same ``module:function`` form, known without reading the installed metadata.
BUILTIN_LOCALIZERS = {name: f"swarm.core.estimators.{name}:estimate" for name in ("paper", "ml", "surveyed")}


class PluginError(ValueError):
    """A reference names nothing that can be loaded, or something without the expected API."""


def is_file_reference(reference: str) -> bool:
    """Whether ``reference`` names a file (``path/file.py:Name``) rather than a module."""
    return reference.rpartition(":")[0].endswith(".py")


def absolute_reference(reference: str, folder: Path) -> str:
    """``reference`` with a relative file path made absolute against ``folder``."""
    if not is_file_reference(reference):
        return reference
    path, _, name = reference.rpartition(":")
    return f"{(folder / path).resolve()}:{name}"


def load_reference(reference: str) -> Any:
    """The object ``reference`` names (module docstring)."""
    where, sep, name = reference.rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise PluginError(f"{reference!r} is not 'package.module:Name' or 'path/file.py:Name'")
    module = _load_file(Path(where)) if is_file_reference(reference) else _import(where)
    try:
        return getattr(module, name)
    except AttributeError:
        raise PluginError(f"{where!r} has no {name!r}") from None


def _import(module_name: str):
    try:
        return importlib.import_module(module_name)
    except ImportError as exc:
        # Name what was missing: the module itself, or something it imports.
        missing = exc.name if exc.name and exc.name != module_name else None
        raise PluginError(f"cannot import {module_name!r}" + (f" (it needs {missing!r})" if missing else "")) from None
    except Exception as exc:  # the module's own code failed: say how, not just that
        raise PluginError(f"importing {module_name!r} raised {type(exc).__name__}: {exc}") from None


def _load_file(path: Path):
    """The module of a program file, loaded once per process under a name of its own path."""
    if not path.is_file():
        raise PluginError(f"no such file {str(path)!r}")
    name = f"swarm_user_{path.stem}_{zlib.crc32(str(path.resolve()).encode()):08x}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise PluginError(f"loading {str(path)!r} raised {type(exc).__name__}: {exc}") from None
    return module


def load_program(reference: str, params: dict[str, Any]) -> type:
    """The robot program class ``reference`` names, checked to take ``(spec, **params)`` and to
    have a ``step(inbox)`` method."""
    cls = load_reference(reference)
    if not inspect.isclass(cls):
        raise PluginError(f"{reference!r} is a {type(cls).__name__}, not a class")
    if not callable(getattr(cls, "step", None)):
        raise PluginError(f"{reference!r} has no step(inbox) method: it is not a robot program "
                          "(subclass swarm.Program and define step)")
    try:
        inspect.signature(cls).bind(None, **params)
    except TypeError as exc:
        raise PluginError(f"{cls.__name__}(spec, **params) does not take these params: {exc}") from None
    return cls


def load_localizer(name: str):
    """The localizer ``name`` names: ``module:function``, an entry point of
    :data:`LOCALIZER_GROUP`, or a built-in. A localizer is called as ``localizer(measurement,
    planar=...)`` and returns a :class:`~swarm.core.estimators.Fix`; one that needs the beacons'
    announced coordinates says so with an attribute ``needs_beacon_coordinates = True``."""
    reference = name if ":" in name else _entry_point(name)
    found = load_reference(reference)
    if not callable(found):
        raise PluginError(f"localizer {name!r} ({reference}) is not callable")
    return found


def _entry_point(name: str) -> str:
    # The built-ins' names are reserved, and their entry points are known without reading the
    # installed metadata: importlib.metadata pulls in zipfile, shutil, tempfile and email, 2 MiB
    # in every robot process that runs a built-in localizer.
    if name in BUILTIN_LOCALIZERS:
        return BUILTIN_LOCALIZERS[name]
    installed = installed_localizers()
    if name in installed:
        return installed[name]
    known = sorted({*BUILTIN_LOCALIZERS, *installed})
    raise PluginError(f"unknown localizer {name!r}; known: {', '.join(known)} (or 'package.module:function')")


@functools.cache
def installed_localizers() -> dict[str, str]:
    """The localizers installed packages declare (:data:`LOCALIZER_GROUP`), name -> reference;
    read once per process (a robot forked from the spawner inherits what it read)."""
    from importlib.metadata import entry_points  # here: reading the installed metadata takes a while

    return {entry.name: entry.value for entry in entry_points(group=LOCALIZER_GROUP)}


def needs_beacon_coordinates(localizer) -> bool:
    """Whether ``localizer`` needs the beacons' announced global coordinates."""
    return bool(getattr(localizer, "needs_beacon_coordinates", False))
