"""Loading YAML configuration into dataclasses with errors that name the file, key and value.

Drake's ``yaml_load_typed`` builds the dataclasses; before it runs, :func:`check_against_schema`
walks the raw YAML against the dataclass fields so that an unknown key or a value of the wrong
type is reported as ``FILE: key.path: problem (got VALUE)`` with the known keys listed.

Every YAML file the project reads goes through :func:`read_yaml_text` and :func:`parse_yaml`,
which hold the rules no file may break (``docs/station.md``, "Trusting input files"):

- a file is UTF-8 text of at most :data:`MAX_YAML_BYTES` (a caller may allow more: layouts);
  a binary file (an HDF5 file, say) or Latin-1 text is one error naming the file;
- no key appears twice in one mapping, at any depth (YAML would keep the last silently); the
  error names the key path and both lines;
- a list or mapping holds at most :data:`MAX_ITEMS` entries, nesting is at most
  :data:`MAX_DEPTH` deep;
- numbers are numbers: ``1e5`` reads as a float (YAML 1.2, where PyYAML's YAML 1.1 reads a
  string), and a quoted ``"1.5"`` where a number is expected is refused;
- a value quoted in an error is cut to :data:`QUOTE_CHARS` characters (:func:`brief`).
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


MAX_YAML_BYTES = 1 << 20
"""Largest scenario, catalog, limits or families file read (the shipped ones are under 10 kB)."""
MAX_LAYOUT_BYTES = 8 << 20
"""Largest skin layout file read (the shipped 384-taxel layout is 69 kB)."""
MAX_ITEMS = 20_000
"""Most entries in one YAML list or mapping (a layout's taxels: 384)."""
MAX_DEPTH = 32
"""Deepest nesting of YAML lists and mappings."""
QUOTE_CHARS = 80
"""Most characters of a value quoted in an error (:func:`brief`)."""
_MAX_MESSAGE = 1000


def brief(value, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters, saying how long it was."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


class ConfigError(ValueError):
    """A configuration file (scenario, catalog, layout, limits) holds an invalid entry."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key = str(source), key
        if len(message) > _MAX_MESSAGE:  # a safety net; values are quoted with brief()
            message = f"{message[:_MAX_MESSAGE]}... ({len(message)} characters)"
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml: ~10x faster on a skin layout


class _Loader(_SAFE_LOADER):
    """The safe loader with YAML 1.2 floats (``1e5``, ``1.5e4`` are numbers)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))

_MERGE_TAG = "tag:yaml.org,2002:merge"


def _check_nodes(root, source: str) -> None:
    """Refuse duplicate keys (naming the key path and both lines), over-long lists and mappings
    and over-deep nesting in the composed YAML tree ``root``."""
    stack = [(root, "", 0)]
    seen = set()
    while stack:
        node, path, depth = stack.pop()
        if id(node) in seen or isinstance(node, yaml.ScalarNode):
            continue
        seen.add(id(node))
        here = path or "(top level)"
        if depth > MAX_DEPTH:
            raise ConfigError(source, here, f"nested more than {MAX_DEPTH} levels deep")
        if len(node.value) > MAX_ITEMS:
            kind = "list" if isinstance(node, yaml.SequenceNode) else "mapping"
            raise ConfigError(source, here, f"a {kind} of {len(node.value)} entries; at most {MAX_ITEMS} are read")
        if isinstance(node, yaml.SequenceNode):
            stack.extend((item, f"{path}[{i}]", depth + 1) for i, item in enumerate(node.value))
            continue
        first = {}
        for key_node, value_node in node.value:
            if key_node.tag == _MERGE_TAG:
                stack.append((value_node, path, depth + 1))
                continue
            name = key_node.value if isinstance(key_node, yaml.ScalarNode) else brief(key_node.value)
            key = f"{path}.{name}" if path else str(name)
            line = key_node.start_mark.line + 1
            ident = (key_node.tag, name) if isinstance(key_node, yaml.ScalarNode) else id(key_node)
            if ident in first:
                raise ConfigError(source, key, f"duplicate key (first at line {first[ident]}, again at line "
                                               f"{line}); YAML would keep only the last, so the file is refused")
            first[ident] = line
            stack.append((value_node, key, depth + 1))


def parse_yaml(text: str, source: str = "<yaml>", max_bytes: int = MAX_YAML_BYTES) -> Any:
    """YAML text to plain data with the safe loader (libyaml's when installed) and the rules of
    this module's docstring (duplicate keys, sizes, YAML 1.2 floats); errors name ``source``."""
    if len(text) > max_bytes:
        raise ConfigError(source, "", f"{len(text)} characters; at most {max_bytes} are read")
    loader = _Loader(text)
    try:
        try:
            node = loader.get_single_node()
        except yaml.YAMLError as error:
            raise ConfigError(source, "", f"not valid YAML: {_one_line(error)}") from None
        if node is None:
            return None
        _check_nodes(node, source)
        try:
            return loader.construct_document(node)
        except yaml.YAMLError as error:
            raise ConfigError(source, "", f"not valid YAML: {_one_line(error)}") from None
        except RecursionError:
            raise ConfigError(source, "", "nested too deeply (or aliases that refer to themselves)") from None
    finally:
        loader.dispose()


def _one_line(error) -> str:
    text = " ".join(str(error).split())
    return text if len(text) <= 300 else text[:300] + "..."


def read_yaml_text(path: Path | str, max_bytes: int = MAX_YAML_BYTES) -> str:
    """The text of YAML file ``path``: refused (:class:`ConfigError` naming it) when missing,
    unreadable, larger than ``max_bytes``, binary (an HDF5 file, say) or not UTF-8."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "", "no such file")
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise ConfigError(str(path), "", f"{size} bytes; a YAML file of at most {max_bytes} bytes is read")
        data = path.read_bytes()
    except OSError as error:
        raise ConfigError(str(path), "", f"cannot read: {error.strerror or error}") from None
    if data.startswith(b"\x89HDF") or b"\x00" in data[:65536]:
        kind = "an HDF5 file" if data.startswith(b"\x89HDF") else "binary data"
        raise ConfigError(str(path), "", f"not a YAML text file ({kind})")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[:error.start].count(b"\n") + 1
        raise ConfigError(str(path), "", f"not UTF-8 text (byte 0x{data[error.start]:02x} at line {line}); "
                                         f"YAML files are read as UTF-8") from None


def read_yaml(path: Path | str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The YAML file ``path`` as plain data (:func:`read_yaml_text`, :func:`parse_yaml`)."""
    return parse_yaml(read_yaml_text(path, max_bytes), str(path), max_bytes)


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
            raise ConfigError(source, here, f"expected a mapping for {schema.__name__}, got {brief(data)}")
        hints = typing.get_type_hints(schema)
        known = [f.name for f in dataclasses.fields(schema)]
        for key, value in data.items():
            if key not in known:
                raise ConfigError(source, f"{path}.{key}" if path else str(key),
                                  f"unknown key (got {brief(value)}); known keys: {', '.join(known)}")
            check_against_schema(value, hints[key], source, f"{path}.{key}" if path else str(key))
        return
    if origin in (list, typing.List, tuple):
        if not isinstance(data, list):
            raise ConfigError(source, here, f"expected a list, got {brief(data)}")
        item = args[0] if args else Any
        for i, value in enumerate(data):
            check_against_schema(value, item, source, f"{path}[{i}]")
        return
    if origin in (dict, typing.Dict):
        if not isinstance(data, dict):
            raise ConfigError(source, here, f"expected a mapping, got {brief(data)}")
        for key, value in data.items():
            check_against_schema(value, args[1] if args else Any, source, f"{path}.{key}")
        return
    if schema is Any:
        return
    if schema is float:
        if isinstance(data, str) and as_number(data) is not None:
            raise ConfigError(source, here, f"expected a number, got the string {brief(data)} "
                                            f"(write numbers without quotes)")
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            raise ConfigError(source, here, f"expected a number, got {brief(data)}")
        return
    if schema is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise ConfigError(source, here, f"expected an integer, got {brief(data)}")
        return
    if schema is bool:
        if not isinstance(data, bool):
            raise ConfigError(source, here, f"expected true or false, got {brief(data)}")
        return
    if schema is str:
        if not isinstance(data, str):
            raise ConfigError(source, here, f"expected a string, got {brief(data)}")
        return
    raise ConfigError(source, here, f"unsupported schema type {_type_name(schema)}")


def parse_typed(text: str, schema: Type[T], source: str, defaults: Optional[T] = None,
                max_bytes: int = MAX_YAML_BYTES) -> T:
    """YAML ``text`` into dataclass ``schema`` with Drake's ``yaml_load_typed``, after
    :func:`parse_yaml`'s rules and the schema pre-check (:func:`check_against_schema`); errors
    name ``source``, the key and the value."""
    data = parse_yaml(text, source, max_bytes)
    if data is None:
        data, text = {}, "{}"
    check_against_schema(data, schema, source)
    kwargs = {"defaults": defaults} if defaults is not None else {}
    try:
        return yaml_load_typed(schema=schema, data=text, **kwargs)
    except (RuntimeError, ValueError, TypeError) as error:  # anything the pre-check did not catch
        raise ConfigError(source, "", str(error)) from error


def load_typed(path: Path | str, schema: Type[T], defaults: Optional[T] = None,
               max_bytes: int = MAX_YAML_BYTES) -> T:
    """Load the YAML file ``path`` into dataclass ``schema`` (:func:`read_yaml_text`,
    :func:`parse_typed`)."""
    return parse_typed(read_yaml_text(path, max_bytes), schema, str(path), defaults, max_bytes)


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
        raise ConfigError(source, key, f"expected a finite number in {bracket}{low:g}, {high:g}]{unit}, got {brief(value)}")
    return number


NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}"
"""A name that may become a file name or an HDF5 group: letters, digits, ``_ . -``, at most 64
characters, starting with a letter or digit (so no ``/``, no ``..``, never empty)."""


def check_name(name, source: str, key: str) -> str:
    """``name`` if it matches :data:`NAME_PATTERN`, else :class:`ConfigError` naming it."""
    if not isinstance(name, str) or not re.fullmatch(NAME_PATTERN, name) or ".." in name:
        raise ConfigError(source, key, f"expected a name of letters, digits, '_', '.', '-' (at most 64, "
                                       f"starting with a letter or digit, no '..'), got {brief(name)}")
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
