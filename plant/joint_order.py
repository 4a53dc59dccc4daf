"""Driver joint orders, named, as mappings by joint name.

The project's vectors are in *project order*: ``joint_0 .. joint_15`` = index 0-3, middle 4-7,
ring 8-11, thumb 12-15 (:data:`plant.allegro_figures.JOINT_NAMES`). A driver lists the same
joints in its own order: slot ``i`` of its message holds joint ``order.names[i]``. With
``perm[i]`` = the project index of ``order.names[i]``::

    to_driver(p)[i] = p[perm[i]]          (project -> driver)
    to_project(d)[perm[i]] = d[i]         (driver -> project)

so ``to_project(to_driver(p)) == p``. Built-in orders:

- ``project``: the project's own order (index, middle, ring, thumb).
- ``ros1``: the SimLab ROS 1 driver (``allegro_hand_ros``): index first, thumb last; same
  slots as ``project`` (its joint names are ``joint_0.0`` ..., listed in ``driver_names``).
- ``drake_example``: Drake's Allegro example (``GetPreferredJointOrdering``): thumb first,
  then index, middle, ring.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from plant.allegro_figures import FINGERS, JOINT_NAMES


def _finger(name: str) -> Tuple[str, ...]:
    start = 4 * FINGERS.index(name)
    return JOINT_NAMES[start:start + 4]


@dataclass(frozen=True)
class JointOrder:
    """A driver's joint order: ``names[i]`` (project joint names) is the joint in slot i."""

    name: str
    names: Tuple[str, ...]
    driver_names: Optional[Tuple[str, ...]] = None  # the driver's own spelling, if different

    def __post_init__(self):
        if sorted(self.names) != sorted(JOINT_NAMES) or len(self.names) != len(JOINT_NAMES):
            raise ValueError(f"joint order {self.name!r} is not a permutation of {JOINT_NAMES}")
        perm = np.array([JOINT_NAMES.index(n) for n in self.names])
        perm.setflags(write=False)
        object.__setattr__(self, "_perm", perm)

    @property
    def perm(self) -> np.ndarray:
        """``perm[i]`` = project index of the joint in driver slot ``i`` (read-only)."""
        return self._perm

    def to_driver(self, project_values) -> np.ndarray:
        p = np.asarray(project_values, dtype=float)
        _check(p, self.name)
        return p[self.perm]

    def to_project(self, driver_values) -> np.ndarray:
        d = np.asarray(driver_values, dtype=float)
        _check(d, self.name)
        out = np.empty_like(d)
        out[self.perm] = d
        return out

    def mapping(self) -> Dict[str, int]:
        """Joint name -> driver slot."""
        return {n: i for i, n in enumerate(self.names)}


def _check(values: np.ndarray, name: str) -> None:
    if values.shape != (len(JOINT_NAMES),):
        raise ValueError(f"joint order {name!r}: expected {len(JOINT_NAMES)} values, got shape "
                         f"{values.shape}")


_ORDERS: Dict[str, JointOrder] = {}


def register_joint_order(name: str, names: Sequence[str],
                         driver_names: Optional[Sequence[str]] = None) -> JointOrder:
    order = JointOrder(name, tuple(names), tuple(driver_names) if driver_names else None)
    _ORDERS[name] = order
    return order


def joint_order(name: str) -> JointOrder:
    """The registered order called ``name``."""
    try:
        return _ORDERS[name]
    except KeyError:
        raise KeyError(f"unknown driver joint order {name!r}; known: {sorted(_ORDERS)}") from None


def available_joint_orders() -> Tuple[str, ...]:
    return tuple(sorted(_ORDERS))


register_joint_order("project", JOINT_NAMES)
register_joint_order("ros1", JOINT_NAMES, [f"joint_{i}.0" for i in range(16)])
register_joint_order("drake_example",
                     _finger("thumb") + _finger("index") + _finger("middle") + _finger("ring"))
