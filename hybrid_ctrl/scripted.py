"""The scripted demonstrator: open, pinch the object with the thumb against the fingers, lift it
into the palm and hold it there. Privileged: it reads the object's initial pose, size and
property labels.

Fingertip targets come from Drake's ``InverseKinematics`` on a kinematics-only copy of the
hand: the thumb tip on the wrist side of the object, the index and middle tips on the finger
side, at the object's mid-height where the world x line through each finger meets the
object's cross-section (so a yawed object is met where its faces are), each sphere
``squeeze`` metres inside the surface (the PD error that makes the grip force; chosen from the
labels by :func:`grip_plan`); the lift raises the same pinch until the object's top is
``palm_clearance`` below the palm, the final keyframe ``power_pull`` further (into the palm).

Boxes (yaw up to +-30 degrees) get two more rules, each from a measured failure: the tips
press ``box_pinch_height`` x half-height above the centre (at mid-height a flat box's far face
was out of the index's reach, and a box pinched above its centre hangs below the pinch) and
each ``face_margin`` inside the ends of its face (on the corner a tip slid off and the box
rolled). Two more are available, off by default because they measured worse over the training
boxes: the thumb at its own height (``box_thumb_height``) and opposite the fingers along the
face normal instead of world x (``thumb_on_normal``). A third, off here and on in the
state-feedback expert's plans (``ExpertConfig.thumb_axis_weight``), is an IK cost that points
the thumb's distal link along world +x tilted 20 degrees down on boxes and cylinders
(``thumb_axis_weight`` of :func:`scripted_keyframes`, :func:`thumb_axis_cost`): left free, on
wide objects the link pointed across the hand and its unskinned box edge met the wall before
the tip. The thumb starts tucked high under the palm (``open_thumb``) and comes down through
a waypoint ``thumb_raise`` above its pre-pinch point: from a low open posture it swept across
the desk into the near end of a long yawed box.

Joint targets are interpolated linearly between the keyframes (``open -> thumb waypoint ->
pre-pinch -> pinch -> lift -> final``) and sampled at the control period. Boxes
(``power_wrap_shapes``) end with the gripping fingers (index and middle) wrapped alike, which
squares the box up against the palm: without it the purse at x -9 mm, yaw +18 deg ended tilted 17.6 deg (its thumb
holds with the unskinned side of its distal link and the index loses the face near the palm);
on the mango (an ellipsoid) the wrap cost 3 of 10 trials, so round shapes keep the pinch. The
ring finger stays out of the wrap: wrapping it too pressed the purse 45 % harder (35 against
24 N peak) and, through the safety filter, left the ring taking 20 N of reaction.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Tuple

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from plant import allegro_figures as fig
from plant.hand_model import HandIndexing, add_hand
from plant.objects import ObjectSpec
from plant.station import hand_root_pose

TIP_RADIUS = fig.link("link_3_tip").size[0]
_PALM = fig.link("palm_link")
PALM_PAD_DEPTH = _PALM.origin[0] + _PALM.size[0] / 2  # palm pad surface below the hand root (m)
OPEN_THUMB = (0.9, 1.1, 1.28, 1.6)  # rad, thumb joints 12-15 of the open posture


@dataclass
class ScriptedGraspConfig:
    """Timing and grip depths. A grip presses each tip sphere ``squeeze`` inside the surface;
    the labels pick the depth as a person would: light for soft objects, firmer for heavy and
    slippery ones (which also get the ring finger)."""

    squeeze_hard: float = 0.005  # m
    squeeze_soft: float = 0.0025  # m
    squeeze_heavy_extra: float = 0.0015  # m
    squeeze_soft_heavy_extra: float = 0.005  # m, a heavy soft object gives way: squeeze deeper
    squeeze_slippery_extra: float = 0.001  # m
    approach: float = 0.03  # m, extra opening before the pinch
    palm_clearance: float = 0.003  # m, object top below the palm surface after the lift
    power_pull: float = 0.004  # m, tips pull the object up onto the palm in the power grasp
    power_wrap_shapes: List[str] = field(default_factory=lambda: ["box"])  # these end with the gripping fingers wrapped alike
    ring_for_heavy_or_slippery: bool = False  # add the ring finger for heavy or slippery objects
    thumb_y_offset: float = 0.0  # m, thumb contact beside the fingers' mean
    index_y: float = 0.025  # m, index contact beside the object centre (world y)
    middle_y: float = -0.015  # m
    hover: float = 0.0  # m, tips this far above the object before they descend beside it
    thumb_back: float = 0.0  # m, at t_hover the thumb waits this much farther toward the wrist ...
    thumb_raise: float = 0.04  # m, ... and this much higher than its pre-pinch point (0, 0: no waypoint)
    thumb_support_deg: float = 0.0  # the thumb moves this far under the object's side to lift
    box_pinch_height: float = 0.4  # the fingers meet a box this fraction of its half-height above the centre
    box_thumb_height: float = 0.4  # the thumb meets a box this fraction of its half-height above the centre
    thumb_on_normal: bool = False  # on a yawed box the thumb opposes the fingers along the face normal
    face_margin: float = 0.012  # m, on boxes each tip stays this far inside the ends of the face it presses
    open_thumb: List[float] = field(default_factory=lambda: list(OPEN_THUMB))  # rad, thumb joints 12-15 when open
    # where a thumb-axis cost (thumb_axis_cost; its weight is the caller's, ExpertConfig's for the
    # state-feedback expert, none for the clock demonstrator) points the thumb's distal link: world +x
    # tilted this far down, on these shapes
    thumb_axis_down_deg: float = 20.0
    thumb_axis_shapes: List[str] = field(default_factory=lambda: ["box", "cylinder"])
    t_open: float = 0.5  # s, keyframe times
    t_hover: float = 1.2
    t_pre: float = 1.8
    t_pinch: float = 3.0
    t_lift: float = 6.0
    t_power: float = 7.0
    command_noise: float = 0.0  # rad, std of a disturbance added to the command (hybrid_ctrl.disturbance); 0: none
    command_noise_time: float = 0.3  # s, its correlation time


@dataclass
class GripPlan:
    squeeze: float
    finger_y: Dict[str, float]  # tip frame -> world y offset from the object centre
    thumb_y: float


FINGER_TIPS = {"index": "link_3_tip", "middle": "link_7_tip", "ring": "link_11_tip"}
THUMB_TIP = "link_15_tip"
THUMB_DISTAL = "link_15"  # the thumb's distal link, its tip sphere at the end of its z axis


def grip_plan(spec: ObjectSpec, c: ScriptedGraspConfig) -> GripPlan:
    """Fingers and squeeze from the property labels (heavy/soft/slippery)."""
    light, heavy, hard, soft, grippy, slippery = (bool(v) for v in spec.labels)
    squeeze = (c.squeeze_soft if soft else c.squeeze_hard) + slippery * c.squeeze_slippery_extra \
        + heavy * (c.squeeze_soft_heavy_extra if soft else c.squeeze_heavy_extra)
    half_length = _footprint_half_lengths(spec)[1]
    reach = max(0.0, half_length - 0.008)
    ys = {"index": float(np.clip(c.index_y, -reach, reach)), "middle": float(np.clip(c.middle_y, -reach, reach))}
    if (heavy or slippery) and c.ring_for_heavy_or_slippery:
        ys["ring"] = -min(0.040, reach)
    thumb = float(np.mean(list(ys.values()))) + c.thumb_y_offset
    return GripPlan(squeeze, {FINGER_TIPS[f]: y for f, y in ys.items()}, thumb)


def _footprint_half_lengths(spec: ObjectSpec) -> Tuple[float, float]:
    """Half extents (along body x, body y) of the object's cross-section at mid-height."""
    d = spec.dims
    if spec.shape == "cylinder":
        return d[0], d[1] / 2
    if spec.shape == "box":
        return d[0] / 2, d[1] / 2
    if spec.shape == "sphere":
        return d[0], d[0]
    return d[0], d[1]


def footprint_x_span(spec: ObjectSpec, p_WO: np.ndarray, yaw: float, y: float) -> Tuple[float, float]:
    """Where the world line {y = y, z = mid-height} enters and leaves the object's cross-section
    (a rectangle for boxes and cylinders, an ellipse for ellipsoids and spheres), in world x."""
    a, b = _footprint_half_lengths(spec)
    c, s = np.cos(yaw), np.sin(yaw)
    dy = y - p_WO[1]
    # line: p(t) = (t, dy) relative to the centre, in the object frame: (c t + s dy, -s t + c dy)
    if spec.shape in ("box", "cylinder"):
        lo, hi = -np.inf, np.inf
        for (k, m), half in (((c, s * dy), a), ((-s, c * dy), b)):
            if abs(k) < 1e-9:
                if abs(m) > half:
                    return (p_WO[0], p_WO[0])
                continue
            t1, t2 = sorted(((-half - m) / k, (half - m) / k))
            lo, hi = max(lo, t1), min(hi, t2)
        return (p_WO[0] + lo, p_WO[0] + hi) if hi > lo else (p_WO[0], p_WO[0])
    # ellipse: ((c t + s dy)/a)^2 + ((-s t + c dy)/b)^2 = 1
    A = (c / a) ** 2 + (s / b) ** 2
    B = 2 * (c * s * dy / a ** 2 - s * c * dy / b ** 2)
    C = (s * dy / a) ** 2 + (c * dy / b) ** 2 - 1
    disc = B * B - 4 * A * C
    if disc <= 0:
        return (p_WO[0], p_WO[0])
    r = np.sqrt(disc)
    return (p_WO[0] + (-B - r) / (2 * A), p_WO[0] + (-B + r) / (2 * A))


def open_posture(thumb=OPEN_THUMB) -> np.ndarray:
    """Fingers slightly flexed, thumb rotated under the palm, clear of the desk."""
    q = np.zeros(16)
    for f in range(3):
        q[4 * f + 1: 4 * f + 4] = (0.1, 0.1, 0.1)
    q[12:16] = thumb
    return q


def _kinematic_hand(hand_height: float):
    plant = MultibodyPlant(0.0)
    model = add_hand(plant, hand_root_pose(hand_height))
    plant.Finalize()
    return plant, model, HandIndexing(plant, model)


def box_face_y_range(spec: ObjectSpec, p_WO: np.ndarray, yaw: float, far: bool) -> Tuple[float, float]:
    """World-y extent of the box's vertical face whose outward normal points most along +x
    (``far``: the fingers' face) or -x (the thumb's face), for yaw ``yaw`` (rad).

    Face k has the outward normal at angle theta_k = yaw + k pi/2, its centre h_k from the box's
    centre along that normal and half-length L_k along the face; its ends lie at world y
    ``c_y + h_k sin(theta_k) +- L_k |cos(theta_k)|``."""
    a, b = _footprint_half_lengths(spec)
    faces = [(yaw + k * np.pi / 2, (a, b, a, b)[k], (b, a, b, a)[k]) for k in range(4)]
    theta, h, half = max(faces, key=lambda f: np.cos(f[0]) if far else -np.cos(f[0]))
    centre = p_WO[1] + h * np.sin(theta)
    return centre - half * abs(np.cos(theta)), centre + half * abs(np.cos(theta))


def box_far_face_normal(spec: ObjectSpec, yaw: float) -> Tuple[float, float]:
    """(angle of the fingers' face normal from world +x (rad), distance to the opposite face)."""
    a, b = _footprint_half_lengths(spec)
    faces = [(yaw + k * np.pi / 2, 2 * (a, b, a, b)[k]) for k in range(4)]
    theta, depth = max(faces, key=lambda f: np.cos(f[0]))
    return float(np.arctan2(np.sin(theta), np.cos(theta))), depth


def _clip_inside(y: float, lo: float, hi: float) -> float:
    return float(np.clip(y, lo, hi)) if hi > lo else 0.5 * (lo + hi)


def pinch_targets(spec: ObjectSpec, p_WO: np.ndarray, yaw: float, plan: GripPlan, squeeze: float,
                  raise_by: float = 0.0, thumb_below_deg: float = 0.0, hover: float = 0.0,
                  box_pinch_height: float = 0.0, face_margin: float = 0.0,
                  box_thumb_height: float = 0.0, thumb_on_normal: bool = False) -> Dict[str, np.ndarray]:
    """World positions of the tip sphere centres: thumb on the wrist side, fingers on the
    finger side, at mid-height, each ``squeeze`` inside the surface, raised by ``raise_by``.

    ``thumb_below_deg`` moves the thumb's contact down the object's side by that angle (on
    round shapes along the surface, on boxes down the flat face), so it pushes up and in;
    ``hover`` lifts every tip to that height above the object's top (the approach from above).
    On boxes the fingers press ``box_pinch_height`` x half-height above the centre (they reach
    farther higher up, and a box hangs below its pinch) and the thumb ``box_thumb_height`` x
    half-height (low enough that its distal link clears the top edge of a flat box), each tip ``face_margin`` inside the ends
    of its face (:func:`box_face_y_range`).
    """
    z = p_WO[2] + raise_by + (box_pinch_height * spec.half_height if spec.shape == "box" else 0.0)
    targets = {}
    finger_ys = {tip: p_WO[1] + dy for tip, dy in plan.finger_y.items()}
    thumb_y = p_WO[1] + plan.thumb_y
    if spec.shape == "box" and face_margin > 0:  # keep the tips on the faces they press, off the corners
        lo, hi = box_face_y_range(spec, p_WO, yaw, far=True)
        finger_ys = {tip: _clip_inside(y, lo + face_margin, hi - face_margin) for tip, y in finger_ys.items()}
        lo, hi = box_face_y_range(spec, p_WO, yaw, far=False)
        shift = plan.thumb_y - float(np.mean(list(plan.finger_y.values())))
        if thumb_on_normal:  # opposite the fingers along the face normal, not along world x
            theta, depth = box_far_face_normal(spec, yaw)
            shift -= depth * np.sin(theta)
        thumb_y = _clip_inside(float(np.mean(list(finger_ys.values()))) + shift, lo + face_margin, hi - face_margin)
    for tip, y in finger_ys.items():
        targets[tip] = np.array([footprint_x_span(spec, p_WO, yaw, y)[1] + TIP_RADIUS - squeeze, y, z])
    y = thumb_y
    x_near = footprint_x_span(spec, p_WO, yaw, y)[0]
    a = np.radians(thumb_below_deg)
    if spec.shape == "box":
        dx, dz = TIP_RADIUS - squeeze, spec.half_height * (box_thumb_height - box_pinch_height - np.sin(a))
        targets[THUMB_TIP] = np.array([x_near - dx, y, z + dz])
    else:
        reach = p_WO[0] - x_near + TIP_RADIUS - squeeze  # centre to tip-sphere centre
        vertical = spec.half_height + TIP_RADIUS - squeeze
        targets[THUMB_TIP] = np.array([p_WO[0] - reach * np.cos(a), y, z - vertical * np.sin(a)])
    if hover > 0:
        top = p_WO[2] + spec.half_height + TIP_RADIUS + hover
        for p in targets.values():
            p[2] = top
    return targets


def thumb_axis_direction(down_deg: float) -> np.ndarray:
    """World +x (from the thumb toward the fingers) tilted ``down_deg`` toward -z."""
    down = np.radians(down_deg)
    return np.array([np.cos(down), 0.0, -np.sin(down)])


def solve_tip_ik(plant, indexing, targets: Dict[str, np.ndarray], q_seed: np.ndarray,
                 tolerance: float = 0.002, thumb_axis: Tuple[float, np.ndarray] | None = None) -> Tuple[np.ndarray, bool]:
    """Joint angles placing the named tip frames at ``targets`` (within ``tolerance``; a target
    given as a ``(lower, upper)`` pair of corners is a box instead), nearest ``q_seed``.

    ``thumb_axis`` = (c, d) with c > 0 and the thumb's tip among the targets adds the cost
    c (1 - cos theta), theta the angle between the thumb's distal link (``link_15``'s z axis, base
    to tip) and the world direction ``d`` (:func:`thumb_axis_cost`): the tip then leads the link
    into the surface."""

    ik = InverseKinematics(plant)
    q = ik.q()
    for name, p in targets.items():
        lo, hi = (p[0], p[1]) if isinstance(p, tuple) else (p - tolerance, p + tolerance)
        ik.AddPositionConstraint(plant.GetFrameByName(name), np.zeros(3), plant.world_frame(), lo, hi)
    if thumb_axis is not None and THUMB_TIP in targets:
        ik.AddAngleBetweenVectorsCost(plant.GetFrameByName(THUMB_DISTAL), np.array([0.0, 0.0, 1.0]),
                                      plant.world_frame(), np.asarray(thumb_axis[1], float), thumb_axis[0])
    seed = np.zeros(plant.num_positions())
    seed[indexing.q_index] = q_seed
    ik.prog().AddQuadraticErrorCost(np.eye(len(seed)) * 0.1, seed, q)
    ik.prog().SetInitialGuess(q, seed)
    result = Solve(ik.prog())
    solution = result.GetSolution(q)[indexing.q_index]
    return np.clip(solution, indexing.lower, indexing.upper), bool(result.is_success())


def thumb_axis_cost(spec: ObjectSpec, c: ScriptedGraspConfig, weight: float):
    """The ``thumb_axis`` argument of :func:`solve_tip_ik` for ``spec`` at cost weight ``weight``
    (None: no cost, for a weight of 0 or a shape outside ``c.thumb_axis_shapes``).

    On vertical walls (boxes, cylinders) a distal link pointing across the hand meets the wall
    with the unskinned edge of its box before the tip sphere, and then holds (or pushes) the
    object where the skin cannot feel it."""
    if weight <= 0 or spec.shape not in c.thumb_axis_shapes:
        return None
    return weight, thumb_axis_direction(c.thumb_axis_down_deg)


def scripted_keyframes(spec: ObjectSpec, p_WO: np.ndarray, hand_height: float, yaw_deg: float = 0.0,
                       config: ScriptedGraspConfig | None = None,
                       thumb_axis_weight: float = 0.0) -> Tuple[List[float], List[np.ndarray], bool]:
    """Keyframe times and joint targets: open, pre-pinch, pinch, lift to the palm, power grasp
    (every IK solve with the thumb-axis cost of :func:`thumb_axis_cost` at ``thumb_axis_weight``)."""
    c = config or ScriptedGraspConfig()
    plant, _, indexing = _kinematic_hand(hand_height)
    yaw = np.radians(yaw_deg)
    plan = grip_plan(spec, c)
    q_open = open_posture(c.open_thumb)
    palm_z = hand_height - PALM_PAD_DEPTH
    lift = max(0.0, palm_z - c.palm_clearance - spec.half_height - p_WO[2])
    def targets(*args, **kwargs):
        return pinch_targets(*args, box_pinch_height=c.box_pinch_height, face_margin=c.face_margin,
                             box_thumb_height=c.box_thumb_height, thumb_on_normal=c.thumb_on_normal, **kwargs)

    axis = thumb_axis_cost(spec, c, thumb_axis_weight)
    q_pinch, s1 = solve_tip_ik(plant, indexing, targets(spec, p_WO, yaw, plan, plan.squeeze), q_open, thumb_axis=axis)
    q_pre, s2 = solve_tip_ik(plant, indexing, targets(spec, p_WO, yaw, plan, -c.approach), q_pinch, thumb_axis=axis)
    q_hover = q_pre.copy()
    if c.thumb_back > 0 or c.thumb_raise > 0:  # the thumb swings in behind its pre-pinch point
        waypoint = targets(spec, p_WO, yaw, plan, -c.approach)
        pre = waypoint[THUMB_TIP]  # above and behind the pre-pinch point, never in front of it
        waypoint[THUMB_TIP] = (pre + [-c.thumb_back - 0.005, -0.005, 0.5 * c.thumb_raise],
                               pre + [0.0, 0.005, c.thumb_raise])
        seed = q_pre.copy()
        seed[12:16] = c.open_thumb  # from the tucked side: the IK's local minimum is the right one
        q_hover, _ = solve_tip_ik(plant, indexing, waypoint, seed, tolerance=0.005, thumb_axis=axis)
    elif c.hover > 0:
        q_hover, _ = solve_tip_ik(plant, indexing, targets(spec, p_WO, yaw, plan, -c.approach, hover=c.hover),
                                  q_pre, tolerance=0.01, thumb_axis=axis)
    q_lift, s3 = solve_tip_ik(plant, indexing, targets(spec, p_WO, yaw, plan, plan.squeeze, lift,
                                                       c.thumb_support_deg), q_pinch, thumb_axis=axis)
    q_power, s4 = solve_tip_ik(plant, indexing, targets(
        spec, p_WO, yaw, plan, plan.squeeze, lift + c.palm_clearance + c.power_pull, c.thumb_support_deg), q_lift,
        thumb_axis=axis)
    used = {int(name.split("_")[1]) // 4 for name in plan.finger_y}
    for q in (q_hover, q_pre, q_pinch, q_lift, q_power):  # fingers without a target stay open
        for f in range(3):
            if f not in used:
                q[4 * f: 4 * f + 4] = q_open[4 * f: 4 * f + 4]
    if spec.shape in c.power_wrap_shapes:
        # Power grasp: the gripping fingers take the middle finger's flexion with no abduction,
        # so their tips form a line across the hand that squares the object up against the palm.
        flex = q_power[5:8].copy()
        for f in sorted(used):
            q_power[4 * f] = 0.0
            q_power[4 * f + 1: 4 * f + 4] = flex
    times = [0.0, c.t_open, c.t_hover, c.t_pre, c.t_pinch, c.t_lift, c.t_power]
    return times, [q_open, q_open, q_hover, q_pre, q_pinch, q_lift, q_power], s1 and s2 and s3 and s4


class JointTrajectorySource(LeafSystem):
    """Joint targets from a piecewise-linear trajectory, sampled at the control period
    (discrete state, so the command is a zero-order hold like a real controller's)."""

    def __init__(self, times, knots, period: float):
        super().__init__()
        self._trajectory = PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots))
        self._state = self.DeclareDiscreteState(np.asarray(knots[0], float))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("joint_targets", BasicVector(16), self._output, {self.xd_ticket()})

    def _update(self, context, state):
        t = min(context.get_time(), self._trajectory.end_time())
        state.get_mutable_vector().SetFromVector(self._trajectory.value(t).ravel())

    def _output(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().value())
