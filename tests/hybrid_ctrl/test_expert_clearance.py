"""The thumb's clearance along the expert's approach: real Drake geometry, and a hover that keeps
the thumb out of a wide box whose near face stands close to the wrist."""
import numpy as np

from hybrid_ctrl.expert import ExpertConfig
from hybrid_ctrl.expert_clearance import ApproachScene, clear_hover
from hybrid_ctrl.expert_plan import make_plan
from hybrid_ctrl.scripted import ScriptedGraspConfig
from plant.objects import ObjectSpec

HAND_HEIGHT = 0.13
C = ExpertConfig()
# a wide heavy hard slippery box turned 25 degrees, its near face close to the wrist: the thumb
# cannot back away from it in the pre-pinch (a class-family draw the expert failed to lift)
WIDE_BOX = ObjectSpec("wide_box", "train", (0, 1, 1, 0, 0, 1), "box", (0.0633, 0.1104, 0.0593), 0.109, 0.36,
                      1.4e7, 6.9e4)
POSE = (0.0902, -0.0023, -25.05)


def _path_clearance(scene, plan):
    return min(scene.segment_clearance(plan.q_open, plan.q_hover), scene.segment_clearance(plan.q_hover, plan.q_pre))


def test_clearance_is_the_signed_distance_to_the_object():
    scene = ApproachScene(WIDE_BOX, HAND_HEIGHT)
    plan = make_plan(WIDE_BOX, POSE, HAND_HEIGHT, ScriptedGraspConfig(), C.thumb_axis_weight, C.squeeze_tolerance)
    scene.place(POSE)
    assert scene.clearance(plan.q_pinch) < -0.002  # the pinch presses the thumb's tip into the face
    scene.place((0.35, 0.0, 0.0))  # the object far from the hand: the desk is the nearest
    assert scene.clearance(plan.q_pinch) > 0.01


def test_the_hover_is_chosen_so_the_thumb_clears_the_box_on_its_way_in():
    scene = ApproachScene(WIDE_BOX, HAND_HEIGHT)
    args = (WIDE_BOX, POSE, HAND_HEIGHT, ScriptedGraspConfig(), C.thumb_axis_weight, C.squeeze_tolerance)
    keyframes = make_plan(*args)
    cleared = make_plan(*args, scene=scene, hover_clearance=0.002)
    scene.place(POSE)
    assert _path_clearance(scene, keyframes) < 0  # the keyframes' hover sweeps the thumb through the edge
    assert _path_clearance(scene, cleared) >= 0.002
    assert np.array_equal(cleared.q_hover[:12], keyframes.q_hover[:12])  # only the thumb's hover changes
    assert np.array_equal(cleared.q_pre, keyframes.q_pre) and np.array_equal(cleared.q_pinch, keyframes.q_pinch)


def test_a_clear_hover_is_kept():
    scene = ApproachScene(WIDE_BOX, HAND_HEIGHT)
    far = (0.12, 0.0, 0.0)  # square to the hand, farther out: the keyframes' approach is clear
    plan = make_plan(WIDE_BOX, far, HAND_HEIGHT, ScriptedGraspConfig(), C.thumb_axis_weight, C.squeeze_tolerance)
    scene.place(far)
    hover, clearance = clear_hover(scene, plan.q_open, plan.q_hover, plan.q_pre, 0.002)
    assert clearance >= 0.002 and np.array_equal(hover, plan.q_hover)
