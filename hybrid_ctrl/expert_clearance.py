"""The thumb's clearance along the expert's approach: Drake signed distances between the thumb's
collision geometry and the object's (and the desk's), on joint-space segments of a plan.

The expert's phases move the joints along straight lines between keyframes. Where an object's
near face stands close to the wrist (a wide box turned by 25 degrees), the thumb cannot back away
from it (three of its joints at their limits in the pre-pinch) and the line from the hover
keyframe to the pre-pinch sweeps its distal link through the object's edge: it pushes the object
over before any finger touches. :func:`clear_hover` picks, from a few thumb postures, the hover
whose two segments (open -> hover -> pre-pinch) keep the thumb farthest from the object::

    clearance(q_a, q_b) = min over s in [0, 1] of min over thumb geometries G
                          of signed_distance(G(q_a + s (q_b - q_a)), object or desk)

sampled at ``samples`` + 1 evenly spaced s.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np
from pydrake.geometry import ProximityProperties
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from plant.hand_model import HandIndexing, add_hand
from plant.objects import ObjectSpec, add_object
from plant.station import DESK, X_W_DESK, hand_root_pose

THUMB_BODIES = ("link_14", "link_15", "link_15_tip")  # the thumb's moving links below its base block
THUMB_JOINTS = slice(12, 16)
# thumb-joint offsets from the pre-pinch tried as hovers: less opposition (joint 12), more
# flexion of the middle joint (14), so the tip uncurls down to the pre-pinch from above and outside
HOVER_OFFSETS = tuple((d12, 0.0, d14, 0.0) for d12 in (-0.4, -0.8) for d14 in (0.4, 0.8, 1.2))


class ApproachScene:
    """The hand welded as in the station, the object as a free body and the desk, with a scene
    graph to query (one per object shape; :meth:`place` moves the object)."""

    def __init__(self, spec: ObjectSpec, hand_height: float):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        hand = add_hand(plant, hand_root_pose(hand_height), scene_graph=scene_graph)
        _, body = add_object(plant, spec)
        desk = plant.RegisterCollisionGeometry(plant.world_body(), X_W_DESK, DESK, "desk_collision",
                                               ProximityProperties())
        plant.Finalize()
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._plant, self._scene_graph, self._body = plant, scene_graph, body
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self._indexing = HandIndexing(plant, hand)
        self.lower, self.upper = self._indexing.lower, self._indexing.upper  # joint limits (16,)
        self._half_height = spec.half_height
        others = list(plant.GetCollisionGeometriesForBody(body)) + [desk]
        thumb = [g for name in THUMB_BODIES for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(name))]
        self._pairs = [(a, b) for a in thumb for b in others]

    def place(self, pose: Tuple[float, float, float]) -> None:
        """Rest the object at ``pose`` = (x, y, yaw deg) on the desk."""
        x, y, yaw = (float(v) for v in pose)
        X = RigidTransform(RollPitchYaw(0.0, 0.0, np.radians(yaw)), [x, y, self._half_height])
        self._plant.SetFreeBodyPose(self._plant_context, self._body, X)

    def clearance(self, q: np.ndarray) -> float:
        """Smallest signed distance (m) between the thumb and the object or the desk at joints ``q`` (16,)."""
        positions = self._plant.GetPositions(self._plant_context)
        positions[self._indexing.q_index] = q
        self._plant.SetPositions(self._plant_context, positions)
        query = self._scene_graph.get_query_output_port().Eval(self._scene_graph.GetMyContextFromRoot(self._context))
        return min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a, b in self._pairs)

    def segment_clearance(self, q_a: np.ndarray, q_b: np.ndarray, samples: int = 8) -> float:
        """:meth:`clearance` minimised over ``samples`` + 1 points of the joint-space line q_a -> q_b."""
        return min(self.clearance(q_a + s * (q_b - q_a)) for s in np.linspace(0.0, 1.0, samples + 1))


def clear_hover(scene: ApproachScene, q_open: np.ndarray, q_hover: np.ndarray, q_pre: np.ndarray,
                margin: float) -> Tuple[np.ndarray, float]:
    """The hover keyframe (16,) and its clearance (m): ``q_hover`` where both of its segments
    (from ``q_open``, to ``q_pre``) keep the thumb ``margin`` clear; otherwise, of ``q_hover`` and
    the thumb postures ``q_pre + HOVER_OFFSETS`` (within the joint limits;
    the fingers keep ``q_hover``'s joints), the one with the largest clearance."""

    def score(q):
        return min(scene.segment_clearance(q_open, q), scene.segment_clearance(q, q_pre))

    best, best_clearance = q_hover, score(q_hover)
    if best_clearance >= margin:
        return best, best_clearance
    for offset in HOVER_OFFSETS:
        candidate = q_hover.copy()
        candidate[THUMB_JOINTS] = np.clip(q_pre[THUMB_JOINTS] + np.asarray(offset), scene.lower[THUMB_JOINTS],
                                         scene.upper[THUMB_JOINTS])
        clearance = score(candidate)
        if clearance > best_clearance:
            best, best_clearance = candidate, clearance
    return best, best_clearance
