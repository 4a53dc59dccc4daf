"""Physical plausibility bounds, as data (``plant/data/plausibility.yaml``).

A value can be finite and still not a measurement of this hand: a joint angle of 50 rad, a
taxel force of 1e30 N, a 'light' object of 5 kg. The bounds here say what the hand and its skin
can report (joint limits from the public figures plus a margin, joint speeds, taxel forces)
and what each object label means physically. Their users:

- :func:`frame_fault` -- one hardware status or skin frame (``q``, ``v``, taxel forces): the
  reason it is implausible, or None. Cheap enough for every LCM message.
- :func:`first_implausible` -- an array checked against a bound: the first bad index, for a
  dataset's error naming the trial, the array and the index (``learned_prior.demos``).
- :func:`label_contradictions` -- an object's labels against its mass, stiffness and friction;
  a contradiction is a :class:`LabelContradictionWarning` where a catalog or families file is
  loaded.

(No ``from __future__ import annotations``: ``yaml_load_typed`` reads the field types.)
"""

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from plant import allegro_figures as fig
from plant.config import ConfigError, check_range, load_typed
from plant.labels import LABEL_NAMES

PLAUSIBILITY_PATH = Path(__file__).resolve().parent / "data" / "plausibility.yaml"
LABEL_PROPERTIES = ("mass", "friction", "hydroelastic_modulus", "point_stiffness")


class LabelContradictionWarning(UserWarning):
    """An object's label contradicts its physics (e.g. 'light' with a mass of 5 kg)."""


@dataclass
class LabelRanges:
    """What one label means: [low, high] of the properties it sets (unset: no condition)."""

    mass: List[float] = field(default_factory=list)  # kg
    friction: List[float] = field(default_factory=list)
    hydroelastic_modulus: List[float] = field(default_factory=list)  # Pa
    point_stiffness: List[float] = field(default_factory=list)  # N/m


@dataclass
class PlausibilityFile:
    joint_margin: float = 1.0
    joint_speed_max: float = 100.0
    taxel_force_max: float = 500.0
    finger_force_max: float = 5000.0
    position_max: float = 1e4
    labels: Dict[str, LabelRanges] = field(default_factory=dict)


@dataclass(frozen=True)
class Plausibility:
    """The checked bounds; ``q_low``/``q_high`` (16,) are the joint limits widened by the margin."""

    q_low: np.ndarray
    q_high: np.ndarray
    joint_speed_max: float
    taxel_force_max: float
    finger_force_max: float
    position_max: float
    labels: Mapping[str, Mapping[str, Tuple[float, float]]]
    source: str = "<plausibility>"


def parse_plausibility(doc: PlausibilityFile, source: str) -> Plausibility:
    margin = check_range(doc.joint_margin, 0.0, 3.0, source, "joint_margin", "rad")
    speed = check_range(doc.joint_speed_max, 0.0, 1e4, source, "joint_speed_max", "rad/s", low_open=True)
    force = check_range(doc.taxel_force_max, 0.0, 1e6, source, "taxel_force_max", "N", low_open=True)
    finger = check_range(doc.finger_force_max, 0.0, 1e7, source, "finger_force_max", "N", low_open=True)
    position = check_range(doc.position_max, 0.0, 1e6, source, "position_max", "m", low_open=True)
    labels: Dict[str, Dict[str, Tuple[float, float]]] = {}
    for label, ranges in doc.labels.items():
        if label not in LABEL_NAMES:
            raise ConfigError(source, f"labels.{label}", f"unknown label; known: {', '.join(LABEL_NAMES)}")
        labels[label] = {}
        for name in LABEL_PROPERTIES:
            interval = getattr(ranges, name)
            if not interval:
                continue
            key = f"labels.{label}.{name}"
            if len(interval) != 2:
                raise ConfigError(source, key, f"expected [low, high], got {interval!r}")
            low, high = (check_range(v, 0.0, 1e15, source, key) for v in interval)
            if low > high:
                raise ConfigError(source, key, f"expected low <= high, got {interval!r}")
            labels[label][name] = (low, high)
    joints = fig.REVOLUTE_JOINTS
    q_low = np.array([j.lower for j in joints]) - margin
    q_high = np.array([j.upper for j in joints]) + margin
    return Plausibility(q_low, q_high, speed, force, finger, position, labels, source)


def load_plausibility(path: Optional[Path | str] = None) -> Plausibility:
    """The bounds in ``path`` (the shipped ``plant/data/plausibility.yaml`` when None), checked."""
    if path is None:
        return _shipped()
    return parse_plausibility(load_typed(path, PlausibilityFile), str(path))


@lru_cache(maxsize=1)
def _shipped() -> Plausibility:
    return parse_plausibility(load_typed(PLAUSIBILITY_PATH, PlausibilityFile), str(PLAUSIBILITY_PATH))


# ----------------------------------------------------------------------------- checks


def first_implausible(values, low, high) -> Optional[Tuple[List[int], float]]:
    """(index, value) of the first entry of ``values`` outside [low, high] or not finite
    (``low``/``high`` scalars or arrays broadcasting against ``values``), else None."""
    values = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = ~((values >= low) & (values <= high))
    if not bad.any():
        return None
    index = np.argwhere(bad)[0]
    return [int(i) for i in index], float(values[tuple(index)])


def frame_fault(q=None, v=None, taxel_forces=None, bounds: Optional[Plausibility] = None) -> Optional[str]:
    """Why one hand frame is not a measurement of this hand, or None when it is plausible.

    ``q`` (16,) rad, ``v`` (16,) rad/s in the project's joint order (a status message), and
    ``taxel_forces`` (N, 3) or flat, newtons (a skin frame); any may be None (not checked).
    Non-finite values are faults too. The reason reads e.g. ``"q[3] = 50 rad outside [-0.577,
    2.618] (joint limits + margin)"``. About 10 microseconds per frame."""
    b = bounds or _shipped()
    if q is not None:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != b.q_low.shape:
            return f"q has {q.size} values, expected {b.q_low.size}"
        hit = first_implausible(q, b.q_low, b.q_high)
        if hit:
            i = hit[0][0]
            return (f"q[{i}] = {hit[1]:.4g} rad outside [{b.q_low[i]:.4g}, {b.q_high[i]:.4g}] "
                    f"(joint limits + margin, {Path(b.source).name})")
    if v is not None:
        hit = first_implausible(np.asarray(v, dtype=float).reshape(-1), -b.joint_speed_max, b.joint_speed_max)
        if hit:
            return f"v[{hit[0][0]}] = {hit[1]:.4g} rad/s beyond +-{b.joint_speed_max:g} rad/s ({Path(b.source).name})"
    if taxel_forces is not None:
        forces = np.asarray(taxel_forces, dtype=float)
        hit = first_implausible(forces, -b.taxel_force_max, b.taxel_force_max)
        if hit:
            where = ",".join(str(i) for i in hit[0])
            return (f"taxel force [{where}] = {hit[1]:.4g} N beyond +-{b.taxel_force_max:g} N "
                    f"({Path(b.source).name})")
    return None


def label_contradictions(labels: Sequence[float], properties: Mapping[str, float],
                         bounds: Optional[Plausibility] = None) -> List[str]:
    """The contradictions between 0/1 ``labels`` (LABEL_NAMES order) and ``properties``
    (``mass``, ``friction``, ``hydroelastic_modulus``, ``point_stiffness``; missing ones skipped),
    e.g. ``["light but mass 5 kg (light: [0, 0.3])"]``."""
    b = bounds or _shipped()
    out = []
    for label, value in zip(LABEL_NAMES, labels):
        if value != 1:
            continue
        for name, (low, high) in b.labels.get(label, {}).items():
            if name in properties and properties[name] is not None and not low <= properties[name] <= high:
                out.append(f"{label} but {name} {properties[name]:g} (a {label} object: [{low:g}, {high:g}])")
    return out


def interval_contradictions(label: str, name: str, interval: Sequence[float],
                            bounds: Optional[Plausibility] = None) -> Optional[str]:
    """A families entry: the contradiction of ``label``'s drawn range of ``name`` with what the
    label means (the drawn range must lie inside it), or None."""
    b = bounds or _shipped()
    meaning = b.labels.get(label, {}).get(name)
    if meaning is None or len(interval) != 2:
        return None
    low, high = meaning
    if interval[0] < low or interval[1] > high:
        return f"{label}.{name} {list(interval)} reaches outside what {label} means ([{low:g}, {high:g}])"
    return None


__all__ = ["PLAUSIBILITY_PATH", "Plausibility", "LabelContradictionWarning", "load_plausibility",
           "parse_plausibility", "frame_fault", "first_implausible", "label_contradictions",
           "interval_contradictions"]
