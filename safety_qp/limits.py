"""Contact-force limits per object-property label, as data (``safety_qp/data/limits.yaml``).

Labels are the paper's 6-vector ``[light, heavy, hard, soft, non_slippery, slippery]``
(:mod:`plant.labels`: the names, pairs and class keys) with 0/1 entries; :func:`class_key` maps
one to ``"heavy-soft-slippery"`` style keys (one name of each pair), or to ``"default"`` when a
pair has neither entry set (unknown property, e.g. the all-zero vector). Setting both entries of
a pair, a value other than 0/1, or a wrong length is an error.

A table holds one :class:`ClassLimits` row per class key (all 8 plus ``default``), the per-taxel
limit ``taxel_max`` and per-object overrides (``objects: {name: {field: value}}``) applied on top
of the row that the labels select; :meth:`LimitsTable.cautious_row` is the row that is safe for
every class of a set (the row in force while the labels are unsure, :mod:`safety_qp.row_in_force`).
A table is immutable (its mappings are read-only), so one loaded table may be shared.

The YAML is parsed once into plain data (:func:`plant.config.read_yaml`), checked against the
typed dataclasses :class:`LimitsFile` and :class:`RowEntry` (:func:`plant.config.check_against_schema`),
built into them, then every value is range-checked; an error names the file, the key and the
value: ``limits.yaml: classes.heavy-soft-slippery.total_max: expected a positive number, got -3``.
:func:`load_limits` keeps the tables it loaded, keyed by the path and the file's bytes, so a
file is parsed once however many parts of an episode ask for it (scenario validation, the
filter, the summary) and a changed file is parsed again.
"""

import dataclasses
import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Dict, Iterable, Mapping, Optional, Sequence

import numpy as np

from plant.config import ConfigError, brief, check_against_schema, parse_yaml, read_yaml_text
from plant.labels import CLASS_KEYS, LABEL_NAMES, LABEL_PAIRS  # noqa: F401 (re-exported)

LIMITS_PATH = Path(__file__).resolve().parent / "data" / "limits.yaml"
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


APPROACH_RULES = ("free_finger_speed", "free_finger_ramp", "contact_memory")
"""The row fields that may be unset (None: the filter's own value from its config)."""
_LOWEST = ("finger_max", "total_max", "free_finger_speed", "free_finger_ramp")  # cautious = the lowest
_HIGHEST = ("contact_stiffness", "contact_memory")  # cautious = the highest


@dataclass(frozen=True)
class LimitsTable:
    """A validated limits table (read-only mappings: one table may be shared)."""

    classes: Mapping[str, ClassLimits]  # every key of ALL_KEYS
    taxel_max: float = 3.0  # N per taxel (uSkin manual)
    objects: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = "<limits>"

    def __post_init__(self):
        object.__setattr__(self, "classes", MappingProxyType(dict(self.classes)))
        object.__setattr__(self, "objects", MappingProxyType(
            {name: MappingProxyType(dict(fields)) for name, fields in self.objects.items()}))

    def __reduce__(self):  # read-only mappings do not pickle; the table does (a worker's task)
        return (LimitsTable, (dict(self.classes), self.taxel_max,
                              {name: dict(fields) for name, fields in self.objects.items()}, self.source))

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

    def cautious_row(self, keys: Iterable[str], object_name: Optional[str] = None,
                     unset: Optional[Mapping[str, float]] = None) -> ClassLimits:
        r"""The row that is safe for every class of ``keys`` (class keys, at least one), each
        row taken with ``object_name``'s overrides (:meth:`row`). With :math:`r_k` those rows:

        - upper force limits, the lowest: :math:`U = \min_k U_k` (``finger_max``),
          :math:`T = \min_k T_k` (``total_max``); :math:`T \ge U` holds as in every row;
        - ``contact_stiffness``, the highest: the force model then predicts the largest force
          change per radian, so the QP lets the least motion into a contact;
        - the approach rules: ``free_finger_speed`` and ``free_finger_ramp`` the lowest (a
          finger the skin does not read is slowed soonest and most), ``contact_memory`` the
          longest;
        - the grip floor, the largest need the plausible classes can all bear:
          :math:`G = \min(\max_k G_k, T)`. A floor is a need, not a limit: a heavy class needs
          :math:`\sum f \ge m g / \mu` to hold its object, a light class needs none, so the
          lowest floor (0 as soon as a light class is plausible) would let a heavy object slip
          while its weight is unsure, which is when it is being lifted. The largest floor
          alone may exceed what a plausible class may take (a heavy slippery class's 4 N floor
          beside a light soft class allowed 3.5 N in all): the upper limits win, and the floor
          is capped at the cautious total limit, so no plausible class is pressed past its own
          limit for another's sake. (Every row already has :math:`G_k \le T_k`; the cap binds
          only where another plausible class's total limit is lower.)

        ``unset``: what an unset approach rule (None) stands for, by field name (the filter
        passes its config's values); a row leaving a rule unset takes that value before the
        combination. A rule ``unset`` does not name is combined over the rows that set it (None
        where none does). One key gives that class's row, with ``unset`` filled in.
        """
        rows = [self.row(key, object_name) for key in keys]
        if not rows:
            raise ValueError("cautious_row: expected at least one class key")
        unset = unset or {}
        out = {}
        for name in (f.name for f in dataclasses.fields(ClassLimits)):
            values = [getattr(r, name) for r in rows]
            if name in APPROACH_RULES:
                values = [unset.get(name) if v is None else v for v in values]
                values = [float(v) for v in values if v is not None]
                if not values:
                    out[name] = None
                    continue
            if name in _LOWEST:
                out[name] = min(values)
            elif name in _HIGHEST:
                out[name] = max(values)
        out["min_grip"] = min(max(r.min_grip for r in rows), out["total_max"])
        return ClassLimits(**out)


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
    doc = {} if doc is None else doc
    if isinstance(doc, dict) and "objects" in doc and doc["objects"] is None:  # "objects:" with none listed
        doc = {**doc, "objects": {}}
    check_against_schema(doc, LimitsFile, source)  # a mapping of known keys and types from here
    table = LimitsFile(
        taxel_max=doc.get("taxel_max", LimitsFile.taxel_max),
        default=None if doc.get("default") is None else RowEntry(**doc["default"]),
        classes={key: RowEntry(**entry) for key, entry in doc.get("classes", {}).items()},
        objects={name: RowEntry(**entry) for name, entry in doc.get("objects", {}).items()})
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


_LOADED: "OrderedDict[tuple, LimitsTable]" = OrderedDict()
_LOADED_MAX = 32  # tables kept (a tune-limits worker loads one file per scale)


def load_limits(path: Path | str | None = None) -> LimitsTable:
    """Load and validate a limits table (the package's ``data/limits.yaml`` by default).

    The same table object comes back for the same path (as given and resolved) and the same
    file bytes: the file is read each call (a few kB) and parsed (:func:`parse_limits`) only
    when its bytes are new. (A key of modification time and size would miss a rewrite of the
    same size within the file system's timestamp resolution.) :func:`clear_limits_cache`
    forgets the tables."""
    path = LIMITS_PATH if path is None else path
    source = str(path)
    text = read_yaml_text(path)
    key = (source, str(Path(path).resolve()), hashlib.sha256(text.encode("utf-8")).hexdigest())
    table = _LOADED.get(key)
    if table is None:
        table = parse_limits(parse_yaml(text, source), source)
        _LOADED[key] = table
        while len(_LOADED) > _LOADED_MAX:
            _LOADED.popitem(last=False)
    else:
        _LOADED.move_to_end(key)
    return table


def clear_limits_cache() -> None:
    """Forget the tables :func:`load_limits` keeps (the next load of each file parses it)."""
    _LOADED.clear()
