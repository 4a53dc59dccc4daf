"""Contact-force limits per object-property label, as data (``safety_qp/data/limits.yaml``).

Labels are the paper's 6-vector ``[light, heavy, hard, soft, non_slippery, slippery]`` with
0/1 entries; :func:`class_key` maps one to ``"heavy-soft-slippery"`` style keys (one name of each
pair), or to ``"default"`` when a pair has neither entry set (unknown property, e.g. the all-zero
vector). Setting both entries of a pair, a value other than 0/1, or a wrong length is an error.

A table holds one :class:`ClassLimits` row per class key (all 8 plus ``default``), the per-taxel
limit ``taxel_max`` and per-object overrides (``objects: {name: {field: value}}``) applied on top
of the row that the labels select. The YAML is read into the typed dataclasses :class:`LimitsFile`
and :class:`RowEntry` (:func:`plant.config.parse_typed`: the schema pre-check, then Drake's
``yaml_load_typed``), then every value is range-checked; an error names the file, the key and
the value: ``limits.yaml: classes.heavy-soft-slippery.total_max: expected a positive number,
got -3``. (No ``from __future__ import annotations`` here: ``yaml_load_typed`` reads the field
types, which must be types, not strings.)
"""

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Mapping, Optional, Sequence

import numpy as np
import yaml

from plant.config import ConfigError, brief, parse_typed, read_yaml

LIMITS_PATH = Path(__file__).resolve().parent / "data" / "limits.yaml"
LABEL_NAMES = ("light", "heavy", "hard", "soft", "non_slippery", "slippery")
LABEL_PAIRS = (("light", "heavy"), ("hard", "soft"), ("non_slippery", "slippery"))
CLASS_KEYS = tuple(f"{w}-{h}-{s}" for w in LABEL_PAIRS[0] for h in LABEL_PAIRS[1] for s in LABEL_PAIRS[2])
DEFAULT_KEY = "default"
ALL_KEYS = CLASS_KEYS + (DEFAULT_KEY,)
"""Class keys in a fixed order; ``ALL_KEYS.index(key)`` is the class index on the status port."""


@dataclass(frozen=True)
class ClassLimits:
    """One row of the table (newtons; stiffness in N/m)."""

    finger_max: float  # most normal force one finger presses with (sum of its taxels)
    total_max: float  # most normal force of the whole hand (all taxels, palm included)
    min_grip: float = 0.0  # soft minimum total normal force once grasped; 0 = none
    contact_stiffness: float = 1.5e4  # skin + object, along the normal (force model)
    # the filter's approach rules for this class (``safety_qp.filter``, steps 3c and 5b);
    # None: the scenario's value (``safety.free_finger_speed``, ``free_finger_ramp``, ``contact_memory``)
    free_finger_speed: Optional[float] = None  # rad/s, > 0
    free_finger_ramp: Optional[float] = None  # fraction of total_max, >= 0
    contact_memory: Optional[float] = None  # s, >= 0

    def fields(self) -> Dict[str, float]:
        """The row's fields as written in the YAML (the unset approach rules left out)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass(frozen=True)
class LimitsTable:
    classes: Mapping[str, ClassLimits]  # every key of ALL_KEYS
    taxel_max: float = 3.0  # N per taxel (uSkin manual)
    objects: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = "<limits>"

    def row(self, key: str, object_name: Optional[str] = None) -> ClassLimits:
        """The row for class ``key`` with ``object_name``'s overrides applied.

        An override may lower ``total_max`` under another class's ``min_grip`` (a light object
        given heavy labels): the merged row's ``min_grip`` is then capped at ``total_max``.
        """
        base = self.classes[key]
        override = self.objects.get(object_name, {}) if object_name else {}
        if not override:
            return base
        row = dataclasses.replace(base, **override)
        return dataclasses.replace(row, min_grip=min(row.min_grip, row.total_max))

    def for_labels(self, labels: Sequence[float], object_name: Optional[str] = None) -> ClassLimits:
        return self.row(class_key(labels), object_name)


def class_key(labels: Sequence[float], tolerance: float = 1e-6) -> str:
    """Class key of a 6-vector of 0/1 labels; ``"default"`` if a pair has neither set.

    Raises ``ValueError`` for a wrong length, a non-finite or non-0/1 value, or both entries of
    a pair set (e.g. light and heavy).
    """
    values = np.asarray(labels, dtype=float).reshape(-1)
    if values.shape != (6,):
        raise ValueError(f"labels: expected 6 values {LABEL_NAMES}, got {values.size}: {values.tolist()}")
    ones = np.abs(values - 1.0) <= tolerance
    zeros = np.abs(values) <= tolerance
    if not np.all(ones | zeros):
        raise ValueError(f"labels: expected 0/1 values in the order {LABEL_NAMES}, got {values.tolist()}")
    names = []
    for i, pair in enumerate(LABEL_PAIRS):
        a, b = ones[2 * i], ones[2 * i + 1]
        if a and b:
            raise ValueError(f"labels: both {pair[0]} and {pair[1]} are set in {values.tolist()}")
        if not (a or b):
            return DEFAULT_KEY
        names.append(pair[0] if a else pair[1])
    return "-".join(names)


# ----------------------------------------------------------------------------- loading

_REQUIRED = ("finger_max", "total_max")
_NON_NEGATIVE = ("min_grip", "free_finger_ramp", "contact_memory")


@dataclass
class RowEntry:
    """A row (or an object's overrides) as written; unset fields None (see :class:`ClassLimits`)."""

    finger_max: Optional[float] = None
    total_max: Optional[float] = None
    min_grip: Optional[float] = None
    contact_stiffness: Optional[float] = None
    free_finger_speed: Optional[float] = None
    free_finger_ramp: Optional[float] = None
    contact_memory: Optional[float] = None


@dataclass
class LimitsFile:
    """``safety_qp/data/limits.yaml`` as written."""

    taxel_max: float = 3.0
    default: Optional[RowEntry] = None
    classes: Dict[str, RowEntry] = field(default_factory=dict)
    objects: Dict[str, RowEntry] = field(default_factory=dict)


def _number(value, source: str, key: str, positive: bool) -> float:
    if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        kind = "a positive number" if positive else "a non-negative number"
        raise ConfigError(source, key, f"expected {kind}, got {brief(value)}")
    return float(value)


def _plain_numbers(doc, source: str) -> None:
    """Numbers as numbers: PyYAML reads ``1.5e4`` as the string '1.5e4' (which Drake would
    convert), and the table is written with plain numbers (``limits.yaml``'s header)."""
    if not isinstance(doc, dict):
        return
    rows = [("default", doc.get("default"))]
    for group in ("classes", "objects"):
        if isinstance(doc.get(group), dict):
            rows += [(f"{group}.{name}", row) for name, row in doc[group].items()]
    values = [("taxel_max", doc.get("taxel_max"))]
    for key, row in rows:
        if isinstance(row, dict):
            values += [(f"{key}.{name}", value) for name, value in row.items()]
    for key, value in values:
        if isinstance(value, str):
            kind = "a non-negative number" if key.rsplit(".", 1)[-1] in _NON_NEGATIVE else "a positive number"
            raise ConfigError(source, key, f"expected {kind}, got {brief(value)}")


def _fields(entry: RowEntry, source: str, key: str) -> Dict[str, float]:
    """The fields ``entry`` sets, range-checked."""
    out = {}
    for name, value in dataclasses.asdict(entry).items():
        if value is None:
            continue
        out[name] = _number(value, source, f"{key}.{name}", positive=name not in _NON_NEGATIVE)
        if name == "free_finger_ramp" and out[name] > 1.0:
            raise ConfigError(source, f"{key}.{name}", f"expected a fraction in [0, 1] of total_max, got {brief(value)}")
    return out


def _row(entry: RowEntry, source: str, key: str) -> ClassLimits:
    fields = _fields(entry, source, key)
    for name in _REQUIRED:
        if name not in fields:
            raise ConfigError(source, f"{key}.{name}", "missing")
    row = ClassLimits(**fields)
    if row.total_max < row.finger_max:
        raise ConfigError(source, f"{key}.total_max",
                          f"expected at least finger_max ({row.finger_max:g}): the hand presses with at least "
                          f"one finger's force, got {row.total_max:g}")
    if row.min_grip > row.total_max:
        raise ConfigError(source, f"{key}.min_grip",
                          f"expected at most total_max ({row.total_max:g}), got {row.min_grip:g}")
    return row


def parse_limits(doc, source: str) -> LimitsTable:
    """Build a :class:`LimitsTable` from a parsed YAML document, validating every entry."""
    _plain_numbers(doc, source)
    if isinstance(doc, dict) and "objects" in doc and doc["objects"] is None:  # "objects:" with none listed
        doc = {**doc, "objects": {}}
    table = parse_typed(yaml.safe_dump(doc, sort_keys=False), LimitsFile, source)
    taxel_max = _number(table.taxel_max, source, "taxel_max", positive=True)
    if table.default is None:
        raise ConfigError(source, "default", "missing")
    rows: Dict[str, ClassLimits] = {DEFAULT_KEY: _row(table.default, source, "default")}
    for key, entry in table.classes.items():
        if key not in CLASS_KEYS:
            raise ConfigError(source, f"classes.{key}", f"unknown class; known: {', '.join(CLASS_KEYS)}")
        rows[key] = _row(entry, source, f"classes.{key}")
    for key in CLASS_KEYS:
        if key not in rows:
            raise ConfigError(source, f"classes.{key}", "missing (every label combination needs a row)")
    objects = {str(name): _fields(entry, source, f"objects.{name}") for name, entry in table.objects.items()}
    return LimitsTable(classes=rows, taxel_max=taxel_max, objects=objects, source=source)


def load_limits(path: Path | str | None = None) -> LimitsTable:
    """Load and validate a limits table (the package's ``data/limits.yaml`` by default)."""
    path = LIMITS_PATH if path is None else path
    return parse_limits(read_yaml(path), str(path))
