"""The state-feedback expert: its phase comes from events in the state, its command and label
are functions of the state and its memory (never of the clock), a touching finger is squeezed
from where it touched, and a demonstration's label and a DAgger label of the same state are
one number."""
import dataclasses

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from hybrid_ctrl.controller import _add_expert
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.expert import CLOSE, HOVER, LIFT, PHASES, ExpertConfig, StateExpert, desk_pose
from hybrid_ctrl.expert_plan import finger_joints, make_plan
from hybrid_ctrl.expert_tilt import TiltCorrector
from hybrid_ctrl.scenario import load_scenario
from hybrid_ctrl.scripted import FINGER_TIPS, THUMB_TIP, ScriptedGraspConfig, _kinematic_hand, grip_plan
from plant import ports
from plant.allegro_figures import FINGERS
from plant.objects import load_catalog
from plant.skin_layout import load_layout
from plant.station import build_sim_station

HAND_HEIGHT = 0.13
PERIOD = 0.01
AXIS = ExpertConfig().thumb_axis_weight  # the expert plans with its thumb-axis cost ...
TOL = ExpertConfig().squeeze_tolerance  # ... and its exact squeeze
LAYOUT = load_layout("paper-384")


def _state(x, y, yaw_deg, z):
    q = RotationMatrix(RollPitchYaw(0, 0, np.radians(yaw_deg))).ToQuaternion()
    return np.concatenate([[q.w(), q.x(), q.y(), q.z()], [x, y, z], np.zeros(6)])


def _tactile(**finger_forces):
    """A skin frame with each named finger's total normal force spread over its taxels."""
    frame = np.zeros((LAYOUT.num_taxels, 3))
    for finger, force in finger_forces.items():
        idx = np.flatnonzero(LAYOUT.fingers == finger)
        frame[idx, 2] = force / len(idx)
    return frame.ravel()


class Rig:
    """The expert fed by constant sources that a test sets."""

    def __init__(self, spec, object_state, q, tactile=None, speed=0.0, driving=None, handover=None, config=None,
                 force_limits=None):
        builder = DiagramBuilder()
        self.speed = speed  # rad/s the joints report (above the stall speed: a hand still travelling)
        self.obj = builder.AddSystem(ConstantVectorSource(object_state))
        self.hand = builder.AddSystem(ConstantVectorSource(np.concatenate([q, np.full(16, speed)])))
        self.skin = builder.AddSystem(ConstantVectorSource(_tactile() if tactile is None else tactile))
        self.expert = builder.AddSystem(StateExpert(spec, HAND_HEIGHT, ScriptedGraspConfig(), PERIOD, LAYOUT.fingers,
                                                    config, force_limits))
        for source, name in ((self.obj, "object.state"), (self.hand, "hand.state"), (self.skin, "hand.tactile")):
            builder.Connect(source.get_output_port(), self.expert.GetInputPort(name))
        if driving is not None:  # whether the expert drives (a takeover switch's ``driver``)
            self.driving = builder.AddSystem(ConstantVectorSource([float(driving)]))
            builder.Connect(self.driving.get_output_port(), self.expert.GetInputPort("driving"))
        if handover is not None:  # the other driver's command (a takeover switch's ``handover``)
            self.handover = builder.AddSystem(ConstantVectorSource(np.asarray(handover, float)))
            builder.Connect(self.handover.get_output_port(), self.expert.GetInputPort("handover"))
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.simulator.Initialize()

    def set(self, source, value):
        context = source.GetMyMutableContextFromRoot(self.simulator.get_mutable_context())
        source.get_mutable_source_value(context).SetFromVector(value)

    def set_q(self, q, speed=None):
        self.set(self.hand, np.concatenate([q, np.full(16, self.speed if speed is None else speed)]))

    def out(self, port):
        return self.expert.GetOutputPort(port).Eval(self.expert.GetMyContextFromRoot(self.simulator.get_context()))

    def phase(self) -> str:
        return PHASES[int(self.out("phase")[0])]


def test_desk_pose_reads_position_and_yaw():
    assert np.allclose(desk_pose(_state(0.1, -0.02, 17.0, 0.03)), (0.1, -0.02, 17.0))


def test_the_phase_follows_events_not_the_clock():
    """A hand that has not reached the hover (its joints still travelling) stays in the
    approach however long the clock runs; a touch on a gripping finger moves the phase to the
    closing."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    rig = Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), plan.q_open, speed=0.2)
    rig.simulator.AdvanceTo(3.0)  # the clock demonstrator would be pinching by now
    assert rig.phase() == "hover"
    assert np.max(np.abs(rig.out("joint_targets") - plan.q_open)) < 0.2  # led only a little ahead
    rig.set(rig.skin, _tactile(index=2.0))
    rig.simulator.AdvanceTo(3.05)
    assert rig.phase() == "close"


def _follow(rig, seconds):
    """A hand that follows the expert's command exactly: (labels, commands, phases) per tick."""
    labels, commands, phases = [], [], []
    for k in range(1, int(round(seconds / PERIOD)) + 1):
        rig.simulator.AdvanceTo(k * PERIOD)
        labels.append(rig.out("label").copy())
        commands.append(rig.out("joint_targets").copy())
        phases.append(rig.phase())
        rig.set_q(commands[-1])
    return np.array(labels), np.array(commands), phases


def test_the_label_is_the_command_the_horizon_ahead_along_the_experts_own_answer():
    """With ``label_horizon`` H the label of a state is the command the expert gives H seconds
    later to a hand that follows it (its own answer, not the hand's trajectory); with H = 0 it
    is the command itself."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    state = _state(0.1, 0.0, 0.0, spec.half_height)
    labels, commands, _ = _follow(Rig(spec, state, plan.q_open, speed=0.2, config=ExpertConfig(label_horizon=0.0)), 0.5)
    assert np.allclose(labels, commands)
    horizon = 0.3
    labels, commands, phases = _follow(Rig(spec, state, plan.q_open, speed=0.2,
                                           config=ExpertConfig(label_horizon=horizon)), 1.5)
    ahead = int(round(horizon / PERIOD))
    same = [k for k in range(len(phases) - ahead) if phases[k] == phases[k + ahead]]
    assert len(same) > 50
    lead = np.abs(labels[same] - commands[same]).max(axis=1)
    assert lead.max() > 0.05  # the label does lead the command
    error = np.abs(labels[same] - commands[[k + ahead for k in same]]).max(axis=1)
    assert error.max() < 0.01, error.max()


def test_watching_a_hand_that_strays_from_its_memory_the_expert_starts_from_the_state():
    """Watching (``driving`` 0) a hand that is back at the open posture while the expert's
    memory has moved on to the pre-pinch, the expert takes its phase from the state (the
    approach, as a takeover would) and commands from where the hand is; with ``watch_gap`` 0
    its memory runs on and its command points at a grasp the hand is nowhere near."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    state = _state(0.1, 0.0, 0.0, spec.half_height)
    seen = {}
    for gap in (0.15, 0.0):
        rig = Rig(spec, state, plan.q_open, speed=0.2, driving=0.0, handover=plan.q_open,
                  config=ExpertConfig(watch_gap=gap))
        _follow(rig, 1.0)  # the memory advances with a hand that follows ...
        seen[gap] = {"before": rig.phase(), "moved": np.abs(rig.out("joint_targets") - plan.q_open).max()}
        rig.set_q(plan.q_open)  # ... then the hand is back at the open posture
        rig.simulator.AdvanceTo(1.02)
        seen[gap].update(after=rig.phase(), gap=np.abs(rig.out("joint_targets") - plan.q_open).max())
    assert seen[0.15]["before"] == "pre" and seen[0.15]["moved"] > 0.3  # the memory was well past the open posture
    assert seen[0.15]["after"] == "hover"  # the nearest approach phase to the open posture, from the state
    assert seen[0.15]["gap"] < 0.1  # commanded from where the hand is
    assert seen[0.0]["after"] == "pre" and seen[0.0]["gap"] > 0.3  # the rule off: the memory runs on


def test_an_approach_stopped_short_of_its_target_moves_on():
    """Joints that stop short of the pre-pinch (a joint limit, the object in the way) end the
    phase once they have been still with the command at its lead bound: the approach never
    waits for ever."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    rig = Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), plan.q_open, speed=0.2)
    rig.simulator.AdvanceTo(0.05)
    rig.set_q(plan.q_hover)  # the hover reached: the pre-pinch segment starts
    rig.simulator.AdvanceTo(0.1)
    assert rig.phase() == "pre"
    rig.set_q(plan.q_hover + 0.3 * (plan.q_pre - plan.q_hover), speed=0.0)  # then still, short of the target
    rig.simulator.AdvanceTo(0.12)
    assert rig.phase() == "pre"
    rig.simulator.AdvanceTo(1.0)  # the command reaches its lead bound, then 15 still ticks
    assert rig.phase() == "close"


def test_a_touching_finger_is_squeezed_from_where_it_touched():
    """The index touches 1 cm (in joint terms: anywhere) short of the plan's surface: it is
    commanded the label's squeeze beyond where it touched, not the plan's pinch."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    index = finger_joints(0)
    q = plan.q_pre + 0.6 * (plan.q_pinch - plan.q_pre)  # part way along the closing
    rig = Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), q, _tactile(index=1.0))
    rig.simulator.AdvanceTo(0.05)
    assert rig.phase() == "close"
    np.testing.assert_allclose(rig.out("joint_targets")[index], q[index] + plan.squeeze_offset[index], atol=1e-12)
    assert np.linalg.norm(plan.squeeze_offset[index]) > 0.01  # a real squeeze, not zero
    rig.set_q(q + 0.05)  # the latch holds: the squeeze stays referred to the touch
    rig.simulator.AdvanceTo(0.1)
    np.testing.assert_allclose(rig.out("joint_targets")[index], q[index] + plan.squeeze_offset[index], atol=1e-12)


def test_the_squeeze_offset_presses_each_tip_the_labels_depth():
    """Each gripping tip moves by the label's squeeze (within 1.5 mm) under the exact offset; the
    keyframes' 2 mm tolerance box leaves the fingers' share at most half of it (a soft object's
    fingers: nothing)."""
    plant, _, indexing = _kinematic_hand(HAND_HEIGHT)
    context = plant.CreateDefaultContext()
    tips = list(FINGER_TIPS.values()) + [THUMB_TIP]

    def tip(q, name):
        positions = np.zeros(plant.num_positions())
        positions[indexing.q_index] = q
        plant.SetPositions(context, positions)
        return plant.CalcPointsPositions(context, plant.GetFrameByName(name), np.zeros(3), plant.world_frame()).ravel()

    tolerance = ExpertConfig().squeeze_tolerance
    for name in ("sponge", "potato_chip_cylinder", "saran_wrap"):
        spec = load_catalog().get(name)
        depth = grip_plan(spec, ScriptedGraspConfig()).squeeze
        moved = {}
        for tol in (0.0, tolerance):
            plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, tol)
            moved[tol] = [float(np.linalg.norm(tip(plan.q_pinch, tips[f]) - tip(plan.q_surface, tips[f])))
                          for f in plan.gripping]
        assert all(abs(m - depth) < 0.0015 for m in moved[tolerance]), (name, depth, moved)
        assert min(moved[0.0]) < 0.55 * depth, (name, depth, moved)


def test_a_softer_label_squeezes_less():
    soft = load_catalog().get("sponge")
    hard = dataclasses.replace(soft, labels=(soft.labels[0], soft.labels[1], 1.0, 0.0, soft.labels[4], soft.labels[5]))
    plans = [make_plan(s, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL) for s in (soft, hard)]
    offsets = [np.linalg.norm(plan.squeeze_offset) for plan in plans]
    assert offsets[0] < offsets[1]


def test_the_same_state_and_memory_give_one_label_at_any_time():
    """The tick's answer depends on the state and the expert's memory alone: the same context
    with its clock moved gives the same command and label."""
    spec = load_catalog().get("purse")
    plan = make_plan(spec, (0.1, 0.0, 10.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    rig = Rig(spec, _state(0.1, 0.0, 10.0, spec.half_height), plan.q_hover)
    rig.simulator.AdvanceTo(0.5)
    later = rig.simulator.get_context().Clone()
    later.SetTime(5.0)
    other = Simulator(rig.diagram, later)
    other.Initialize()  # initialization events re-run the tick from the same state
    rig.simulator.AdvanceTo(0.52)
    other.AdvanceTo(5.02)
    for port in ("joint_targets", "label", "phase"):
        a = rig.expert.GetOutputPort(port).Eval(rig.expert.GetMyContextFromRoot(rig.simulator.get_context()))
        b = rig.expert.GetOutputPort(port).Eval(rig.expert.GetMyContextFromRoot(other.get_context()))
        np.testing.assert_array_equal(a, b)


def test_a_state_held_still_gets_one_label_whenever_it_is_reached():
    """A hand that stays at the same posture (its joints reporting motion, so not blocked) gets
    the same label (and command) at 1 s and at 3 s: the command leads the joints by at most
    max_lead, so it settles instead of running on with the clock, and the label is that
    command's ``label_horizon`` look-ahead."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    rig = Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), plan.q_open, speed=0.2)
    rig.simulator.AdvanceTo(1.0)
    first, command = rig.out("label").copy(), rig.out("joint_targets").copy()
    rig.simulator.AdvanceTo(3.0)
    np.testing.assert_array_equal(rig.out("label"), first)
    np.testing.assert_array_equal(rig.out("joint_targets"), command)
    step = np.linalg.norm(command - plan.q_open)
    assert 0.0 < step <= ExpertConfig().max_lead + 1e-9


def test_a_grasp_in_the_air_is_taken_over_and_carried_to_the_palm():
    """Fingers on an object already 2 cm off the desk: the expert enters the lift, does not
    open the hand (the gripping fingers squeezed from where they are, the ring finger the plan
    leaves out held where it is), and moves the tips up, carrying the object toward the palm."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    s = 0.02 / plan.lift_height
    q = plan.q_pinch + s * (plan.q_lift - plan.q_pinch)
    rig = Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height + 0.02), q, _tactile(index=2.0, middle=2.0, thumb=3.0))
    rig.simulator.AdvanceTo(0.02)
    assert rig.phase() == "lift"
    squeezed = q + plan.squeeze_offset
    command = rig.out("joint_targets")
    for f in plan.gripping:  # gripping fingers squeezed, not opened
        j = finger_joints(f)
        assert np.linalg.norm(command[j] - squeezed[j]) < 0.1
    for f in set(range(4)) - set(plan.gripping):
        np.testing.assert_allclose(command[finger_joints(f)], q[finger_joints(f)], atol=1e-12)
    rig.simulator.AdvanceTo(0.3)
    assert rig.phase() == "lift"  # the object (a constant source here) never rises: still carrying
    tips = TiltCorrector(HAND_HEIGHT)
    rise = tips.tip_positions(rig.out("joint_targets"))[:, 2] - tips.tip_positions(squeezed)[:, 2]
    assert np.all(rise[list(plan.gripping)] > 0.003)


def test_taking_over_reads_the_phase_from_the_state_not_from_what_it_watched():
    """While another controller drives, the expert's memory follows a hand that does not obey
    it (here a hand that never moves: its stall rule walks the watched phases on). When it
    starts to drive, it takes its phase from the state: joints part way from the hover to the
    pre-pinch, no touch, give the pre-pinch approach from those joints, led by at most
    ``max_lead``; a thumb on the object gives the closing with the thumb squeezed from there."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    q = plan.q_hover + 0.4 * (plan.q_pre - plan.q_hover)
    rigs = {driving: Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), plan.q_open, driving=driving)
            for driving in (None, 0.0)}
    for rig in rigs.values():
        rig.simulator.AdvanceTo(1.0)
        rig.set_q(q)
    rigs[0.0].set(rigs[0.0].driving, [1.0])
    for rig in rigs.values():
        rig.simulator.AdvanceTo(1.015)
    assert rigs[None].phase() != "pre"  # its own memory (it drove a hand that did not move) is elsewhere
    taken = rigs[0.0]
    assert taken.phase() == "pre"
    lead = np.linalg.norm(taken.out("joint_targets") - q)
    assert 0.0 < lead <= ExpertConfig().max_lead + 1e-9

    thumb = finger_joints(3)
    q = plan.q_pre + 0.5 * (plan.q_pinch - plan.q_pre)
    rig = Rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), plan.q_open, driving=0.0)
    rig.simulator.AdvanceTo(1.0)
    rig.set_q(q)
    rig.set(rig.skin, _tactile(thumb=1.0))
    rig.set(rig.driving, [1.0])
    rig.simulator.AdvanceTo(1.005)
    assert rig.phase() == "close"
    np.testing.assert_allclose(rig.out("joint_targets")[thumb], q[thumb] + plan.squeeze_offset[thumb], atol=1e-12)


def test_an_object_held_up_by_another_controller_is_taken_over_with_its_command():
    """The other controller holds the object 5 cm up, pressed toward the palm, with a command
    far from the joints (its squeeze) and one finger on the skin: the expert keeps that command
    (it never loosens a grasp it is handed) and does not turn it with one tip."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    q = plan.q_lift
    handover = q + 0.3
    tilted = _state(0.1, 0.0, 0.0, spec.half_height + 0.05)
    tilted[:4] = [np.cos(0.1), np.sin(0.1), 0.0, 0.0]  # 11 degrees about x: a tilt the feedback would turn back
    rig = Rig(spec, tilted, q, _tactile(index=1.0), driving=0.0, handover=handover)
    rig.simulator.AdvanceTo(1.0)
    rig.set(rig.driving, [1.0])
    rig.simulator.AdvanceTo(1.2)
    assert rig.phase() in ("lift", "hold")
    np.testing.assert_allclose(rig.out("joint_targets"), handover, atol=1e-9)


def test_a_held_object_that_sags_is_squeezed_harder():
    """Held 2 cm up, then 3 mm lower: against the same grasp held still, the gripping fingers
    get one more quarter of the label's squeeze (the regrip), the others nothing; held at the
    new height, nothing more."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    q = plan.q_pinch + 0.02 / plan.lift_height * (plan.q_lift - plan.q_pinch)
    held = _state(0.1, 0.0, 0.0, spec.half_height + 0.02)
    still, sagging = (Rig(spec, held, q, _tactile(index=2.0, middle=2.0, thumb=3.0)) for _ in range(2))
    for rig in (still, sagging):
        rig.simulator.AdvanceTo(0.2)
    sagging.set(sagging.obj, _state(0.1, 0.0, 0.0, spec.half_height + 0.017))
    expected = np.zeros(16)
    for f in plan.gripping:
        expected[finger_joints(f)] = 0.25 * plan.squeeze_offset[finger_joints(f)]
    assert np.abs(expected).max() > 0.005
    for t in (0.21, 0.5):
        for rig in (still, sagging):
            rig.simulator.AdvanceTo(t)
        assert np.allclose(sagging.out("joint_targets") - still.out("joint_targets"), expected, atol=1e-3)


def test_a_held_object_pressed_over_the_ceiling_is_squeezed_less():
    """Held 2 cm up with the thumb at 5 N and the fingers at 2.5 N each under limits of 5 N a
    finger and 10 N in all (ceiling 0.85: 4.25 and 8.5 N): against the same grasp under the
    ceiling, each gripping finger backs off along its squeeze by ``ceiling_gain`` times its
    relative overshoot a tick (the thumb 0.15 + 0.15, the fingers 0.15), and a hand under the
    ceiling, or an expert told no limits, backs off nothing."""
    spec = load_catalog().get("potato_chip_cylinder")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig(), AXIS, TOL)
    q = plan.q_pinch + 0.02 / plan.lift_height * (plan.q_lift - plan.q_pinch)
    held = _state(0.1, 0.0, 0.0, spec.half_height + 0.02)
    hard, gentle = _tactile(index=2.5, middle=2.5, thumb=5.0), _tactile(index=2.0, middle=2.0, thumb=3.0)
    limits = (5.0, 10.0)
    rigs = {"over": Rig(spec, held, q, hard, force_limits=limits),
            "under": Rig(spec, held, q, gentle, force_limits=limits),
            "untold": Rig(spec, held, q, hard)}
    gain = ExpertConfig().ceiling_gain
    thumb = FINGERS.index("thumb")
    shares = {f: 0.15 + (0.15 if f == thumb else 0.0) for f in plan.gripping}
    assert thumb in plan.gripping and len(plan.gripping) >= 2
    previous = None
    for t in (0.1, 0.2):
        for rig in rigs.values():
            rig.simulator.AdvanceTo(t)
        over, under, untold = (rigs[k].out("joint_targets") for k in ("over", "under", "untold"))
        assert np.allclose(untold, under, atol=1e-9)  # without limits the skin's forces change nothing
        difference = over - under
        for f in range(4):
            j = finger_joints(f)
            if f not in plan.gripping:
                assert np.allclose(difference[j], 0.0, atol=1e-9)
                continue
            o = plan.squeeze_offset[j]
            ticks = difference[j] @ o / (-gain * shares[f] * o @ o)  # how many ticks of backing off
            assert np.allclose(difference[j], -ticks * gain * shares[f] * o, atol=1e-9)
            assert ticks > 5
        if previous is not None:
            assert np.abs(difference).max() > np.abs(previous).max()  # it backs off on while over
        previous = difference


class Replay(LeafSystem):
    """A logged command series played back: a log sample at tick k holds the command in force
    up to tick k (logs publish before the tick's updates), so tick k sets sample k + 1."""

    def __init__(self, commands, period):
        super().__init__()
        self._commands, self._period = np.asarray(commands), period
        self.DeclareDiscreteState(self._commands[0])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)
        self.DeclareVectorOutputPort("command", 16, lambda c, o: o.SetFromVector(c.get_discrete_state(0).value()),
                                     {self.xd_ticket()})

    def _tick(self, context, state):
        k = min(int(round(context.get_time() / self._period)) + 1, len(self._commands) - 1)
        state.get_mutable_vector(0).SetFromVector(self._commands[k])


def _replay_with_shadow_expert(scenario, commands, q0):
    """The expert's labels in the shadow of an open-loop replay of ``commands`` from the hand
    at ``q0`` (the sim station driven by them, the expert watching, as in a DAgger rollout)."""
    station = build_sim_station(scenario.station)
    builder = DiagramBuilder()
    station_system = builder.AddNamedSystem("station", station.diagram)
    replay = builder.AddSystem(Replay(commands, scenario.control_period))
    builder.Connect(replay.get_output_port(), station_system.GetInputPort(ports.HAND_POSITION_COMMAND))
    expert = _add_expert(builder, station_system, scenario, station.object_spec, station.layout)
    watching = builder.AddSystem(ConstantVectorSource([0.0]))  # it only labels, as in a DAgger rollout
    builder.Connect(watching.get_output_port(), expert.GetInputPort("driving"))
    builder.Connect(replay.get_output_port(), expert.GetInputPort("handover"))
    sink = builder.AddSystem(VectorLogSink(16, scenario.control_period))
    builder.Connect(expert.GetOutputPort("label"), sink.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    x, y, yaw = scenario.randomization.sample(station.object_spec, scenario.station.object_position,
                                              scenario.station.object_yaw, 0)
    station.set_object_pose(context, x, y, yaw)
    station.set_hand_positions(context, q0)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.duration)
    return sink.FindLog(context).data().T


@pytest.mark.slow
def test_a_demonstration_label_and_a_dagger_label_of_the_same_state_agree():
    """The expert drives (a demonstration: its labels recorded); the same commands replayed
    open loop with the expert watching (``driving`` 0, as in a DAgger rollout) reach the same
    states, and the expert's labels there agree with the demonstration's within 0.005 rad: on
    its own path the hand never strays ``watch_gap`` from its command."""
    scenario = load_scenario("sims/scripted.yaml")
    scenario.controller, scenario.recording, scenario.duration = "expert", False, 4.0
    scenario.randomization.seed = 3
    demo = run_episode(scenario, trial=0, record=True)["trajectory"]
    shadow = _replay_with_shadow_expert(scenario, demo["q_applied"], demo["q_measured"][0])
    n = min(len(shadow), len(demo["q_commanded"]))
    difference = np.abs(shadow[:n] - demo["q_commanded"][:n])
    assert difference.max() < 0.005, difference.max()
    moving = np.abs(np.diff(demo["q_commanded"], axis=0)).max()
    assert moving > 1e-3  # the labels did change along the run (the comparison is not of constants)


@pytest.mark.slow
def test_the_expert_drives_a_grasp_and_the_summary_says_who_drove():
    scenario = load_scenario("sims/scripted.yaml")
    scenario.controller, scenario.recording = "expert", False
    scenario.randomization.seed = 5
    summary = run_episode(scenario, trial=0)
    assert summary["off_desk"] and summary["lift"] > 0.02, summary  # it grasped and lifted (success rates: evaluate)
    assert summary["drivers"] == [{"controller": "expert", "from": 0.0, "to": scenario.duration}]
    phases = [p["phase"] for p in summary["expert_phases"]]
    assert phases[:phases.index("lift") + 1][-3:] == ["pre", "close", "lift"]


@pytest.mark.slow
def test_the_expert_takes_over_from_another_controller():
    """The clock demonstrator drives until 2 s, the expert after: the applied command equals the
    expert's from then on, and the summary names both drivers."""
    scenario = load_scenario("sims/scripted.yaml")
    scenario.recording, scenario.takeover, scenario.duration = False, 2.0, 3.0
    summary = run_episode(scenario, trial=1, record=True)
    assert summary["drivers"] == [{"controller": "scripted", "from": 0.0, "to": 2.0},
                                  {"controller": "expert", "from": 2.0, "to": 3.0}]
    assert any(p["phase"] == "close" for p in summary["expert_phases"])  # it watched the grasp come
    tr = summary["trajectory"]
    assert not np.allclose(tr["q_applied"][-1], tr["q_applied"][150])


def test_an_expert_told_to_take_over_from_itself_is_refused(tmp_path):
    from plant.config import ConfigError
    path = tmp_path / "s.yaml"
    path.write_text("controller: expert\ntakeover: 2.0\n")
    with pytest.raises(ConfigError, match="takeover"):
        load_scenario(path)


def test_phase_indices_are_ordered():
    assert (HOVER, CLOSE, LIFT) == (PHASES.index("hover"), PHASES.index("close"), PHASES.index("lift"))


def test_an_expert_that_only_labels_watches_the_driver_it_labels():
    """With ``expert_labels`` and the policy driving (a DAgger rollout) the expert's ``driving``
    input is held at 0 and its ``handover`` is the policy's command, so it knows that it watches
    and whose hand it watches; driving itself, those inputs stay unconnected (it drives)."""
    from hybrid_ctrl.diagram import build_diagram

    scenario = load_scenario("sims/default.yaml")
    scenario.expert_labels, scenario.recording = True, False
    built = build_diagram(scenario)
    expert = built.controller.expert
    context = expert.GetMyContextFromRoot(built.diagram.CreateDefaultContext())
    assert expert.GetInputPort("driving").HasValue(context)
    assert expert.GetInputPort("driving").Eval(context)[0] == 0.0
    assert expert.GetInputPort("handover").HasValue(context)
    scenario = load_scenario("sims/expert.yaml")
    scenario.recording = False
    built = build_diagram(scenario)
    context = built.controller.expert.GetMyContextFromRoot(built.diagram.CreateDefaultContext())
    assert not built.controller.expert.GetInputPort("driving").HasValue(context)
