"""The re-planning demonstrator: the scripted plan while the object stays put, a new plan from
where the object is once it has moved (the DAgger expert's answer for a state the policy reached)."""
import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.trajectories import PiecewisePolynomial

from hybrid_ctrl.expert import ReplanningDemonstrator, desk_pose
from hybrid_ctrl.scripted import ScriptedGraspConfig, scripted_keyframes
from plant.objects import load_catalog

HAND_HEIGHT = 0.13
PERIOD = 0.01


def _state(x, y, yaw_deg, z):
    q = RotationMatrix(RollPitchYaw(0, 0, np.radians(yaw_deg))).ToQuaternion()
    return np.concatenate([[q.w(), q.x(), q.y(), q.z()], [x, y, z], np.zeros(6)])


def _rig(spec, state):
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(state))
    expert = builder.AddSystem(ReplanningDemonstrator(spec, HAND_HEIGHT, ScriptedGraspConfig(), PERIOD))
    builder.Connect(source.get_output_port(), expert.GetInputPort("object.state"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator, source, expert


def _out(simulator, expert, port):
    return expert.GetOutputPort(port).Eval(expert.GetMyContextFromRoot(simulator.get_context()))


def _scripted(spec, x, y, yaw, t):
    """The scripted plan's command of the last control tick before ``t`` (AdvanceTo(t) stops
    before the update at t)."""
    times, knots, _ = scripted_keyframes(spec, np.array([x, y, spec.half_height]), HAND_HEIGHT, yaw)
    tick = np.round(t / PERIOD) * PERIOD - PERIOD
    return PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots)).value(tick).ravel()


def test_desk_pose_reads_position_and_yaw():
    assert np.allclose(desk_pose(_state(0.1, -0.02, 17.0, 0.03)), (0.1, -0.02, 17.0))


def test_a_still_object_gets_the_scripted_plan_once():
    spec = load_catalog().get("purse")
    simulator, _, expert = _rig(spec, _state(0.1, 0.0, 10.0, spec.half_height))
    for t in (0.5, 2.0, 3.5):
        simulator.AdvanceTo(t)
        np.testing.assert_allclose(_out(simulator, expert, "joint_targets"), _scripted(spec, 0.1, 0.0, 10.0, t),
                                   atol=1e-9)
    assert _out(simulator, expert, "replans")[0] == 1


def test_a_moved_object_is_planned_for_where_it_is_and_the_heights_stay():
    spec = load_catalog().get("potato_chip_cylinder")
    simulator, source, expert = _rig(spec, _state(0.1, 0.0, 0.0, spec.half_height))
    simulator.AdvanceTo(1.0)
    moved = _state(0.108, 0.004, 5.0, spec.half_height + 0.02)  # pushed and lifted 2 cm
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(
        simulator.get_mutable_context())).SetFromVector(moved)
    simulator.AdvanceTo(2.5)
    assert _out(simulator, expert, "replans")[0] == 2
    got = _out(simulator, expert, "joint_targets")
    np.testing.assert_allclose(got, _scripted(spec, 0.108, 0.004, 5.0, 2.5), atol=1e-9)  # desk height kept
    assert np.abs(got - _scripted(spec, 0.1, 0.0, 0.0, 2.5)).max() > 0.01


def test_small_moves_keep_the_plan():
    spec = load_catalog().get("sponge")
    simulator, source, expert = _rig(spec, _state(0.1, 0.0, 0.0, spec.half_height))
    simulator.AdvanceTo(0.5)
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(
        simulator.get_mutable_context())).SetFromVector(_state(0.101, 0.001, 1.0, spec.half_height))
    simulator.AdvanceTo(1.0)
    assert _out(simulator, expert, "replans")[0] == 1
