"""Loading scenarios: files and shipped scenarios, ``key.path=value`` overrides, and the
conversion and checks every scenario passes."""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
import typing
from pathlib import Path
from typing import Any

from swarm.core.plugins import absolute_reference
from swarm.core.scenario.conversion import convert
from swarm.core.scenario.schema import DEFAULT_SCENARIO, Scenario, ScenarioError
from swarm.core.scenario.validation import check


def parse_value(text: str) -> Any:
    """Parse an override value as TOML (``0.2``, ``[1, 2]``, ``"x"``, ``true``), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: typing.Iterable[str], source: str = "<overrides>") -> dict:
    """Return a copy of ``data`` with ``key.path=value`` overrides applied."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(source, item, "an override is key.path=value")
        parts = key.strip().split(".")
        node: Any = data
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            where = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                index = next((i for i, r in enumerate(node) if isinstance(r, dict) and r.get("id") == part), None)
                if index is None and part.isdigit() and int(part) < len(node):
                    index = int(part)
                if index is None:
                    raise ScenarioError(source, where, f"no robot with id or index {part!r}")
                if last:
                    node[index] = parse_value(text)
                else:
                    node = node[index]
            elif isinstance(node, dict):
                if last:
                    node[part] = parse_value(text)
                else:
                    node = node.setdefault(part, {})
            else:
                raise ScenarioError(source, where, "is not a table")
    return data


def parse_scenario(data: dict, source: str = "<memory>", overrides: typing.Iterable[str] = ()) -> Scenario:
    """Validate plain data (as from TOML) into a :class:`Scenario`."""
    data = apply_overrides(data, overrides, source)
    scenario = convert(Scenario, data, "", source)
    scenario = _replace_source(_absolute_programs(scenario, _folder_of(source)), source)
    check(scenario)
    return scenario


def _folder_of(source: str) -> Path:
    """The folder a scenario's relative program paths start from: its file's, or for a shipped
    scenario (and one built in memory) the shipped scenarios' folder."""
    if source.startswith("<"):
        return Path(__file__).parent / "shipped"
    return Path(source).parent


def _absolute_programs(scenario: Scenario, folder: Path) -> Scenario:
    """``scenario`` with every ``path/file.py:Class`` program made absolute, so that every
    process finds the same file whatever its working directory."""
    agent = scenario.agent
    if agent.program is not None:
        agent = dataclasses.replace(agent, program=absolute_reference(agent.program, folder))
    robots = tuple(r if r.program is None else dataclasses.replace(r, program=absolute_reference(r.program, folder))
                   for r in scenario.robots)
    return dataclasses.replace(scenario, agent=agent, robots=robots)


def _replace_source(scenario: Scenario, source: str) -> Scenario:
    object.__setattr__(scenario, "source", source)
    return scenario


def scenario_text(name: str = DEFAULT_SCENARIO) -> str:
    """The text of a scenario shipped with the package (``demo``, ``paper-noise``, ...)."""
    from importlib import resources  # here, not at the top: it pulls in tempfile, shutil, bz2, lzma

    return resources.files("swarm.core.scenario.shipped").joinpath(f"{name}.toml").read_text()


def load_scenario(path: str | Path | None = None, overrides: typing.Iterable[str] = ()) -> Scenario:
    """Load and validate a scenario file; ``None`` loads the embedded default (the demo).

    A bare name of a shipped scenario (``"paper-swarm"``) also works when no such file exists.
    """
    if path is None:
        source, text = f"<embedded {DEFAULT_SCENARIO}.toml>", scenario_text()
    else:
        p = Path(path)
        if not p.exists() and re.fullmatch(r"[a-z0-9-]+", str(path)):
            try:
                source, text = f"<embedded {path}.toml>", scenario_text(str(path))
            except FileNotFoundError:
                raise ScenarioError(str(path), "", "no such file or shipped scenario") from None
        else:
            source = str(p)
            try:
                text = p.read_text()
            except OSError as exc:
                raise ScenarioError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"not valid TOML: {exc}") from None
    return parse_scenario(data, source, overrides)
