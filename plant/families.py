"""Class families: objects drawn per label class, as data plus a seed.

A families file (``plant/data/families.yaml``; a user's own with ``--families FILE``) gives,
for each label, the range of the property it sets -- ``light``/``heavy`` the mass,
``hard``/``soft`` the hydroelastic modulus and point stiffness, ``non_slippery``/``slippery``
the friction -- and the shapes with their weights and dimension ranges. An object of class ``w-s-f`` draws each
property uniformly in its range and a shape with probability proportional to its weight, each
dimension uniformly in its range. :func:`draw_catalog` is deterministic in (families, classes,
count, seed): draw k of class c uses the generator seeded with ``[seed, index of c, k]``, so
adding classes or objects never changes the others.
"""

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import yaml

from plant.config import ConfigError, brief, load_typed
from plant.labels import CLASS_KEYS, LABEL_PAIRS, labels_from_names
from plant.objects import RANGES, SHAPES, Catalog, ObjectSpec
from plant.plausibility import LabelContradictionWarning, interval_contradictions

FAMILIES_PATH = Path(__file__).resolve().parent / "data" / "families.yaml"
PROPERTIES = (("mass",), ("hydroelastic_modulus", "point_stiffness"), ("friction",))  # set by each label pair


@dataclass
class VectorRange:
    """Three dimensions drawn each in [low[i], high[i]] (m)."""

    low: List[float] = field(default_factory=list)
    high: List[float] = field(default_factory=list)

    def intervals(self) -> List[List[float]]:
        return [[a, b] for a, b in zip(self.low, self.high)] if len(self.low) == len(self.high) == 3 else []


@dataclass
class ShapeFamily:
    """One shape's weight and dimension ranges: ``radius`` and ``length`` [low, high] (m),
    ``size`` (box) and ``semi_axes`` (ellipsoid) a :class:`VectorRange`."""

    weight: float = 1.0
    radius: List[float] = field(default_factory=list)
    length: List[float] = field(default_factory=list)
    size: VectorRange = field(default_factory=VectorRange)
    semi_axes: VectorRange = field(default_factory=VectorRange)

    def intervals(self, dim: str) -> List[List[float]]:
        """The [low, high] intervals of dimension ``dim`` (one, or three for a vector)."""
        value = getattr(self, dim)
        return value.intervals() if isinstance(value, VectorRange) else ([value] if value else [])


@dataclass
class MassRange:
    mass: List[float] = field(default_factory=list)  # kg, [low, high]


@dataclass
class StiffnessRange:
    hydroelastic_modulus: List[float] = field(default_factory=list)  # Pa, [low, high]
    point_stiffness: List[float] = field(default_factory=list)  # N/m, [low, high]


@dataclass
class FrictionRange:
    friction: List[float] = field(default_factory=list)  # [low, high]


@dataclass
class FamiliesFile:
    """Per label, the range of the property it sets; the shapes."""

    light: MassRange = field(default_factory=MassRange)
    heavy: MassRange = field(default_factory=MassRange)
    hard: StiffnessRange = field(default_factory=StiffnessRange)
    soft: StiffnessRange = field(default_factory=StiffnessRange)
    non_slippery: FrictionRange = field(default_factory=FrictionRange)
    slippery: FrictionRange = field(default_factory=FrictionRange)
    shapes: Dict[str, ShapeFamily] = field(default_factory=dict)


def _check_interval(interval, source: str, key: str, low: float, high: float) -> tuple:
    if len(interval) != 2 or not (low <= interval[0] <= interval[1] <= high):
        raise ConfigError(source, key, f"expected [low, high] with {low:g} <= low <= high <= {high:g}, "
                                       f"got {brief(interval)}")
    return float(interval[0]), float(interval[1])


def _check(doc: FamiliesFile, source: str) -> FamiliesFile:
    for pair, names in zip(LABEL_PAIRS, PROPERTIES):
        for label in pair:
            for name in names:
                low, high, _ = RANGES[name]
                interval = _check_interval(getattr(getattr(doc, label), name), source, f"{label}.{name}", low, high)
                problem = interval_contradictions(label, name, interval)
                if problem:
                    warnings.warn(f"{source}: the label contradicts the physics: {problem}",
                                  LabelContradictionWarning, stacklevel=3)
    if not doc.shapes:
        raise ConfigError(source, "shapes", "missing")
    low, high, _ = RANGES["dims"]
    for name, shape in doc.shapes.items():
        if name not in SHAPES:
            raise ConfigError(source, f"shapes.{name}", f"unknown shape; known: {', '.join(SHAPES)}")
        if not shape.weight > 0:
            raise ConfigError(source, f"shapes.{name}.weight", f"expected a positive number, got {shape.weight!r}")
        for dim in SHAPES[name]:
            ranges = shape.intervals(dim)
            if not ranges:
                raise ConfigError(source, f"shapes.{name}.{dim}", "missing (a [low, high] pair, or low/high "
                                                                  "lists of three for size and semi_axes)")
            for i, interval in enumerate(ranges):
                _check_interval(interval, source, f"shapes.{name}.{dim}" + (f"[{i}]" if len(ranges) == 3 else ""),
                                low, high)
    return doc


def load_families(path: Optional[Path | str] = None) -> FamiliesFile:
    """The families in ``path`` (the built-in ones when None), checked."""
    path = Path(path) if path else FAMILIES_PATH
    return _check(load_typed(path, FamiliesFile), str(path))


def _uniform(rng, interval) -> float:
    return float(rng.uniform(interval[0], interval[1]))


def draw_object(families: FamiliesFile, class_key: str, rng: np.random.Generator, name: str,
                set_name: str = "train") -> ObjectSpec:
    """One object of label class ``class_key`` (e.g. ``light-soft-slippery``) drawn with ``rng``."""
    labels = class_key.split("-")
    weight, softness, slipperiness = labels
    shapes = sorted(families.shapes)
    p = np.array([families.shapes[s].weight for s in shapes])
    shape = shapes[int(rng.choice(len(shapes), p=p / p.sum()))]
    family = families.shapes[shape]
    dims = [_uniform(rng, r) for dim in SHAPES[shape] for r in family.intervals(dim)]
    stiff = getattr(families, softness)
    return ObjectSpec(
        name=name, set=set_name, labels=labels_from_names(labels, "families", class_key), shape=shape,
        dims=tuple(dims), mass=_uniform(rng, getattr(families, weight).mass),
        friction=_uniform(rng, getattr(families, slipperiness).friction),
        hydroelastic_modulus=_uniform(rng, stiff.hydroelastic_modulus),
        point_stiffness=_uniform(rng, stiff.point_stiffness),
        colour=tuple(float(c) for c in rng.uniform(0.3, 0.95, 3)) + (1.0,),
        description=f"drawn from the {class_key} family (seed {name.rsplit('_s', 1)[-1]})")


def draw_catalog(per_class: int, seed: int, families: Optional[FamiliesFile] = None,
                 classes: Sequence[str] = CLASS_KEYS, set_name: str = "train") -> Catalog:
    """``per_class`` objects of each class in ``classes``, named ``<class>_<k>_s<seed>``."""
    families = families or load_families()
    objects = {}
    for c, key in enumerate(CLASS_KEYS):
        if key not in classes:
            continue
        for k in range(per_class):
            name = f"{key}_{k:02d}_s{seed}"
            rng = np.random.default_rng([seed, c, k])
            objects[name] = draw_object(families, key, rng, name, set_name)
    return Catalog(objects=objects, source=f"<families seed {seed}>")


def catalog_yaml(catalog: Catalog, header: str = "") -> str:
    """``catalog`` as a catalog YAML (``plant.objects``), loadable with ``--catalog FILE``."""
    entries = {}
    for name, o in catalog.objects.items():
        shape = {"type": o.shape}
        if o.shape == "cylinder":
            shape.update(radius=round(o.dims[0], 5), length=round(o.dims[1], 5))
        elif o.shape == "sphere":
            shape.update(radius=round(o.dims[0], 5))
        else:
            shape["size" if o.shape == "box" else "semi_axes"] = [round(d, 5) for d in o.dims]
        entries[name] = {"set": o.set, "labels": o.label_names, "shape": shape, "mass": round(o.mass, 5),
                         "friction": round(o.friction, 4), "hydroelastic_modulus": float(f"{o.hydroelastic_modulus:.4g}"),
                         "point_stiffness": float(f"{o.point_stiffness:.4g}"), "colour": [round(c, 3) for c in o.colour],
                         "description": o.description}
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    return comment + yaml.safe_dump({"objects": entries}, sort_keys=False, default_flow_style=None, width=120)
