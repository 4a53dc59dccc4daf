"""The state-feedback expert's grasp plan: keyframes for the object where it stands now, and the
squeeze as a joint-space offset from the surface.

For the object resting at ``(x, y, yaw)`` the plan holds the demonstrator's keyframes
(:func:`hybrid_ctrl.scripted.scripted_keyframes`: open, hover, pre-pinch, pinch, lift, power)
and the squeeze in joint space, from two inverse-kinematics solves of the pinch, every tip
sphere *on* the surface (squeeze 0) and the label's ``squeeze`` inside it::

    squeeze_offset = q_pinch(squeeze) - q_pinch(0)            (16,), rad

each solve exact to ``ExpertConfig.squeeze_tolerance`` (the keyframes' own 2 mm box is as large
as a soft label's whole squeeze: the difference of two such solves left a finger anything from
none of it to all of it); ``q_surface`` is ``q_pinch - squeeze_offset``. So a finger that meets
the surface at joints ``q_touch`` (wherever that is) is commanded ``q_touch + squeeze_offset``:
the label's squeeze measured from where contact happened, not from where the plan thought the
surface was. Where the object stands where it was planned for,
a finger touches at ``q_pinch(0)`` and is commanded ``q_pinch(squeeze)``, the label's depth (the
demonstrator's keyframe ``q_pinch`` may fall short of it by its tolerance). The expert passes
its own thumb-axis weight (``ExpertConfig.thumb_axis_weight``: the cost of
:func:`hybrid_ctrl.scripted.thumb_axis_cost`, which the clock demonstrator plans without), and,
given a scene, re-chooses the hover where the thumb's way in would sweep it through the object
(:func:`hybrid_ctrl.expert_clearance.clear_hover`; ``ExpertConfig.hover_clearance``).
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from hybrid_ctrl.scripted import (FINGER_TIPS, PALM_PAD_DEPTH, ScriptedGraspConfig, _kinematic_hand, grip_plan,
                                  pinch_targets, scripted_keyframes, solve_tip_ik, thumb_axis_cost)
from hybrid_ctrl.expert_clearance import ApproachScene, clear_hover
from plant.allegro_figures import NUM_JOINTS
from plant.objects import ObjectSpec

THUMB = 3  # finger index of the thumb (joints 12-15)


def finger_joints(finger: int) -> slice:
    """Joints of finger ``finger`` (0 index, 1 middle, 2 ring, 3 thumb)."""
    return slice(4 * finger, 4 * finger + 4)


@dataclass
class ExpertPlan:
    """Joint targets (16,) of each keyframe for one object pose, and what the phases need.

    ``gripping``: finger indices that close on the object (the plan's fingers and the thumb);
    ``lift_height`` (m): how far the lift raises the pinch; ``pose``: (x, y, yaw deg)."""

    pose: Tuple[float, float, float]
    q_open: np.ndarray
    q_hover: np.ndarray
    q_pre: np.ndarray
    q_pinch: np.ndarray
    q_surface: np.ndarray
    q_lift: np.ndarray
    q_power: np.ndarray
    gripping: Tuple[int, ...]
    lift_height: float
    ik_converged: bool

    @property
    def squeeze_offset(self) -> np.ndarray:
        return self.q_pinch - self.q_surface

    def knots(self):
        """(times, knots) of the clock demonstrator's schedule for this pose (for plots and the start)."""
        return self.q_open, [self.q_open, self.q_open, self.q_hover, self.q_pre, self.q_pinch, self.q_lift,
                             self.q_power]


def make_plan(spec: ObjectSpec, pose: Tuple[float, float, float], hand_height: float,
              config: ScriptedGraspConfig, thumb_axis_weight: float = 0.0,
              squeeze_tolerance: float = 0.0, scene: Optional[ApproachScene] = None,
              hover_clearance: float = 0.0) -> ExpertPlan:
    """The plan for ``spec`` resting at ``pose`` = (x, y, yaw deg) on the desk, its IK solves with
    the thumb-axis cost at ``thumb_axis_weight`` (:func:`hybrid_ctrl.scripted.thumb_axis_cost`).

    ``squeeze_tolerance`` > 0 (m): the squeeze offset is the difference of two solves that place
    every tip within that distance (on the surface, then ``squeeze`` inside it) rather than of the
    keyframes' (2 mm per axis, as much as a soft label's whole squeeze); ``q_surface`` is then
    ``q_pinch`` minus that offset. Where either tight solve fails the keyframes' difference stays.

    ``scene`` and ``hover_clearance`` > 0 (m): where the thumb comes nearer the object than that
    on the way open -> hover -> pre-pinch, the hover is the clearest of a few thumb postures
    (:func:`hybrid_ctrl.expert_clearance.clear_hover`)."""
    x, y, yaw_deg = (float(v) for v in pose)
    p_WO = np.array([x, y, spec.half_height])
    _, knots, ok = scripted_keyframes(spec, p_WO, hand_height, yaw_deg, config, thumb_axis_weight)
    q_open, _, q_hover, q_pre, q_pinch, q_lift, q_power = (np.asarray(k, float) for k in knots)
    grip = grip_plan(spec, config)
    if scene is not None and hover_clearance > 0:
        scene.place((x, y, yaw_deg))
        q_hover, _ = clear_hover(scene, q_open, q_hover, q_pre, hover_clearance)
    plant, _, indexing = _kinematic_hand(hand_height)
    def targets(squeeze: float):  # the pinch's tip targets, each ``squeeze`` inside the surface
        return pinch_targets(spec, p_WO, np.radians(yaw_deg), grip, squeeze,
                             box_pinch_height=config.box_pinch_height, face_margin=config.face_margin,
                             box_thumb_height=config.box_thumb_height, thumb_on_normal=config.thumb_on_normal)

    axis = thumb_axis_cost(spec, config, thumb_axis_weight)
    q_surface, ok_surface = solve_tip_ik(plant, indexing, targets(0.0), q_pinch, thumb_axis=axis)
    if squeeze_tolerance > 0:
        on, ok_on = solve_tip_ik(plant, indexing, targets(0.0), q_surface, squeeze_tolerance, axis)
        inside, ok_inside = solve_tip_ik(plant, indexing, targets(grip.squeeze), on, squeeze_tolerance, axis)
        if ok_on and ok_inside:
            q_surface = q_pinch - (inside - on)
    tips = {tip: f for f, tip in enumerate(FINGER_TIPS.values())}
    gripping = tuple(sorted({tips[name] for name in grip.finger_y} | {THUMB}))
    for f in range(NUM_JOINTS // 4):  # fingers outside the grip keep the pinch's (open) joints
        if f not in gripping:
            q_surface[finger_joints(f)] = q_pinch[finger_joints(f)]
    palm_z = hand_height - PALM_PAD_DEPTH
    lift = max(0.0, palm_z - config.palm_clearance - 2 * spec.half_height)
    return ExpertPlan((x, y, yaw_deg), q_open, q_hover, q_pre, q_pinch, q_surface, q_lift, q_power, gripping,
                      float(lift), bool(ok and ok_surface))
