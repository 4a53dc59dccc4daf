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

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from plant.config import ConfigError, as_number, read_yaml
from plant.labels import LABEL_NAMES, LABEL_PAIRS, label_class, labels_from_names  # noqa: F401 (re-exported)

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


def _positive(value, source, key) -> float:
    number = as_number(value)
    if number is None or not np.isfinite(number) or number <= 0:
        raise ConfigError(source, key, f"expected a positive number, got {value!r}")
    return number


_OBJECT_KEYS = ("set", "labels", "shape", "mass", "friction", "hydroelastic_modulus", "point_stiffness",
                "dissipation", "colour", "description")


def _parse_object(name: str, entry, source: str) -> ObjectSpec:
    key = f"objects.{name}"
    if not isinstance(entry, dict):
        raise ConfigError(source, key, f"expected a mapping, got {entry!r}")
    for k in entry:
        if k not in _OBJECT_KEYS:
            raise ConfigError(source, f"{key}.{k}", f"unknown key; known keys: {', '.join(_OBJECT_KEYS)}")
    for k in ("labels", "shape", "mass", "friction", "hydroelastic_modulus", "point_stiffness"):
        if k not in entry:
            raise ConfigError(source, f"{key}.{k}", "missing")
    obj_set = entry.get("set", "other")
    if obj_set not in SETS:
        raise ConfigError(source, f"{key}.set", f"expected one of {', '.join(SETS)}, got {obj_set!r}")
    if not isinstance(entry["labels"], list):
        raise ConfigError(source, f"{key}.labels", f"expected a list of label names, got {entry['labels']!r}")
    labels = labels_from_names(entry["labels"], source, f"{key}.labels")
    shape = entry["shape"]
    if not isinstance(shape, dict) or shape.get("type") not in SHAPES:
        raise ConfigError(source, f"{key}.shape", f"expected a mapping with type one of {', '.join(SHAPES)}, got {shape!r}")
    kind = shape["type"]
    for k in shape:
        if k != "type" and k not in SHAPES[kind]:
            raise ConfigError(source, f"{key}.shape.{k}", f"unknown key for a {kind}; known: {', '.join(SHAPES[kind])}")
    dims: List[float] = []
    for k in SHAPES[kind]:
        if k not in shape:
            raise ConfigError(source, f"{key}.shape.{k}", "missing")
        value = shape[k]
        if isinstance(value, list):
            if len(value) != 3:
                raise ConfigError(source, f"{key}.shape.{k}", f"expected 3 numbers, got {value!r}")
            dims += [_positive(v, source, f"{key}.shape.{k}") for v in value]
        else:
            dims.append(_positive(value, source, f"{key}.shape.{k}"))
    friction = _positive(entry["friction"], source, f"{key}.friction")
    colour = entry.get("colour", [0.9, 0.6, 0.2, 1.0])
    if not (isinstance(colour, list) and len(colour) == 4):
        raise ConfigError(source, f"{key}.colour", f"expected [r, g, b, a], got {colour!r}")
    return ObjectSpec(
        name=name, set=obj_set, labels=labels, shape=kind, dims=tuple(dims),
        mass=_positive(entry["mass"], source, f"{key}.mass"), friction=friction,
        hydroelastic_modulus=_positive(entry["hydroelastic_modulus"], source, f"{key}.hydroelastic_modulus"),
        point_stiffness=_positive(entry["point_stiffness"], source, f"{key}.point_stiffness"),
        dissipation=_positive(entry.get("dissipation", 5.0), source, f"{key}.dissipation"),
        colour=tuple(float(c) for c in colour), description=str(entry.get("description", "")))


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
    path = Path(path) if path else CATALOG_PATH
    doc = read_yaml(path)
    source = str(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("objects"), dict):
        raise ConfigError(source, "objects", "expected a mapping 'objects: {name: {...}}'")
    for k in doc:
        if k != "objects":
            raise ConfigError(source, str(k), "unknown key; known keys: objects")
    objects = {str(n): _parse_object(str(n), e, source) for n, e in doc["objects"].items()}
    return Catalog(objects=objects, source=source)


# ----------------------------------------------------------------------------- Drake


def drake_shape(spec: ObjectSpec):
    from pydrake.geometry import Box, Cylinder, Ellipsoid, Sphere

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
    from pydrake.math import RotationMatrix

    if spec.shape == "cylinder":
        return RotationMatrix.MakeXRotation(np.pi / 2)
    return RotationMatrix()


def add_object(plant, spec: ObjectSpec, resolution_hint: float = 0.01):
    """Add ``spec`` as a free body named ``object`` in model instance ``object``.

    Geometry is registered on the body in its placed orientation, so the body frame is the
    placed frame (x along the hand, y across, z up when resting). Returns (model, body).
    """
    from pydrake.geometry import AddCompliantHydroelasticProperties, AddContactMaterial, CalcVolume, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import CalcSpatialInertia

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

