r"""A pull on the held object: the experimenter of the paper's disturbance test (Sec. V-D), who
pulls the object down or sideways during the hold.

The station's world frame (:mod:`plant.station`): the desk top is z = 0, the hand hangs above
it palm-down (root at ``hand_height``), fingers along +x, and it lifts objects up to its palm.
The pull is a constant force at the object's centre of mass during a window,

.. math::

    F_W(t) = \begin{cases} m_F\, \hat d & t \in [t_0, t_0 + T) \\ 0 & \text{otherwise} \end{cases}
    \qquad \tau_{B_{cm}} = 0

(magnitude :math:`m_F` N, unit direction :math:`\hat d` in the world, onset :math:`t_0`,
duration :math:`T`). Applied at the centre of mass it adds :math:`F_W / m` to the object's
acceleration and nothing to its angular acceleration. The plant is discrete: the force read at
step time :math:`t_n` acts over :math:`[t_n, t_n + h)`, so the impulse is
:math:`m_F\, h\, \#\{n : t_n \in [t_0, t_0 + T)\}`, which is :math:`m_F T` when :math:`t_0` and
:math:`T` are multiples of the step :math:`h`.

Directions (:data:`DIRECTIONS`):

- ``down``: :math:`-z` world, away from the palm toward the desk: the pull that drags a held
  object out of the hand.
- ``sideways``: :math:`+y` world, horizontal, across the hand: parallel to the palm and
  perpendicular both to the fingers (+x) and to the pinch (the thumb closes against the
  fingers along x).

Both are tangential to the pinch's contacts: the fingers hold against either by friction.
"""

from dataclasses import dataclass  # (no postponed annotations: yaml_load_typed reads the field types)
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from plant.config import bounded

DIRECTIONS = {"down": (0.0, 0.0, -1.0), "sideways": (0.0, 1.0, 0.0)}
"""Unit pull directions in the world frame, by name (see the module docstring)."""
MAX_PULL = 50.0  # N, the largest magnitude a config may ask for (the catalog's objects weigh <= 1 N)


@dataclass
class ObjectPullConfig:
    """The station's pull on its object (``station.pull`` in a scenario).

    ``direction``: ``down`` (-z world, away from the palm toward the desk) or ``sideways`` (+y
    world, across the hand, parallel to the palm and perpendicular to the fingers and the
    pinch); ``magnitude`` N at the object's centre of mass during [``onset``, ``onset`` +
    ``duration``) s of simulated time; nothing outside that window or when not ``enabled``."""

    enabled: bool = False
    direction: str = "down"
    magnitude: float = bounded(2.0, 0.0, MAX_PULL, "N")
    # s; the shipped hybrid and the policy alone hold every training object by 1 s, the
    # demonstrator reaches the palm by 5.5 s and its object stops rising by 6.4 s
    # (docs/station.md, "Pulling the object"): 6.5 s is in the hold of all three; run 10 s
    onset: float = bounded(6.5, 0.0, 600.0, "s")
    duration: float = bounded(0.3, 0.0, 10.0, "s", low_open=True)


def pull_direction(name: str) -> np.ndarray:
    """The unit world direction of pull ``name`` (a key of :data:`DIRECTIONS`)."""
    if name not in DIRECTIONS:
        raise ValueError(f"pull direction {name!r}: known: {', '.join(DIRECTIONS)}")
    return np.array(DIRECTIONS[name])


def pull_force(config: ObjectPullConfig) -> np.ndarray:
    """The pull's force in the world frame, ``magnitude * direction`` (N, 3)."""
    return float(config.magnitude) * pull_direction(config.direction)


class ObjectPull(LeafSystem):
    """A constant world force ``force_W`` (N, 3) at a body's centre of mass during [``onset``,
    ``onset + duration``) s.

    Output ``spatial_forces`` (abstract, a list of
    :class:`pydrake.multibody.plant.ExternallyAppliedSpatialForce`, for the plant's
    ``applied_spatial_force`` input): inside the window one entry, on ``body`` at
    ``p_BoBq_B = p_BoBcm_B`` (the body's default centre of mass) with ``F_Bq_W = (0, force_W)``
    (no torque about that point); outside it the empty list. It depends on time alone."""

    def __init__(self, body, force_W: Sequence[float], onset: float, duration: float):
        super().__init__()
        force_W = np.asarray(force_W, float).reshape(3)
        if not np.all(np.isfinite(force_W)) or not np.isfinite(onset) or not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"expected a finite force, a finite onset and a positive duration; "
                             f"got {force_W.tolist()}, {onset!r}, {duration!r}")
        self._onset, self._end = float(onset), float(onset) + float(duration)
        self._force = ExternallyAppliedSpatialForce()
        self._force.body_index = body.index()
        self._force.p_BoBq_B = np.asarray(body.default_com(), float)
        self._force.F_Bq_W = SpatialForce(np.zeros(3), force_W)
        self.force_W = force_W
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                       self._calc, prerequisites_of_calc={self.time_ticket()})

    def active(self, time: float) -> bool:
        """Whether the pull acts at ``time`` (s): ``onset <= time < onset + duration``."""
        return self._onset <= time < self._end

    def _calc(self, context, output):
        output.set_value([self._force] if self.active(context.get_time()) else [])


def add_object_pull(builder, plant, body, config: ObjectPullConfig) -> ObjectPull | None:
    """Add the pull of ``config`` on ``body`` to ``builder`` and connect it to ``plant``'s
    ``applied_spatial_force`` input; None (nothing added) when the pull is not enabled."""
    if not config.enabled:
        return None
    pull = builder.AddNamedSystem("object_pull", ObjectPull(body, pull_force(config), config.onset, config.duration))
    builder.Connect(pull.get_output_port(), plant.get_applied_spatial_force_input_port())
    return pull
