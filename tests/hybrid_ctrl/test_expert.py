"""The re-planning demonstrator answers from the state: from where the object is (a new plan once
it has moved) and from how far the grasp has come (the phase the joints have reached, not the
clock): the DAgger expert's answer for a state the policy reached."""
import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.trajectories import PiecewisePolynomial

from hybrid_ctrl.expert import LOOKAHEAD, ReplanningDemonstrator, desk_pose
from hybrid_ctrl.scripted import ScriptedGraspConfig, scripted_keyframes
from plant.objects import load_catalog

HAND_HEIGHT = 0.13
PERIOD = 0.01


def _state(x, y, yaw_deg, z):
    q = RotationMatrix(RollPitchYaw(0, 0, np.radians(yaw_deg))).ToQuaternion()
    return np.concatenate([[q.w(), q.x(), q.y(), q.z()], [x, y, z], np.zeros(6)])


def _plan(spec, x, y, yaw):
    times, knots, _ = scripted_keyframes(spec, np.array([x, y, spec.half_height]), HAND_HEIGHT, yaw)
    return PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots))


def _rig(spec, object_state, q):
    builder = DiagramBuilder()
    obj = builder.AddSystem(ConstantVectorSource(object_state))
    hand = builder.AddSystem(ConstantVectorSource(np.concatenate([q, np.zeros(16)])))
    expert = builder.AddSystem(ReplanningDemonstrator(spec, HAND_HEIGHT, ScriptedGraspConfig(), PERIOD))
    builder.Connect(obj.get_output_port(), expert.GetInputPort("object.state"))
    builder.Connect(hand.get_output_port(), expert.GetInputPort("hand.state"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator, obj, hand, expert


def _set(simulator, source, value):
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(simulator.get_mutable_context())
                                    ).SetFromVector(value)


def _out(simulator, expert, port):
    return expert.GetOutputPort(port).Eval(expert.GetMyContextFromRoot(simulator.get_context()))


def test_desk_pose_reads_position_and_yaw():
    assert np.allclose(desk_pose(_state(0.1, -0.02, 17.0, 0.03)), (0.1, -0.02, 17.0))


def test_the_phase_follows_the_hand_not_the_clock():
    """A hand already at the plan's pre-pinch at 0.2 s gets the pre-pinch's next command; the
    phase then stays where the hand is, however long the clock runs."""
    spec = load_catalog().get("purse")
    plan = _plan(spec, 0.1, 0.0, 10.0)
    simulator, _, hand, expert = _rig(spec, _state(0.1, 0.0, 10.0, spec.half_height), plan.value(0.0).ravel())
    simulator.AdvanceTo(0.1)
    assert _out(simulator, expert, "phase")[0] >= 0.49  # the open hold does not stall the phase
    _set(simulator, hand, np.concatenate([plan.value(2.4).ravel(), np.zeros(16)]))  # ahead of the clock
    simulator.AdvanceTo(0.2)
    phase = _out(simulator, expert, "phase")[0]
    assert abs(phase - 2.4) < 0.05
    np.testing.assert_allclose(_out(simulator, expert, "joint_targets"), plan.value(phase + LOOKAHEAD).ravel(),
                               atol=1e-9)
    simulator.AdvanceTo(2.0)  # the hand does not move: neither does the phase
    assert _out(simulator, expert, "phase")[0] == phase
    _set(simulator, hand, np.concatenate([plan.value(0.8).ravel(), np.zeros(16)]))  # the phase never goes back
    simulator.AdvanceTo(2.1)
    assert _out(simulator, expert, "phase")[0] >= phase
    assert _out(simulator, expert, "replans")[0] == 1


def test_a_moved_object_is_planned_for_where_it_is_and_the_heights_stay():
    spec = load_catalog().get("potato_chip_cylinder")
    start = _plan(spec, 0.1, 0.0, 0.0)
    simulator, obj, hand, expert = _rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), start.value(1.0).ravel())
    simulator.AdvanceTo(0.5)
    _set(simulator, obj, _state(0.108, 0.004, 5.0, spec.half_height + 0.02))  # pushed and lifted 2 cm
    simulator.AdvanceTo(0.6)
    assert _out(simulator, expert, "replans")[0] == 2
    moved = _plan(spec, 0.108, 0.004, 5.0)  # planned at desk height
    phase = _out(simulator, expert, "phase")[0]
    np.testing.assert_allclose(_out(simulator, expert, "joint_targets"),
                               moved.value(phase + LOOKAHEAD).ravel(), atol=1e-9)


def test_small_moves_keep_the_plan():
    spec = load_catalog().get("sponge")
    plan = _plan(spec, 0.1, 0.0, 0.0)
    simulator, obj, _, expert = _rig(spec, _state(0.1, 0.0, 0.0, spec.half_height), plan.value(0.0).ravel())
    simulator.AdvanceTo(0.5)
    _set(simulator, obj, _state(0.101, 0.001, 1.0, spec.half_height))
    simulator.AdvanceTo(1.0)
    assert _out(simulator, expert, "replans")[0] == 1
