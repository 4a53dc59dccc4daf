"""Signed distances from points on the hand to the hand's collision geometry (Drake queries)."""

from __future__ import annotations

from typing import Tuple

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from plant.hand_model import add_hand


def _hand_scene():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_hand(plant, scene_graph=scene_graph)
    plant.Finalize()
    diagram = builder.Build()
    return diagram, plant, scene_graph


def signed_distances_on_hand(layout) -> Tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """For each taxel at the straight posture: signed distance to its own body's geometry,
    that geometry's outward gradient (in the body frame), and the smallest signed distance to
    any other body's geometry (with that body's name)."""
    diagram, plant, scene_graph = _hand_scene()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    n = layout.num_taxels
    own = np.full(n, np.inf)
    grad = np.zeros((n, 3))
    other = np.full(n, np.inf)
    other_name = [""] * n
    poses = {}
    for k, taxel in enumerate(layout.taxels):
        if taxel.body not in poses:
            poses[taxel.body] = plant.GetBodyByName(taxel.body).EvalPoseInWorld(plant_context)
        X_WB = poses[taxel.body]
        p_W = X_WB.multiply(np.array(taxel.position))
        for result in query.ComputeSignedDistanceToPoint(p_W, np.inf):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(result.id_G)).name()
            if body == taxel.body:
                if abs(result.distance) < abs(own[k]):
                    own[k] = result.distance
                    grad[k] = X_WB.rotation().inverse().multiply(np.array(result.grad_W))
            elif result.distance < other[k]:
                other[k], other_name[k] = result.distance, body
    return own, grad, other, other_name
