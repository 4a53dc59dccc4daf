"""The demonstrator's box placement rules: faces, margins and the thumb on the face normal."""
import numpy as np
import pytest

from hybrid_ctrl.scripted import (THUMB_TIP, ScriptedGraspConfig, box_face_y_range, box_far_face_normal, grip_plan,
                                  open_posture, pinch_targets)
from plant.objects import load_catalog


@pytest.fixture(scope="module")
def purse():
    return load_catalog().get("purse")  # box 60 x 100 x 30 mm


def _corners(spec, centre, yaw):
    a, b = spec.dims[0] / 2, spec.dims[1] / 2
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[a, b], [a, -b], [-a, b], [-a, -b]])
    return centre[:2] + local @ np.array([[c, s], [-s, c]])


@pytest.mark.parametrize("yaw_deg", [-30.0, -12.0, 0.0, 17.0, 30.0])
def test_face_ranges_are_the_ends_of_the_far_and_near_faces(purse, yaw_deg):
    centre = np.array([0.1, 0.004, purse.half_height])
    yaw = np.radians(yaw_deg)
    corners = _corners(purse, centre, yaw)
    far = corners[np.argsort(corners[:, 0])[-2:]]  # the two corners farthest along +x
    near = corners[np.argsort(corners[:, 0])[:2]]
    np.testing.assert_allclose(box_face_y_range(purse, centre, yaw, far=True), np.sort(far[:, 1]), atol=1e-12)
    np.testing.assert_allclose(box_face_y_range(purse, centre, yaw, far=False), np.sort(near[:, 1]), atol=1e-12)
    theta, depth = box_far_face_normal(purse, yaw)
    assert theta == pytest.approx(yaw) and depth == pytest.approx(purse.dims[0])


@pytest.mark.parametrize("yaw_deg", [-28.0, 18.0])
def test_tips_stay_on_their_faces_and_the_thumb_opposes_the_fingers_along_the_normal(purse, yaw_deg):
    config = ScriptedGraspConfig()
    centre = np.array([0.09, 0.005, purse.half_height])
    yaw = np.radians(yaw_deg)
    plan = grip_plan(purse, config)
    targets = pinch_targets(purse, centre, yaw, plan, plan.squeeze, box_pinch_height=config.box_pinch_height,
                            face_margin=config.face_margin, box_thumb_height=config.box_thumb_height,
                            thumb_on_normal=True)
    lo, hi = box_face_y_range(purse, centre, yaw, far=True)
    fingers = [p for tip, p in targets.items() if tip != THUMB_TIP]
    for p in fingers:
        assert lo + config.face_margin - 1e-12 <= p[1] <= hi - config.face_margin + 1e-12
        assert p[2] == pytest.approx(centre[2] + config.box_pinch_height * purse.half_height)
    thumb = targets[THUMB_TIP]
    assert thumb[2] == pytest.approx(centre[2] + config.box_thumb_height * purse.half_height)
    # the line from the thumb to the fingers' centroid runs along the face normal (yaw)
    mean_y = np.mean([p[1] for p in fingers])
    assert mean_y - thumb[1] == pytest.approx(purse.dims[0] * np.sin(yaw), abs=1e-9)
    # and without the rule the thumb sits straight across in world x
    plain = pinch_targets(purse, centre, yaw, plan, plan.squeeze, face_margin=config.face_margin)
    assert plain[THUMB_TIP][1] == pytest.approx(np.mean([p[1] for t, p in plain.items() if t != THUMB_TIP]))


def test_boxes_end_wrapped_and_round_shapes_keep_the_pinch(purse):
    from hybrid_ctrl.scripted import scripted_keyframes

    catalog = load_catalog()
    mango = catalog.get("mango_replica")
    _, box_knots, _ = scripted_keyframes(purse, np.array([0.09, 0.005, purse.half_height]), 0.13, 18.0)
    final = box_knots[-1]
    for f in range(2):  # index and middle (the grip): no abduction, the middle finger's flexion
        assert final[4 * f] == 0.0
        np.testing.assert_allclose(final[4 * f + 1: 4 * f + 4], final[5:8])
    np.testing.assert_allclose(final[8:12], open_posture()[8:12])  # the ring stays out of it
    _, round_knots, _ = scripted_keyframes(mango, np.array([0.10, 0.0, mango.half_height]), 0.13, 0.0)
    assert not np.allclose(round_knots[-1][8:12], round_knots[-1][4:8])  # the ring stays open
    off = ScriptedGraspConfig(power_wrap_shapes=[])
    _, plain, _ = scripted_keyframes(purse, np.array([0.09, 0.005, purse.half_height]), 0.13, 18.0, off)
    assert not np.allclose(plain[-1][0:4], final[0:4])


def _distal_axis_and_tip(q, hand_height=0.13):
    """World z axis of the thumb's distal link and its tip position at joints ``q``."""
    from hybrid_ctrl.scripted import THUMB_DISTAL, _kinematic_hand

    plant, _, indexing = _kinematic_hand(hand_height)
    context = plant.CreateDefaultContext()
    full = np.zeros(plant.num_positions())
    full[indexing.q_index] = q
    plant.SetPositions(context, full)
    axis = plant.GetFrameByName(THUMB_DISTAL).CalcPoseInWorld(context).rotation().matrix()[:, 2]
    return axis, plant.GetFrameByName(THUMB_TIP).CalcPoseInWorld(context).translation()


def test_the_thumb_axis_cost_points_the_distal_link_into_the_wall_and_keeps_the_tips(purse):
    """On a wide yawed box the cost turns the thumb's distal link toward world +x (tilted down)
    while every tip still meets its pinch target within the IK's box."""
    from hybrid_ctrl.scripted import scripted_keyframes, thumb_axis_direction

    centre = np.array([0.092, 0.004, purse.half_height])
    config = ScriptedGraspConfig()
    _, k0, _ = scripted_keyframes(purse, centre, 0.13, -25.0, config)
    _, k1, _ = scripted_keyframes(purse, centre, 0.13, -25.0, config, thumb_axis_weight=1.0)
    direction = thumb_axis_direction(config.thumb_axis_down_deg)
    plan = grip_plan(purse, config)
    target = pinch_targets(purse, centre, np.radians(-25.0), plan, plan.squeeze, box_pinch_height=config.box_pinch_height,
                           face_margin=config.face_margin, box_thumb_height=config.box_thumb_height)[THUMB_TIP]
    angles = []
    for knots in (k0, k1):
        axis, tip = _distal_axis_and_tip(knots[4])  # the pinch
        angles.append(np.degrees(np.arccos(np.clip(axis @ direction, -1.0, 1.0))))
        assert np.all(np.abs(tip - target) <= 0.002 + 1e-4)
    assert angles[1] < angles[0] - 5.0, angles


def test_the_thumb_axis_cost_is_off_for_the_clock_demonstrator_and_on_round_shapes(purse):
    from hybrid_ctrl.expert import ExpertConfig
    from hybrid_ctrl.scripted import thumb_axis_cost

    mango = load_catalog().get("mango_replica")  # an ellipsoid
    assert thumb_axis_cost(purse, ScriptedGraspConfig(), 0.0) is None  # the clock's keyframes are unchanged
    assert thumb_axis_cost(mango, ScriptedGraspConfig(), 1.0) is None
    weight, direction = thumb_axis_cost(purse, ScriptedGraspConfig(), ExpertConfig().thumb_axis_weight)
    assert weight == ExpertConfig().thumb_axis_weight > 0 and np.linalg.norm(direction) == pytest.approx(1.0)
