"""Loading YAML configuration into dataclasses with errors that name the file, key and value.

Drake's ``yaml_load_typed`` builds the dataclasses; before it runs, :func:`check_against_schema`
walks the raw YAML against the dataclass fields so that an unknown key or a value of the wrong
type is reported as ``FILE: key.path: problem (got VALUE)`` with the known keys listed.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from pathlib import Path
from typing import Any, Optional, Type, TypeVar

import yaml
from pydrake.common.yaml import yaml_load_typed

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file (scenario, catalog, layout, limits) holds an invalid entry."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key = str(source), key
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml: ~10x faster on a skin layout


def parse_yaml(text: str) -> Any:
    """YAML text to plain data with the safe loader (libyaml's when installed)."""
    return yaml.load(text, Loader=_SAFE_LOADER)


def read_yaml(path: Path | str) -> Any:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "", "no such file")
    try:
        return parse_yaml(path.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(str(path), "", f"not valid YAML: {error}") from error


def as_number(value):
    """``value`` as a float if it is a number or a numeric string (PyYAML reads ``1e5`` as a
    string), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return None
    return None


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def check_against_schema(data: Any, schema: type, source: str, path: str = "") -> None:
    """Raise :class:`ConfigError` where ``data`` does not fit ``schema`` (a dataclass or type)."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    here = path or "(top level)"
    if origin is typing.Union:
        if data is None and type(None) in args:
            return
        inner = [a for a in args if a is not type(None)]
        errors = []
        for candidate in inner:
            try:
                check_against_schema(data, candidate, source, path)
                return
            except ConfigError as error:
                errors.append(error)
        raise errors[0]
    if dataclasses.is_dataclass(schema):
        if not isinstance(data, dict):
            raise ConfigError(source, here, f"expected a mapping for {schema.__name__}, got {data!r}")
        hints = typing.get_type_hints(schema)
        known = [f.name for f in dataclasses.fields(schema)]
        for key, value in data.items():
            if key not in known:
                raise ConfigError(source, f"{path}.{key}" if path else str(key),
                                  f"unknown key (got {value!r}); known keys: {', '.join(known)}")
            check_against_schema(value, hints[key], source, f"{path}.{key}" if path else str(key))
        return
    if origin in (list, typing.List, tuple):
        if not isinstance(data, list):
            raise ConfigError(source, here, f"expected a list, got {data!r}")
        item = args[0] if args else Any
        for i, value in enumerate(data):
            check_against_schema(value, item, source, f"{path}[{i}]")
        return
    if origin in (dict, typing.Dict):
        if not isinstance(data, dict):
            raise ConfigError(source, here, f"expected a mapping, got {data!r}")
        for key, value in data.items():
            check_against_schema(value, args[1] if args else Any, source, f"{path}.{key}")
        return
    if schema is Any:
        return
    if schema is float:
        if as_number(data) is None:
            raise ConfigError(source, here, f"expected a number, got {data!r}")
        return
    if schema is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise ConfigError(source, here, f"expected an integer, got {data!r}")
        return
    if schema is bool:
        if not isinstance(data, bool):
            raise ConfigError(source, here, f"expected true or false, got {data!r}")
        return
    if schema is str:
        if not isinstance(data, str):
            raise ConfigError(source, here, f"expected a string, got {data!r}")
        return
    raise ConfigError(source, here, f"unsupported schema type {_type_name(schema)}")


def parse_typed(text: str, schema: Type[T], source: str, defaults: Optional[T] = None) -> T:
    """YAML ``text`` into dataclass ``schema`` with Drake's ``yaml_load_typed``, after the
    schema pre-check (:func:`check_against_schema`); errors name ``source``, the key and the value."""
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as error:
        raise ConfigError(source, "", f"not valid YAML: {error}") from error
    if data is None:
        data, text = {}, "{}"
    check_against_schema(data, schema, source)
    kwargs = {"defaults": defaults} if defaults is not None else {}
    try:
        return yaml_load_typed(schema=schema, data=text, **kwargs)
    except (RuntimeError, ValueError, TypeError) as error:  # anything the pre-check did not catch
        raise ConfigError(source, "", str(error)) from error


def load_typed(path: Path | str, schema: Type[T], defaults: Optional[T] = None) -> T:
    """Load the YAML file ``path`` into dataclass ``schema`` (:func:`parse_typed`)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "", "no such file")
    return parse_typed(path.read_text(), schema, str(path), defaults)


def require(condition: bool, source: str, key: str, message: str) -> None:
    if not condition:
        raise ConfigError(source, key, message)


def check_range(value, low: float, high: float, source: str, key: str, unit: str = "",
                low_open: bool = False) -> float:
    """``value`` as a float if it is finite and in [low, high] (``(low, high]`` with
    ``low_open``), else :class:`ConfigError` naming ``source``, ``key``, the range and the value."""
    number = as_number(value)
    below = number is not None and (number <= low if low_open else number < low)
    if number is None or number != number or number in (float("inf"), float("-inf")) or below or number > high:
        bracket = "(" if low_open else "["
        unit = f" {unit}" if unit else ""
        raise ConfigError(source, key, f"expected a finite number in {bracket}{low:g}, {high:g}]{unit}, got {value!r}")
    return number


NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}"
"""A name that may become a file name or an HDF5 group: letters, digits, ``_ . -``, at most 64
characters, starting with a letter or digit (so no ``/``, no ``..``, never empty)."""


def check_name(name, source: str, key: str) -> str:
    """``name`` if it matches :data:`NAME_PATTERN`, else :class:`ConfigError` naming it."""
    if not isinstance(name, str) or not re.fullmatch(NAME_PATTERN, name) or ".." in name:
        raise ConfigError(source, key, f"expected a name of letters, digits, '_', '.', '-' (at most 64, "
                                       f"starting with a letter or digit, no '..'), got {name!r}")
    return name


def bounded(default, low: float, high: float, unit: str = "", low_open: bool = False):
    """A dataclass field with ``default`` (a list is copied per instance) whose value, or each of
    its items, :func:`check_ranges` keeps finite and in [low, high] (``(low, high]`` with ``low_open``)."""
    metadata = {"range": (low, high, unit, low_open)}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def check_ranges(config, source: str, prefix: str = "") -> None:
    """Check every :func:`bounded` field of dataclass ``config`` and of the dataclasses it holds
    (recursively); :class:`ConfigError` names ``source``, the key path and the value."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        key = f"{prefix}.{f.name}" if prefix else f.name
        if "range" in f.metadata:
            low, high, unit, low_open = f.metadata["range"]
            values = value if isinstance(value, list) else [value]
            for i, v in enumerate(values):
                check_range(v, low, high, source, f"{key}[{i}]" if isinstance(value, list) else key, unit, low_open)
        elif dataclasses.is_dataclass(value):
            check_ranges(value, source, key)
