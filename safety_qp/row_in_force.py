r"""The limits row in force for a label vector that may be uncertain, and how it is reported.

The filter's ``labels`` input holds six values in the order of :data:`plant.labels.LABEL_NAMES`.

- **0/1 labels** (every value within 1e-6 of 0 or 1): the row of their class key
  (:func:`safety_qp.limits.class_key`), with the object's overrides; a pair with neither set
  gives the ``default`` row; both of a pair set is invalid: the ``default`` row, reported as
  :data:`CLASS_INVALID`.
- **Probabilities** (any other values): :func:`plant.labels.plausible_classes` at the
  confidence threshold :math:`\tau` (``safety.label_confidence``) gives the plausible classes
  :math:`P`. One class (every pair sure): that class's row, reported as its class index, as if
  its 0/1 labels had been given. Several: :meth:`safety_qp.limits.LimitsTable.cautious_row` over
  :math:`P` (each bound the most cautious over the plausible rows), reported as
  :data:`CLASS_CAUTIOUS`. A vector with a NaN, an inf or a value outside [0, 1] says nothing
  about the object: every class is plausible, and the row is the cautious row over all 8.

:class:`RowInForce` carries the row, its class index (an index of
:data:`safety_qp.limits.ALL_KEYS`, or one of the negative codes) and ``plausible``, the bitmask
of the classes whose rows made it (:func:`plant.labels.class_mask`: bit i for ``CLASS_KEYS[i]``;
one bit for a class row, two or more for a cautious row, 0 for the ``default`` row).
"""

from __future__ import annotations

from typing import Dict, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from plant.labels import class_mask, mask_classes, plausible_classes
from safety_qp.limits import ALL_KEYS, DEFAULT_KEY, ClassLimits, LimitsTable, class_key

CLASS_INVALID = -1  # 0/1 labels with both of a pair set: the default row
CLASS_CAUTIOUS = -2  # uncertain labels: the cautious row over the plausible classes
ZERO_ONE_TOLERANCE = 1e-6  # as class_key's


class RowInForce(NamedTuple):
    row: ClassLimits
    index: int  # ALL_KEYS index, CLASS_INVALID or CLASS_CAUTIOUS
    plausible: int  # bitmask of the classes whose rows made ``row`` (module docstring)


def is_zero_one(labels: np.ndarray) -> bool:
    """Every value within :data:`ZERO_ONE_TOLERANCE` of 0 or 1 (NaN is neither)."""
    values = np.asarray(labels, dtype=float)
    return bool(np.all((np.abs(values) <= ZERO_ONE_TOLERANCE) | (np.abs(values - 1.0) <= ZERO_ONE_TOLERANCE)))


def row_in_force(table: LimitsTable, labels: Sequence[float], object_name: Optional[str] = None,
                 threshold: float = 0.9, unset: Optional[Mapping[str, float]] = None,
                 cautious: Optional[Dict[int, RowInForce]] = None) -> RowInForce:
    """The row in force for ``labels`` (6 values; module docstring), ``object_name``'s overrides
    applied. ``threshold``: the confidence :math:`\\tau` in (0.5, 1]; ``unset``: what an unset
    approach rule of a row stands for in a cautious row (:meth:`LimitsTable.cautious_row`);
    ``cautious``: a dict the cautious rows are kept in by plausible bitmask (at most 256), so a
    caller ticking with ever new probabilities combines each set of rows once.
    ValueError for a vector that is not 6 values long."""
    values = np.asarray(labels, dtype=float).reshape(-1)
    if values.shape != (6,):
        raise ValueError(f"labels: expected 6 values, got {values.size}")
    if is_zero_one(values):
        try:
            key = class_key(values, ZERO_ONE_TOLERANCE)
        except ValueError:
            return RowInForce(table.row(DEFAULT_KEY, object_name), CLASS_INVALID, 0)
        index = ALL_KEYS.index(key)
        return RowInForce(table.row(key, object_name), index, 0 if key == DEFAULT_KEY else 1 << index)
    keys = plausible_classes(values, threshold)
    mask = class_mask(keys)
    if len(keys) == 1:
        return RowInForce(table.row(keys[0], object_name), ALL_KEYS.index(keys[0]), mask)
    hit = cautious.get(mask) if cautious is not None else None
    if hit is None:
        hit = RowInForce(table.cautious_row(keys, object_name, unset), CLASS_CAUTIOUS, mask)
        if cautious is not None:
            cautious[mask] = hit
    return hit


def describe(index: int, plausible: int) -> Tuple[str, Tuple[str, ...]]:
    """``(row name, plausible class keys)`` of a reported row: the class key (``default`` for
    :data:`CLASS_INVALID`, whose row it is) or ``"cautious"``, and the keys of the bitmask."""
    index, plausible = int(index), int(plausible)
    if index == CLASS_CAUTIOUS:
        return "cautious", mask_classes(plausible)
    if index == CLASS_INVALID:
        return DEFAULT_KEY, ()
    return ALL_KEYS[index], mask_classes(plausible)
