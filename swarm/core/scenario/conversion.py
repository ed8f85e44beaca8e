"""Plain data (TOML or msgpack) converted into the schema's dataclasses, naming the key path of
every problem."""

from __future__ import annotations

import math
import types
import typing
from dataclasses import MISSING, fields, is_dataclass
from typing import Any, Literal

from swarm.core.scenario.schema import ScenarioError


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(tp))
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "an array"
    if origin is dict or is_dataclass(tp):
        return "a table"
    return {int: "an integer", float: "a number", str: "a string", bool: "a boolean", type(None): "unset"}.get(
        tp, str(tp)
    )


def convert(tp: Any, value: Any, path: str, source: str) -> Any:
    """Convert plain data (TOML or msgpack) to type ``tp``, raising ScenarioError at ``path``."""

    def fail(problem: str) -> typing.NoReturn:
        raise ScenarioError(source, path, problem)

    origin = typing.get_origin(tp)
    if tp is Any:  # a program's params: plain data, handed to its constructor as they are
        return value
    if is_dataclass(tp):
        if not isinstance(value, dict):
            fail(f"expected a table, got {type(value).__name__}")
        hints = typing.get_type_hints(tp)
        known = {f.name for f in fields(tp) if f.init and f.name != "source"}
        unknown = sorted(set(value) - known, key=str)  # keys need not be strings (msgpack)
        if unknown:
            fail(f"unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
        kwargs = {}
        for f in fields(tp):
            if f.name not in known:
                continue
            sub = f"{path}.{f.name}" if path else f.name
            if f.name in value:
                kwargs[f.name] = convert(hints[f.name], value[f.name], sub, source)
            elif f.default is MISSING and f.default_factory is MISSING:
                raise ScenarioError(source, sub, "missing required key")
        return tp(**kwargs)
    if origin is Literal:
        if value not in typing.get_args(tp):
            fail(f"expected {_type_name(tp)}, got {value!r}")
        return value
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return convert(inner, value, path, source)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            fail(f"expected {_type_name(tp)}, got {type(value).__name__}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, f"{path}[{i}]", source) for i, v in enumerate(value))
        if len(value) != len(args):
            fail(f"expected {len(args)} values, got {len(value)}")
        return tuple(convert(a, v, f"{path}[{i}]", source) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            fail(f"expected a table, got {type(value).__name__}")
        _, vt = typing.get_args(tp)
        return {str(k): convert(vt, v, f"{path}.{k}", source) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            fail(f"expected a boolean, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(f"expected a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:
            fail(f"number out of range: {value!r}")
        if math.isnan(number):
            fail("expected a number, got nan")
        return number
    if tp is str:
        if not isinstance(value, str):
            fail(f"expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported type {tp!r}")
