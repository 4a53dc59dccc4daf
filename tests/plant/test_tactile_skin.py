"""TactileSkin on the real plant: force conservation, shear, sampling and the sensor model."""
import numpy as np
import pytest
from pydrake.geometry import AddCompliantHydroelasticProperties, AddContactMaterial, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (AddMultibodyPlant, CoulombFriction, ExternallyAppliedSpatialForce,
                                     MultibodyPlantConfig)
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.common.value import AbstractValue

from plant.hand_model import MODEL_NAME, HandIndexing, add_hand
from plant.skin_layout import load_layout
from plant.tactile_skin import SkinConfig, TactileSkin, from_taxel_frames, spread_over_taxels

MASS, RADIUS, PUSH_DOWN = 0.05, 0.008, 1.5  # kg, m, N


def _pad_up_scene(contact_model, tangential=0.0, skin_config=None):
    """Hand with its pads facing up (+z), a small sphere resting on a palm patch and pushed
    down with PUSH_DOWN (and sideways with ``tangential``) at its lowest point."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002, contact_model=contact_model,
                             discrete_contact_approximation="sap"), builder)
    hand = add_hand(plant, RigidTransform(RotationMatrix.MakeYRotation(-np.pi / 2), [0, 0, 0.2]),
                    scene_graph=scene_graph)
    ball = plant.AddRigidBody("ball", plant.AddModelInstance("ball"), SpatialInertia.SolidSphereWithMass(MASS, RADIUS))
    props = ProximityProperties()
    AddContactMaterial(dissipation=20.0, point_stiffness=2e3, friction=CoulombFriction(1.0, 1.0), properties=props)
    AddCompliantHydroelasticProperties(0.004, 2e5, props)
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Sphere(RADIUS), "ball", props)
    plant.Finalize()
    layout = load_layout("paper-384")
    skin = builder.AddSystem(TactileSkin(plant, layout, skin_config or SkinConfig(), hand))
    builder.Connect(plant.get_contact_results_output_port(), skin.GetInputPort("contact_results"))
    builder.Connect(plant.get_body_poses_output_port(), skin.GetInputPort("body_poses"))
    force = ExternallyAppliedSpatialForce()
    force.body_index = ball.index()
    force.p_BoBq_B = [0, 0, -RADIUS]
    force.F_Bq_W = SpatialForce(np.zeros(3), [tangential, 0.0, -PUSH_DOWN])
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make([force])))
    builder.Connect(source.get_output_port(), plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    indexing = HandIndexing(plant, hand)
    plant.get_desired_state_input_port(hand).FixValue(plant_context, np.zeros(32))
    patch = np.flatnonzero(layout.patches == "palm_1")
    centre_B = layout.positions[patch].mean(0)
    X_WP = plant.GetBodyByName("palm_link").EvalPoseInWorld(plant_context)
    p = X_WP.multiply(centre_B) + [0.001, 0.0012, RADIUS - 0.0005]
    plant.SetFreeBodyPose(plant_context, ball, RigidTransform(p))
    del indexing
    return simulator, plant, skin, layout, ball


def _settle(simulator, seconds=0.6):
    simulator.AdvanceTo(simulator.get_context().get_time() + seconds)
    context = simulator.get_context()
    return context


BY_FACE = SkinConfig(face_detail_area=0.0)  # every hydroelastic surface split face by face


@pytest.mark.parametrize("contact_model, skin_config", [("point", None), ("hydroelastic_with_fallback", None),
                                                        ("hydroelastic_with_fallback", BY_FACE)])
def test_taxel_forces_sum_to_the_known_press_force(contact_model, skin_config):
    simulator, plant, skin, layout, _ = _pad_up_scene(contact_model, skin_config=skin_config)
    context = _settle(simulator)
    readings = skin.get_output_port(0).Eval(skin.GetMyContextFromRoot(context)).reshape(-1, 3)
    expected = MASS * 9.81 + PUSH_DOWN
    palm = layout.bodies == "palm_link"
    assert readings[palm, 2].sum() == pytest.approx(expected, rel=0.03)
    assert np.abs(readings[~palm]).max() == 0.0
    assert (readings[palm, 2] > 1e-3).sum() >= 4  # spread over neighbouring taxels
    # the vector sum, back in the palm's frame, is the contact force on the palm
    f_B = from_taxel_frames(readings[palm], layout.frames[palm]).sum(0)
    X_WP = plant.GetBodyByName("palm_link").EvalPoseInWorld(plant.GetMyContextFromRoot(context))
    np.testing.assert_allclose(X_WP.rotation().multiply(f_B), [0, 0, -expected], atol=0.03 * expected)


@pytest.mark.parametrize("contact_model, skin_config", [("point", None), ("hydroelastic_with_fallback", None),
                                                        ("hydroelastic_with_fallback", BY_FACE)])
def test_a_tangential_push_shows_up_as_shear_not_normal_force(contact_model, skin_config):
    push = 0.6
    simulator, plant, skin, layout, _ = _pad_up_scene(contact_model, tangential=push, skin_config=skin_config)
    context = _settle(simulator)
    readings = skin.get_output_port(0).Eval(skin.GetMyContextFromRoot(context)).reshape(-1, 3)
    palm = layout.bodies == "palm_link"
    assert readings[palm, 2].sum() == pytest.approx(MASS * 9.81 + PUSH_DOWN, rel=0.03)
    # palm taxel frame: t1 = palm +z (toward the fingers) = world -x with the pads up
    shear_world_x = -readings[palm, 0].sum()
    assert shear_world_x == pytest.approx(push, rel=0.03)
    assert abs(readings[palm, 1].sum()) < 0.03 * push


def test_a_small_patch_as_one_widened_point_reads_like_the_patch_split_by_face():
    simulator, plant, skin, layout, _ = _pad_up_scene("hydroelastic_with_fallback")
    context = _settle(simulator)
    skin_context = skin.GetMyContextFromRoot(context)
    results = skin.GetInputPort("contact_results").Eval(skin_context)
    poses = skin.GetInputPort("body_poses").Eval(skin_context)
    (area,) = [results.hydroelastic_contact_info(i).contact_surface().total_area()
               for i in range(results.num_hydroelastic_contacts())]
    assert 0 < area < SkinConfig().face_detail_area  # the default takes the one-point path here
    by_face = TactileSkin(plant, layout, BY_FACE, plant.GetModelInstanceByName(MODEL_NAME))
    one_point, _, _ = skin.compute(results, poses)
    faces, _, _ = by_face.compute(results, poses)
    np.testing.assert_allclose(one_point.sum(0), faces.sum(0), atol=1e-9)  # same force, same body
    assert np.linalg.norm(one_point - faces) < 0.25 * np.linalg.norm(faces)
    assert (one_point[:, 2] > 1e-3).sum() >= 4  # still spread over neighbouring taxels


def test_readings_are_sampled_at_the_skin_rate():
    simulator, plant, skin, layout, _ = _pad_up_scene("point", skin_config=SkinConfig(rate=50.0))
    simulator.AdvanceTo(0.502)
    first = skin.get_output_port(0).Eval(skin.GetMyContextFromRoot(simulator.get_context())).copy()
    simulator.AdvanceTo(0.518)  # before the next 20 ms sample: held
    held = skin.get_output_port(0).Eval(skin.GetMyContextFromRoot(simulator.get_context()))
    np.testing.assert_array_equal(first, held)


def test_noise_bias_and_saturation_when_enabled():
    config = SkinConfig(noise_std=0.01, bias_std=0.02, saturation=0.05, seed=3)
    simulator, plant, skin, layout, _ = _pad_up_scene("point", skin_config=config)
    context = _settle(simulator)
    values = skin.get_output_port(0).Eval(skin.GetMyContextFromRoot(context))
    assert np.abs(values).max() <= 0.05 + 1e-12
    assert np.count_nonzero(values) > 0.9 * values.size  # noise and bias everywhere


def test_spread_conserves_force_and_reports_unsensed_contacts():
    taxels = np.array([[0.0, 0, 0], [0.0047, 0, 0], [0.0094, 0, 0]])
    points = np.array([[0.002, 0, 0], [0.05, 0, 0]])
    forces = np.array([[0.1, 0.2, -1.0], [0, 0, -0.5]])
    per_taxel, lost = spread_over_taxels(points, forces, taxels, sigma=0.003, cutoff=0.0075)
    np.testing.assert_allclose(per_taxel.sum(0), forces[0])
    assert lost.tolist() == [False, True]
    # a contact reaches only the taxels of its own body
    per_taxel, lost = spread_over_taxels(points[:1], forces[:1], taxels, 0.003, 0.0075,
                                         np.array([1]), np.array([0, 1, 1]))
    assert per_taxel[0].tolist() == [0, 0, 0] and not lost[0]
    np.testing.assert_allclose(per_taxel.sum(0), forces[0])
