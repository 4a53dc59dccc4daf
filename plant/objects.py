"""Object catalog: the paper's training and untrained objects as primitive shapes with labels.

Labels follow the paper's order ``[light, heavy, hard, soft, non_slippery, slippery]`` with 1 for
each property that holds. A catalog is YAML (``plant/data/objects.yaml``; a user's own via
``--catalog FILE``)::

    objects:
      plastic_tube:
        set: train                      # train | untrained | other
        labels: [light, soft, slippery]  # one of each pair
        shape: {type: cylinder, radius: 0.018, length: 0.13}
        mass: 0.035                     # kg
        friction: 0.3                   # Coulomb, static = dynamic
        hydroelastic_modulus: 1.5e5     # Pa (compliant hydroelastic)
        point_stiffness: 600            # N/m (point contact)

Shapes: ``cylinder`` (radius, length; lies across the hand, axis along world y), ``box``
(size [x, y, z] in the world when placed), ``sphere`` (radius), ``ellipsoid`` (semi-axes
[a, b, c] along world x, y, z when placed).
"""


import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    Box,
    CalcVolume,
    Cylinder,
    Ellipsoid,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import CalcSpatialInertia

from plant.config import ConfigError, check_name, check_range, load_typed
from plant.labels import LABEL_NAMES, LABEL_PAIRS, label_class, labels_from_names  # noqa: F401 (re-exported)
from plant.plausibility import LabelContradictionWarning, label_contradictions

CATALOG_PATH = Path(__file__).resolve().parent / "data" / "objects.yaml"
SHAPES = {"cylinder": ("radius", "length"), "box": ("size",), "sphere": ("radius",), "ellipsoid": ("semi_axes",)}
SETS = ("train", "untrained", "other")


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    set: str
    labels: tuple  # 6 floats in LABEL_NAMES order
    shape: str
    dims: tuple  # cylinder (r, L); box (x, y, z); sphere (r,); ellipsoid (a, b, c)
    mass: float
    friction: float
    hydroelastic_modulus: float
    point_stiffness: float
    dissipation: float = 5.0
    colour: tuple = (0.9, 0.6, 0.2, 1.0)
    description: str = ""

    @property
    def label_names(self) -> List[str]:
        return [n for n, v in zip(LABEL_NAMES, self.labels) if v]

    @property
    def label_class(self) -> str:
        """``light-soft-slippery`` style name of the label combination."""
        return label_class(self.labels)

    @property
    def soft(self) -> bool:
        return bool(self.labels[3])

    @property
    def half_height(self) -> float:
        """Height of the centre above the desk when resting in its placed orientation."""
        if self.shape in ("cylinder", "sphere"):
            return self.dims[0]
        return self.dims[2] if self.shape == "ellipsoid" else self.dims[2] / 2

    @property
    def half_width_across_pinch(self) -> float:
        """Half extent along the hand (world x when placed): what a pinch closes on."""
        if self.shape in ("cylinder", "sphere"):
            return self.dims[0]
        return self.dims[0] if self.shape == "ellipsoid" else self.dims[0] / 2

    def summary(self) -> dict:
        return {"name": self.name, "set": self.set, "labels": list(self.labels),
                "label_names": self.label_names, "shape": self.shape, "dims": list(self.dims),
                "mass": self.mass, "friction": self.friction}


# Physical ranges a catalog entry is checked against: (low, high, unit); low is exclusive.
RANGES = {
    "mass": (0.0, 5.0, "kg"),
    "friction": (0.0, 3.0, ""),
    "hydroelastic_modulus": (1e3, 1e10, "Pa"),
    "point_stiffness": (10.0, 1e7, "N/m"),
    "dissipation": (0.0, 100.0, "s/m"),
    "dims": (0.002, 0.3, "m"),
}


@dataclass
class ShapeEntry:
    """A catalog shape as written: ``type`` and the dimensions its type takes (:data:`SHAPES`)."""

    type: str = ""
    radius: Optional[float] = None
    length: Optional[float] = None
    size: List[float] = field(default_factory=list)
    semi_axes: List[float] = field(default_factory=list)


@dataclass
class ObjectEntry:
    """One catalog object as written in YAML (the module docstring); checked by :func:`_spec_of`."""

    labels: List[str] = field(default_factory=list)
    shape: Optional[ShapeEntry] = None
    mass: Optional[float] = None
    friction: Optional[float] = None
    hydroelastic_modulus: Optional[float] = None
    point_stiffness: Optional[float] = None
    set: str = "other"
    dissipation: float = 5.0
    colour: List[float] = field(default_factory=lambda: [0.9, 0.6, 0.2, 1.0])
    description: str = ""


@dataclass
class CatalogFile:
    objects: Dict[str, ObjectEntry] = field(default_factory=dict)


def _number(entry, name: str, source: str, key: str) -> float:
    value = getattr(entry, name)
    if value is None:
        raise ConfigError(source, f"{key}.{name}", "missing")
    low, high, unit = RANGES[name]
    if not value > 0:
        raise ConfigError(source, f"{key}.{name}", f"expected a positive number, got {value:g}")
    return check_range(value, low, high, source, f"{key}.{name}", unit, low_open=True)


def _dims(shape: Optional[ShapeEntry], source: str, key: str) -> tuple:
    if shape is None or shape.type not in SHAPES:
        raise ConfigError(source, f"{key}.shape", f"expected a mapping with type one of {', '.join(SHAPES)}, "
                                                  f"got {shape!r}")
    allowed = SHAPES[shape.type]
    dims: List[float] = []
    for name in ("radius", "length", "size", "semi_axes"):
        value = getattr(shape, name)
        given = value is not None and value != []
        if given and name not in allowed:
            raise ConfigError(source, f"{key}.shape.{name}",
                              f"unknown key for a {shape.type}; known: {', '.join(allowed)}")
        if name not in allowed:
            continue
        if not given:
            raise ConfigError(source, f"{key}.shape.{name}", "missing")
        values = value if isinstance(value, list) else [value]
        if isinstance(value, list) and len(value) != 3:
            raise ConfigError(source, f"{key}.shape.{name}", f"expected 3 numbers, got {value!r}")
        low, high, unit = RANGES["dims"]
        dims += [check_range(v, low, high, source, f"{key}.shape.{name}", unit) for v in values]
    return tuple(dims)


def _spec_of(name: str, entry: ObjectEntry, source: str) -> ObjectSpec:
    """The checked :class:`ObjectSpec` of catalog entry ``name``."""
    key = f"objects.{name}"
    check_name(name, source, key)
    if entry.set not in SETS:
        raise ConfigError(source, f"{key}.set", f"expected one of {', '.join(SETS)}, got {entry.set!r}")
    if not entry.labels:
        raise ConfigError(source, f"{key}.labels", "missing")
    labels = labels_from_names(entry.labels, source, f"{key}.labels")
    dims = _dims(entry.shape, source, key)
    if len(entry.colour) != 4:
        raise ConfigError(source, f"{key}.colour", f"expected [r, g, b, a], got {entry.colour!r}")
    colour = tuple(check_range(c, 0.0, 1.0, source, f"{key}.colour[{i}]") for i, c in enumerate(entry.colour))
    low, high, unit = RANGES["dissipation"]
    spec = ObjectSpec(
        name=name, set=entry.set, labels=labels, shape=entry.shape.type, dims=dims,
        mass=_number(entry, "mass", source, key), friction=_number(entry, "friction", source, key),
        hydroelastic_modulus=_number(entry, "hydroelastic_modulus", source, key),
        point_stiffness=_number(entry, "point_stiffness", source, key),
        dissipation=check_range(entry.dissipation, low, high, source, f"{key}.dissipation", unit),
        colour=colour, description=entry.description)
    physics = {"mass": spec.mass, "friction": spec.friction, "hydroelastic_modulus": spec.hydroelastic_modulus,
               "point_stiffness": spec.point_stiffness}
    for problem in label_contradictions(spec.labels, physics):
        warnings.warn(f"{source}: {key}: the label contradicts the physics: {problem}",
                      LabelContradictionWarning, stacklevel=3)
    return spec


@dataclass
class Catalog:
    objects: Dict[str, ObjectSpec] = field(default_factory=dict)
    source: str = ""

    def get(self, name: str) -> ObjectSpec:
        if name not in self.objects:
            raise ConfigError(self.source, "objects", f"unknown object {name!r}; known: {', '.join(self.objects)}")
        return self.objects[name]

    def names(self, selection: str = "all") -> List[str]:
        """Object names for ``train``, ``untrained``, ``all`` or a comma-separated list."""
        if selection == "all":
            return list(self.objects)
        if selection in SETS:
            return [n for n, o in self.objects.items() if o.set == selection]
        names = [s.strip() for s in selection.split(",") if s.strip()]
        for n in names:
            self.get(n)
        return names


def load_catalog(path: Optional[Path | str] = None) -> Catalog:
    """The catalog in ``path`` (the built-in one when None), every entry checked; errors name the
    file, the key and the value."""
    path = Path(path) if path else CATALOG_PATH
    doc = load_typed(path, CatalogFile)
    if not doc.objects:
        raise ConfigError(str(path), "objects", "expected a mapping 'objects: {name: {...}}'")
    objects = {str(n): _spec_of(str(n), e, str(path)) for n, e in doc.objects.items()}
    return Catalog(objects=objects, source=str(path))


# ----------------------------------------------------------------------------- Drake


def drake_shape(spec: ObjectSpec):
    d = spec.dims
    if spec.shape == "cylinder":
        return Cylinder(d[0], d[1])
    if spec.shape == "box":
        return Box(*d)
    if spec.shape == "sphere":
        return Sphere(d[0])
    return Ellipsoid(*d)


def shape_rotation(spec: ObjectSpec):
    """Rotation from the shape's own frame to its placed orientation (cylinder axis along y)."""

    if spec.shape == "cylinder":
        return RotationMatrix.MakeXRotation(np.pi / 2)
    return RotationMatrix()


def add_object(plant, spec: ObjectSpec, resolution_hint: float = 0.01):
    """Add ``spec`` as a free body named ``object`` in model instance ``object``.

    Geometry is registered on the body in its placed orientation, so the body frame is the
    placed frame (x along the hand, y across, z up when resting). Returns (model, body).
    """

    model = plant.AddModelInstance("object")
    shape = drake_shape(spec)
    R = shape_rotation(spec)
    inertia = CalcSpatialInertia(shape, spec.mass / CalcVolume(shape)).ReExpress(R)
    body = plant.AddRigidBody("object", model, inertia)
    props = ProximityProperties()
    AddContactMaterial(dissipation=spec.dissipation, point_stiffness=spec.point_stiffness,
                       friction=CoulombFriction(spec.friction, spec.friction), properties=props)
    AddCompliantHydroelasticProperties(resolution_hint, spec.hydroelastic_modulus, props)
    X_BG = RigidTransform(R, np.zeros(3))
    plant.RegisterCollisionGeometry(body, X_BG, shape, "object_collision", props)
    plant.RegisterVisualGeometry(body, X_BG, shape, "object_visual", np.array(spec.colour))
    return model, body

