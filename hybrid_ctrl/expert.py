"""The privileged expert: a grasp controller that answers from the state, not the clock.

:class:`StateExpert` reads what the simulator knows (the object's pose and velocity, the skin's
normal force per finger, the measured joints and speeds) and decides its phase from events,
with hysteresis (a phase only moves forward, except that a dropped object restarts the
approach):

======  ===================================================================================
phase   command, and the event that ends it
======  ===================================================================================
open    the open posture; ends when the joints are there and the object rests (< 2 cm/s)
hover   open -> hover (the thumb's waypoint); ends when the joints' progress ``s`` >= 0.97,
        or when they have stopped short (speed < ``stall_speed`` for ``stall_ticks`` with the
        command at the lead bound or the segment's end: a joint limit, the object in the way)
pre     hover -> pre-pinch; ends likewise
close   per gripping finger, pre-pinch -> pinch until the finger *touches* (its skin normal
        total > ``touch_force``), is blocked (speed < ``stall_speed`` for ``stall_ticks`` with
        its command at the lead bound or the segment's end)
        or arrives; from then ``q_touch + squeeze_offset`` (:mod:`hybrid_ctrl.expert_plan`).
        Ends when every gripping finger is latched and their joints have settled
lift    squeeze -> squeeze + (q_lift - q_pinch); ends when ``s`` >= 0.97 and the object is
        off the desk
power   -> + (q_power - q_lift), the pull into the palm; ends when ``s`` >= 0.97
hold    the final command
======  ===================================================================================

Any gripping finger touching promotes an approach phase to ``close``; the object off the desk
by more than ``lifted_height`` with two gripping fingers on it promotes an earlier phase to a
*carried* ``lift``: the gripping fingers squeezed from where they are, the others held where
they are, and every gripping tip moved up through the tip Jacobians
(:meth:`hybrid_ctrl.expert_tilt.TiltCorrector.increment`, ``carry_gain`` of the object's gap
to the palm a tick, at most ``carry_step``) until the gap is under ``carry_gap``; then ``hold``.

**Taking over.** With its optional ``driving`` input connected (a takeover switch's
``driver``, or 0 for good when it only labels another controller's states), the expert watches
until the input turns 1 and then takes its phase from the state, not from what it watched (its
memory followed a hand that did not obey it). While it watches, a hand farther than
``watch_gap`` from its command on any joint does the same, so the label of a learner's state
is the answer of an expert that starts from that state, not of a memory that ran ahead: an object
off the desk is held with the other controller's last command (its optional ``handover``
input; the joints when unconnected), never loosened, and carried as above; otherwise any
gripping finger on the object gives ``close`` with the touching fingers latched where they are,
else the approach phase whose segment passes nearest the joints (:func:`nearest_approach`),
its segment starting at the joints. The tilt feedback acts only while two gripping fingers
touch: one tip cannot turn an object back. After the pinch, the
object back on the desk with no finger on it for ``drop_ticks`` re-plans and restarts at
``pre``. While no finger has touched, the plan (:func:`hybrid_ctrl.expert_plan.make_plan`) is
re-made whenever the object has moved more than ``replan_distance`` / ``replan_angle``.

**Motion within a phase** follows the straight joint-space segment ``base + f Delta`` of the
phase (``Delta`` the plan's keyframe difference, ``base`` where the segment starts). The
joints' progress along it is their projection, ``s = <q - ref, Delta> / |Delta|^2``; the
command's fraction advances at the demonstrator's pace but never leads the joints by more than
``max_lead`` rad along ``Delta``::

    f <- min(f + dt / T,  s + max_lead / |Delta|,  1)

with ``T`` the demonstrator's duration of that phase (``ScriptedGraspConfig.t_*``) and ``f``
set to ``s`` when a phase is entered. A hand that follows moves at the demonstrator's pace; a
blocked or lagging one is never commanded far ahead of where it is. The command is a function
of the state and the expert's memory (phase, ``f``, ``ref``, ``base``, the touch joints),
never of the clock.

**Feedback on a held object.** From the lift on, with the object off the desk, a correction
in the memory is added to the command (and taken off the joints before their progress is
measured): the tilt feedback (:mod:`hybrid_ctrl.expert_tilt`, ``tilt_gain`` of its joint
step each tick; with ``turn_yaw`` it also turns a cylinder's axis back onto world y about the
vertical), a regrip, ``regrip_step`` more of
the label's squeeze ``squeeze_offset`` on the gripping fingers each time the object has sagged
``slip_drop`` below the highest it has been held (at most ``regrips`` times), and the force
ceiling: told its class's limits (``force_limits``, the safety filter's row), a gripping finger
pressing over ``force_ceiling`` of the finger limit, or a hand over that share of the total,
backs off along its squeeze (:meth:`StateExpert._correct`); each joint's
total is bounded by ``tilt_limit`` (``tilt_soft_limit`` on a soft object, whose surface the tips
shear rather than turn once the correction grows).

**The label** (output ``label``) is the expert's answer for the visited state: with
``label_horizon`` = 0 (the default) its command; with ``label_horizon`` = H > 0 the command H
seconds ahead along the expert's own answer, ``f + H / T``, running on into the next phase's
segment past the end (an approximation: it does not foresee a touch or a settle). Either way it
is computed from the state and the expert's memory, so a demonstration's target and a DAgger
label of the same state are the same number, and the preprocessing shifts neither
(``target_ahead``).
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from hybrid_ctrl.expert_clearance import ApproachScene
from hybrid_ctrl.expert_plan import ExpertPlan, finger_joints, make_plan
from hybrid_ctrl.expert_tilt import TiltCorrector
from hybrid_ctrl.scripted import ScriptedGraspConfig
from hybrid_ctrl.success import PALM_PAD_DEPTH, vertical_half_extent
from plant.allegro_figures import FINGERS, NUM_JOINTS
from plant.objects import ObjectSpec

OBJECT_STATE_SIZE = 13  # [qw qx qy qz x y z, w, v]
PHASES = ("open", "hover", "pre", "close", "lift", "power", "hold")
OPEN, HOVER, PRE, CLOSE, LIFT, POWER, HOLD = range(len(PHASES))
NUM_FINGERS = len(FINGERS)
ARRIVED = 0.97  # segment progress that counts as arrival


def desk_pose(object_state: np.ndarray) -> Tuple[float, float, float]:
    """(x, y, yaw deg) of an object state ``[qw qx qy qz x y z, ...]``."""
    q = np.asarray(object_state[:4], float)
    yaw = RollPitchYaw(Quaternion(q / np.linalg.norm(q))).yaw_angle()
    return float(object_state[4]), float(object_state[5]), float(np.degrees(yaw))


@dataclass
class ExpertConfig:
    """Thresholds of :class:`StateExpert` (see the module docstring)."""

    max_lead: float = 0.08  # rad along a segment: the most the command leads the joints' progress
    # s, the label is the command this far ahead along the expert's own answer: the preprocessing's
    # 10-step shift of a 17 s demonstration resampled to 330 steps (docs/policy.md)
    label_horizon: float = 0.5
    touch_force: float = 0.3  # N, skin normal total on a finger that counts as touch
    stall_speed: float = 0.05  # rad/s, a finger slower than this ...
    stall_ticks: int = 15  # ... for this many ticks with its command at the lead bound or the end is blocked
    settle_speed: float = 0.25  # rad/s, gripping joints slower than this have settled ...
    settle_ticks: int = 5  # ... for this many ticks before the lift
    rest_speed: float = 0.02  # m/s, the object rests below this speed
    lifted_height: float = 0.003  # m above its resting height: off the desk
    drop_ticks: int = 20  # object down and untouched this long after the pinch: start again
    replan_distance: float = 0.003  # m
    replan_angle: float = 3.0  # deg
    missed_lift: float = 0.015  # m the lift's command has risen with the object still on the desk: a missed lift
    tilt_gain: float = 0.05  # per tick, share of the tilt feedback's joint step taken (0: none)
    tilt_limit: float = 0.3  # rad, the most the feedback on a held object (tilt and regrip) moves any joint
    tilt_soft_limit: float = 0.1  # rad, the same on a soft object
    carry_gap: float = 0.008  # m: a grasp taken over in the air is carried until the palm is this near ...
    carry_gain: float = 0.05  # ... rising this share of the remaining gap each tick ...
    carry_step: float = 0.0005  # ... and at most this far (m) a tick
    carry_limit: float = 0.8  # rad, the most the carry (with the tilt feedback) moves any joint
    slip_drop: float = 0.002  # m below the highest it has been held: the object is slipping ...
    regrip_step: float = 0.25  # ... squeeze this share of the label's squeeze more
    regrips: int = 4  # at most this many times
    # rad: watching (``driving`` 0) a hand farther than this from the expert's command on any joint,
    # the expert takes its memory from the state, as when it takes over (0: its memory runs on)
    watch_gap: float = 0.15
    # the weight of the IK cost pointing the thumb's distal link into the wall it presses in the
    # expert's plans (hybrid_ctrl.scripted.thumb_axis_cost; the clock demonstrator plans without; 0: none)
    thumb_axis_weight: float = 1.0
    # the tilt feedback also turns a held cylinder's axis back about the vertical (its yaw, an
    # error the success metric counts; hybrid_ctrl.expert_tilt.tilt_rotation)
    turn_yaw: bool = True
    # m: the plan's squeeze offset from two IK solves this exact (expert_plan.make_plan; 0: the keyframes')
    squeeze_tolerance: float = 0.0005
    # share of the class's force limits (its finger_max and total_max) the expert holds a lifted
    # object under: a gripping finger over it backs off along its squeeze (0: no ceiling)
    force_ceiling: float = 0.85
    ceiling_gain: float = 0.05  # per tick, share of the squeeze backed off per unit of relative overshoot
    # m: the thumb's least clearance from the object on the way open -> hover -> pre-pinch, under
    # which the plan's hover is the clearest of a few thumb postures (hybrid_ctrl.expert_clearance; 0: off)
    hover_clearance: float = 0.002


def segment_times(c: ScriptedGraspConfig) -> np.ndarray:
    """The demonstrator's duration of each phase's motion, indexed by phase (s)."""
    return np.array([c.t_open, c.t_hover - c.t_open, c.t_pre - c.t_hover, c.t_pinch - c.t_pre,
                     c.t_lift - c.t_pinch, c.t_power - c.t_lift, 1.0])


def keyframe_deltas(plan: ExpertPlan) -> np.ndarray:
    """(7, 16): the segment ``Delta`` of each phase (zero for open and hold)."""
    k = [plan.q_open, plan.q_open, plan.q_hover, plan.q_pre, plan.q_pinch, plan.q_lift, plan.q_power]
    deltas = np.zeros((len(PHASES), NUM_JOINTS))
    for p in range(HOVER, HOLD):
        deltas[p] = k[p + 1] - k[p]
    return deltas


def progress(q: np.ndarray, ref: np.ndarray, delta: np.ndarray) -> float:
    """``s = <q - ref, delta> / |delta|^2`` (1 for a zero segment)."""
    norm2 = float(delta @ delta)
    return 1.0 if norm2 < 1e-12 else float((q - ref) @ delta) / norm2


def nearest_approach(q: np.ndarray, plan: ExpertPlan) -> int:
    """The approach phase (hover, pre or close) whose joint-space segment (open -> hover,
    hover -> pre-pinch, pre-pinch -> pinch) passes nearest ``q``: the distance to
    ``a + clip(s, 0, 1) (b - a)`` with ``s = progress(q, a, b - a)``; a tie goes to the later phase."""
    best, best_distance = HOVER, np.inf
    for phase, a, b in ((HOVER, plan.q_open, plan.q_hover), (PRE, plan.q_hover, plan.q_pre),
                        (CLOSE, plan.q_pre, plan.q_pinch)):
        s = float(np.clip(progress(q, a, b - a), 0.0, 1.0))
        distance = float(np.linalg.norm(q - a - s * (b - a)))
        if distance <= best_distance + 1e-12:
            best, best_distance = phase, distance
    return best


GRASP_MEMORY = ("latched", "was_lifted", "correction", "regrips", "held_height", "carry")


def _forget_grasp(m) -> None:
    """Clear the memory of a grasp (:data:`GRASP_MEMORY`): after a drop, or when taking over."""
    for name in GRASP_MEMORY:
        m[name][:] = 0


class StateExpert(LeafSystem):
    """Inputs ``object.state`` (13), ``hand.state`` (32: q then v), ``hand.tactile`` (3N) and,
    optionally, ``driving`` (1: whether its command drives the hand; unconnected, it does) and
    ``handover`` (16: the command of the controller it takes over from);
    outputs ``joint_targets`` (16, rad), ``label`` (16, rad: the command ``label_horizon`` ahead),
    ``phase`` (1: index into :data:`PHASES`) and ``replans`` (1: plans made).

    ``spec``: the object as the expert is told about it (its labels pick the squeeze);
    ``fingers``: the skin layout's finger name per taxel (``SkinLayout.fingers``);
    ``force_limits``: (finger_max, total_max) N of the object's class (the safety filter's row),
    under ``force_ceiling`` of which it holds a lifted object (None: no ceiling)."""

    def __init__(self, spec: ObjectSpec, hand_height: float, scripted: ScriptedGraspConfig, period: float,
                 fingers: np.ndarray, config: Optional[ExpertConfig] = None,
                 force_limits: Optional[Tuple[float, float]] = None):
        super().__init__()
        self._limits = None if force_limits is None else tuple(float(v) for v in force_limits)
        self._spec, self._hand_height, self._scripted = spec, hand_height, scripted
        self._c = config or ExpertConfig()
        self._period = float(period)
        self._times = segment_times(scripted)
        names = np.asarray(fingers)
        self._finger_of_taxel = [np.flatnonzero(names == f) for f in FINGERS]
        self._object = self.DeclareVectorInputPort("object.state", OBJECT_STATE_SIZE)
        self._hand = self.DeclareVectorInputPort("hand.state", 2 * NUM_JOINTS)
        self._tactile = self.DeclareVectorInputPort("hand.tactile", 3 * len(names))
        self._driving = self.DeclareVectorInputPort("driving", 1)  # optional: unconnected, it always drives
        self._handover = self.DeclareVectorInputPort("handover", NUM_JOINTS)  # optional: the other driver's command
        # memory: phase, replans, segment base and ref, touch latch and joints, dwell counters
        self._x = {name: self.DeclareDiscreteState(np.zeros(size)) for name, size in (
            ("command", NUM_JOINTS), ("label", NUM_JOINTS), ("phase", 1), ("replans", 1),
            ("base", NUM_JOINTS), ("ref", NUM_JOINTS), ("latched", NUM_FINGERS), ("q_touch", NUM_JOINTS),
            ("stall", NUM_FINGERS), ("settle", 1), ("drop", 1), ("frac", NUM_FINGERS), ("was_lifted", 1),
            ("plan_pose", 3), ("correction", NUM_JOINTS), ("regrips", 1), ("held_height", 1), ("driving", 1),
            ("carry", 1))}
        self._tilt = TiltCorrector(hand_height)
        self._scene = None  # the thumb-clearance scene, built at the first plan that needs it
        self._plans = {}  # pose -> plan: a plan is a function of the pose, memoised (the state holds the pose)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        for name, size in (("joint_targets", NUM_JOINTS), ("label", NUM_JOINTS), ("phase", 1), ("replans", 1)):
            index = self._x["command" if name == "joint_targets" else name]
            self.DeclareVectorOutputPort(name, BasicVector(size),
                                         lambda c, o, i=index: o.SetFromVector(c.get_discrete_state(i).value()),
                                         {self.xd_ticket()})

    # -- plan ------------------------------------------------------------------------------
    def plan(self, pose: Tuple[float, float, float]) -> ExpertPlan:
        """The grasp plan for the object resting at ``pose`` = (x, y, yaw deg) (memoised)."""
        key = tuple(float(v) for v in pose)
        if key not in self._plans:
            if len(self._plans) > 256:
                self._plans.clear()
            if self._c.hover_clearance > 0 and self._scene is None:
                self._scene = ApproachScene(self._spec, self._hand_height)
            self._plans[key] = make_plan(self._spec, key, self._hand_height, self._scripted,
                                         self._c.thumb_axis_weight, self._c.squeeze_tolerance, self._scene,
                                         self._c.hover_clearance)
        return self._plans[key]

    def _moved(self, plan: Optional[ExpertPlan], pose) -> bool:
        if plan is None:
            return True
        old = plan.pose
        turn = abs((pose[2] - old[2] + 180.0) % 360.0 - 180.0)
        return float(np.hypot(pose[0] - old[0], pose[1] - old[1])) > self._c.replan_distance \
            or turn > self._c.replan_angle

    # -- the tick --------------------------------------------------------------------------
    def _update(self, context, state):
        m = {name: context.get_discrete_state(i).value().copy() for name, i in self._x.items()}
        plan = self.plan(m["plan_pose"]) if m["replans"][0] > 0 else None
        obj = self._object.Eval(context)
        hand = self._hand.Eval(context)
        q, v = hand[:NUM_JOINTS], hand[NUM_JOINTS:]
        if not (np.all(np.isfinite(obj)) and np.all(np.isfinite(hand))):
            return  # keep the last command (a fault never releases a grasp)
        tactile = np.asarray(self._tactile.Eval(context)).reshape(-1, 3)[:, 2]
        forces = np.array([tactile[idx].sum() for idx in self._finger_of_taxel])
        touch = forces > self._c.touch_force
        pose = desk_pose(obj)
        lifted = obj[6] - self._spec.half_height > self._c.lifted_height
        resting = float(np.linalg.norm(obj[10:13])) < self._c.rest_speed
        phase = int(m["phase"][0])
        driving = not self._driving.HasValue(context) or float(self._driving.Eval(context)[0]) > 0.5
        resume = driving and m["driving"][0] == 0 and m["replans"][0] > 0
        # watching a hand that does not follow its memory (a learner's, in DAgger): start from the state
        strayed = (not driving and m["replans"][0] > 0 and self._c.watch_gap > 0
                   and float(np.max(np.abs(q - m["command"]))) > self._c.watch_gap)
        m["driving"][0] = float(driving)
        replan = (plan is None or (phase <= CLOSE and not m["latched"].any() and not lifted
                                   and self._moved(plan, pose)))
        if replan:
            plan = self.plan(pose)
            m["plan_pose"][:] = plan.pose
            m["replans"][0] += 1
            if phase in (HOVER, PRE, CLOSE):  # the segment re-aims from where the command is
                m["base"][:] = m["ref"][:] = m["command"]
        deltas = keyframe_deltas(plan)
        grip = list(plan.gripping)
        height = float(obj[6]) - self._spec.half_height
        if resume or strayed:  # the watched controller's hand is where it is, not where the memory is
            handover = np.asarray(self._handover.Eval(context)) if self._handover.HasValue(context) else q
            phase = self._resume(m, plan, q, touch, deltas, grip, handover, height > self._c.lifted_height)
        phase = self._events(phase, m, plan, deltas, q, v, touch, height, resting, grip, obj)
        if phase >= LIFT and height > self._c.lifted_height:
            self._correct(m, plan, q, obj, height, grip, int(touch[grip].sum()),
                          forces, float(tactile.sum()))
        command, label = self._command(phase, m, plan, deltas, q - m["correction"], v, touch, grip)
        if phase >= LIFT:
            command, label = command + m["correction"], label + m["correction"]
        m["phase"][0], m["command"][:], m["label"][:] = phase, command, label
        for name, i in self._x.items():
            state.get_mutable_vector(i).SetFromVector(m[name])

    def _correct(self, m, plan: ExpertPlan, q: np.ndarray, obj: np.ndarray, height: float, grip, holding: int,
                 forces: np.ndarray, total: float) -> None:
        """Feedback on a held object, added to the memory's ``correction``: the tilt feedback
        (:mod:`hybrid_ctrl.expert_tilt`), the regrip, one more
        ``regrip_step`` of the label's squeeze each time the object has sagged ``slip_drop``
        below the highest it has been held (at most ``regrips`` times), and the force ceiling:
        with ``force_limits`` (U, T), ``r = force_ceiling``, finger ``f``'s skin total
        ``forces[f]`` = ``F_f`` and the hand's ``total`` = ``F``, each gripping finger backs off
        along its squeeze ``o_f`` by its relative overshoot ``e_f``::

            e_f = max(0, F_f - r U) / U + max(0, F - r T) / T
            dq_f = -ceiling_gain * min(1, e_f) * o_f"""
        c = self._c
        rise = 0.0
        if m["carry"][0]:  # carry the object up toward the palm: the tips move it up, at most carry_step a tick
            rise = float(np.clip(c.carry_gain * (self._palm_gap(obj) - 0.5 * c.carry_gap), 0.0, c.carry_step))
        gain = c.tilt_gain if holding >= 2 else 0.0  # a tilt is turned back by two tips on the object, at least
        step = self._tilt.increment(q, self._spec, obj, grip, gain, np.array([0.0, 0.0, rise]), c.turn_yaw)
        m["held_height"][0] = max(m["held_height"][0], height)
        if m["held_height"][0] - height > c.slip_drop and m["regrips"][0] < c.regrips:
            m["regrips"][0] += 1
            m["held_height"][0] = height
            for f in grip:
                j = finger_joints(f)
                step[j] += c.regrip_step * plan.squeeze_offset[j]
        if self._limits is not None and c.force_ceiling > 0:
            finger_max, total_max = self._limits
            r = c.force_ceiling
            over_total = max(0.0, total - r * total_max) / total_max
            for f in grip:
                over = min(1.0, max(0.0, forces[f] - r * finger_max) / finger_max + over_total)
                j = finger_joints(f)
                step[j] -= c.ceiling_gain * over * plan.squeeze_offset[j]
        limit = c.carry_limit if m["carry"][0] else c.tilt_soft_limit if self._spec.soft else c.tilt_limit
        m["correction"][:] = np.clip(m["correction"] + step, -limit, limit)

    def _palm_gap(self, obj: np.ndarray) -> float:
        """m between the object's highest point and the palm's pad (:mod:`hybrid_ctrl.success`)."""
        q = np.asarray(obj[:4], float)
        R = RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()
        top = float(obj[6]) + vertical_half_extent(self._spec, R)
        return self._hand_height - PALM_PAD_DEPTH - top

    def _carry(self, m, plan: ExpertPlan, q: np.ndarray, deltas) -> int:
        """Enter the carried lift: ``m["command"]`` becomes the base of a hold (no correction yet),
        and the tips carry the object up to the palm from there (:meth:`_correct`)."""
        m["correction"][:] = 0
        self._enter(HOLD, m, plan, q, deltas)
        m["carry"][0] = 1
        return LIFT

    def _resume(self, m, plan: ExpertPlan, q: np.ndarray, touch: np.ndarray, deltas, grip, handover: np.ndarray,
                lifted: bool) -> int:
        """The memory for taking the hand over from another controller at joints ``q``: the
        phase from the state alone. An object off the desk (``lifted``): a carried lift that
        holds the other controller's command ``handover``. Otherwise the segment starts at
        ``q``: any gripping finger on the object gives the closing, the touching fingers latched
        at ``q`` (the squeeze from there); none, the approach phase whose segment passes nearest
        ``q`` (:func:`nearest_approach`)."""
        _forget_grasp(m)
        if lifted:  # the other controller holds the object up: keep its command (never let go), carry from there
            m["command"][:] = handover
            for f in grip:
                if touch[f]:
                    self._latch(m, plan, f, q)
            return self._carry(m, plan, q, deltas)
        m["command"][:] = q
        phase = CLOSE if touch[grip].any() else nearest_approach(q, plan)
        self._enter(phase, m, plan, q, deltas)
        m["base"][:] = m["ref"][:] = q
        if phase == CLOSE:
            for f in grip:
                if touch[f]:
                    self._latch(m, plan, f, q)
        return phase

    @staticmethod
    def _target(plan: ExpertPlan, phase: int) -> np.ndarray:
        """Where an approach phase's segment ends."""
        return {HOVER: plan.q_hover, PRE: plan.q_pre, CLOSE: plan.q_pinch}[phase]

    def _delta(self, phase: int, plan: ExpertPlan, m, deltas) -> np.ndarray:
        """The segment of ``phase``: from its base to the plan's target in the approach, the
        plan's keyframe difference in the lift and the pull."""
        return self._target(plan, phase) - m["base"] if phase in (HOVER, PRE, CLOSE) else deltas[phase]

    def _enter(self, phase: int, m, plan: ExpertPlan, q: np.ndarray, deltas, s_entry: float = 0.0) -> int:
        """Set the memory for entering ``phase`` from the state (``s_entry``: progress already made).
        An approach segment starts at the current command; the lift and the pull at the current
        command and joints, ``s_entry`` of the way along."""
        if phase in (HOVER, PRE, CLOSE):  # the hover leaves the open posture the hand starts in
            m["base"][:] = m["ref"][:] = plan.q_open if phase == HOVER else m["command"]
        elif phase in (LIFT, POWER):
            m["base"][:] = m["command"] - m["correction"] - s_entry * deltas[phase]
            m["ref"][:] = q - m["correction"] - s_entry * deltas[phase]
        elif phase == HOLD:
            m["base"][:] = m["command"] - m["correction"]
        m["settle"][0] = m["drop"][0] = 0
        m["stall"][:] = 0
        m["frac"][:] = s_entry
        return phase

    def _events(self, phase, m, plan, deltas, q, v, touch, height, resting, grip, obj) -> int:
        c = self._c
        lifted = height > c.lifted_height
        touching = touch[grip]
        if phase < CLOSE and touching.any():
            phase = self._enter(CLOSE, m, plan, q, deltas)
        if phase < LIFT and lifted and touching.sum() >= 2:
            for f in grip:  # take over from a grasp in the air: squeeze from where the fingers are
                self._latch(m, plan, f, q)
            m["command"][:] = self._close_command(m, plan, q, grip, deltas)
            for f in set(range(NUM_FINGERS)) - set(grip):  # a finger the plan leaves out stays where it is
                m["command"][finger_joints(f)] = q[finger_joints(f)]
            phase = self._carry(m, plan, q, deltas)
        if lifted and phase >= LIFT:
            m["was_lifted"][0] = 1
        missed = phase == LIFT and not lifted and m["frac"][0] * plan.lift_height >= c.missed_lift
        if phase >= LIFT and not lifted and ((m["was_lifted"][0] and not touching.any()) or missed):
            m["drop"][0] += 1
            if m["drop"][0] >= c.drop_ticks:  # dropped: start again from where the object lies
                _forget_grasp(m)
                return self._enter(PRE, m, plan, q, deltas)
        else:
            m["drop"][0] = 0
        if phase == OPEN and np.max(np.abs(q - plan.q_open)) < 0.05 and resting:
            phase = self._enter(HOVER, m, plan, q, deltas)
        elif phase in (HOVER, PRE):
            delta = self._delta(phase, plan, m, deltas)
            s = progress(q, m["ref"], delta)
            blocked = self._stalled(m, 0, m["frac"][0], m["frac"][0] - s, delta, v)
            if s >= ARRIVED or blocked:  # arrived, or stopped short (a joint limit, the object)
                phase = self._enter(phase + 1, m, plan, q, deltas)
        elif phase == CLOSE and all(m["latched"][f] for f in grip):
            speed = max(float(np.max(np.abs(v[finger_joints(f)]))) for f in grip)
            m["settle"][0] = m["settle"][0] + 1 if speed < c.settle_speed else 0
            if m["settle"][0] >= c.settle_ticks:
                phase = self._enter(LIFT, m, plan, q, deltas)
        elif phase == LIFT and m["carry"][0] and lifted and self._palm_gap(obj) < c.carry_gap:
            m["base"][:] = m["command"] - m["correction"]
            phase = HOLD
        elif phase == LIFT and not m["carry"][0] and m["frac"][0] >= 1.0 \
                and progress(q - m["correction"], m["ref"], deltas[LIFT]) >= 0.85 and lifted:
            phase = self._enter(POWER, m, plan, q, deltas)
        elif phase == POWER and m["frac"][0] >= 1.0:
            phase = self._enter(HOLD, m, plan, q, deltas)
        return phase

    def _latch(self, m, plan: ExpertPlan, f: int, q: np.ndarray) -> None:
        j = finger_joints(f)
        m["latched"][f] = 1
        m["q_touch"][j] = q[j]

    def _close_command(self, m, plan: ExpertPlan, q, grip, deltas) -> np.ndarray:
        command = plan.q_pinch.copy()
        for f in grip:
            j = finger_joints(f)
            if m["latched"][f]:
                command[j] = m["q_touch"][j] + plan.squeeze_offset[j]
        return command

    def _advance(self, m, i: int, s: float, delta: np.ndarray, time: float) -> float:
        """The command's new fraction along ``delta`` (memory slot ``i``; module docstring)."""
        norm = float(np.linalg.norm(delta))
        bound = s + (self._c.max_lead / norm if norm > 1e-9 else 1.0)
        f = min(m["frac"][i] + self._period / time, bound, 1.0)
        m["frac"][i] = f
        return f

    def _command(self, phase, m, plan, deltas, q, v, touch, grip) -> Tuple[np.ndarray, np.ndarray]:
        c, T = self._c, self._times
        if phase == OPEN:
            return plan.q_open.copy(), plan.q_open.copy()
        if phase == HOLD or (phase == LIFT and m["carry"][0]):
            return m["base"].copy(), m["base"].copy()
        if phase == CLOSE:
            command = self._close_command(m, plan, q, grip, deltas)
            label = command.copy()
            delta = self._delta(CLOSE, plan, m, deltas)
            for f in grip:
                j = finger_joints(f)
                if m["latched"][f]:
                    continue
                s = progress(q[j], m["ref"][j], delta[j])
                frac = self._advance(m, f, s, delta[j], T[CLOSE])
                if touch[f] or s >= ARRIVED or self._stalled(m, f, frac, frac - s, delta[j], v[j]):
                    self._latch(m, plan, f, plan.q_surface if s >= ARRIVED and not touch[f] else q)
                    command[j] = label[j] = m["q_touch"][j] + plan.squeeze_offset[j]
                    continue
                command[j] = m["base"][j] + frac * delta[j]
                label[j] = m["base"][j] + min(frac + c.label_horizon / T[CLOSE], 1.0) * delta[j]
            return command, label
        delta = self._delta(phase, plan, m, deltas)
        frac = self._advance(m, 0, progress(q, m["ref"], delta), delta, T[phase])
        ahead = frac + c.label_horizon / T[phase]
        command = m["base"] + frac * delta
        label = m["base"] + min(ahead, 1.0) * delta
        if ahead > 1.0 and phase + 1 < HOLD:  # the label runs on into the next segment
            label = label + min((ahead - 1.0) * T[phase] / T[phase + 1], 1.0) * deltas[phase + 1]
        return command, label

    def _stalled(self, m, f: int, frac: float, lead: float, delta: np.ndarray, v_f: np.ndarray) -> bool:
        """Finger ``f`` blocked: slower than ``stall_speed`` with its command at the lead bound
        or at the segment's end (the joints short of it)."""
        norm = float(np.linalg.norm(delta))
        at_bound = frac >= 1.0 or (norm > 1e-9 and lead * norm >= 0.9 * self._c.max_lead)
        if at_bound and float(np.max(np.abs(v_f))) < self._c.stall_speed:
            m["stall"][f] += 1
        else:
            m["stall"][f] = 0
        return m["stall"][f] >= self._c.stall_ticks
