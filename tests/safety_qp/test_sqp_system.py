"""The SafetyFilter LeafSystem in a small Drake diagram: ports, joint and rate clamping, force
clamping against a pressing fingertip, the fallback on a NaN state, and the row in force for
uncertain labels (the cautious row, reported on the status port)."""

import numpy as np
import pytest
from conftest import press, taxels_on
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from plant.labels import CLASS_KEYS, class_mask
from safety_qp.filter import SafetyCore
from safety_qp.system import (CLASS_CAUTIOUS, STATUS_CLAMPED, STATUS_CLASS, STATUS_FALLBACK, STATUS_FALLBACKS,
                              STATUS_LIMIT, STATUS_PLAUSIBLE, STATUS_PREDICTED_TOTAL, STATUS_SIZE, STATUS_SOLVER,
                              SafetyFilter)

LIGHT_SOFT_SLIPPERY = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 1.0])
Q0 = np.array([0.1, 0.6, 0.6, 0.4] * 3 + [0.9, 0.5, 0.5, 0.5])


def build(layout, limits, kinematics, proposal, q, tactile, labels=LIGHT_SOFT_SLIPPERY, **kwargs):
    builder = DiagramBuilder()
    safety = builder.AddSystem(SafetyFilter(layout, limits, kinematics=kinematics, **kwargs))
    sources = {
        "proposal": proposal,
        "hand.state": np.concatenate([q, np.zeros(16)]),
        "hand.tactile": tactile,
        "labels": labels,
    }
    for name, value in sources.items():
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), safety.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    return safety, simulator


def outputs(safety, simulator):
    context = safety.GetMyContextFromRoot(simulator.get_context())
    return (safety.GetOutputPort("position_command").Eval(context).copy(),
            safety.GetOutputPort("status").Eval(context).copy())


def test_ports(layout, limits, kinematics):
    safety = SafetyFilter(layout, limits, kinematics=kinematics)
    sizes = {safety.get_input_port(i).get_name(): safety.get_input_port(i).size()
             for i in range(safety.num_input_ports())}
    assert sizes == {"proposal": 16, "hand.state": 32, "hand.tactile": 3 * layout.num_taxels, "labels": 6,
                     "hold": 1}
    out = {safety.get_output_port(i).get_name(): safety.get_output_port(i).size()
           for i in range(safety.num_output_ports())}
    assert out == {"position_command": 16, "status": STATUS_SIZE}
    for i in range(safety.num_output_ports()):  # no direct feedthrough: no algebraic loops
        assert not any(safety.HasDirectFeedthrough(j, i) for j in range(safety.num_input_ports()))


def test_joint_and_rate_limits_clamp_a_huge_proposal(layout, limits, kinematics):
    safety, simulator = build(layout, limits, kinematics, np.full(16, 1e6), Q0, np.zeros(3 * 384),
                              max_joint_speed=2.0)  # slow enough that the rate binds all 10 ticks
    lower, upper = safety.core.lower, safety.core.upper
    command, status = outputs(safety, simulator)
    np.testing.assert_allclose(command, Q0)  # initialised at the measured joint angles
    rate = safety.core.qp.settings.rate_limit  # max_joint_speed x control period
    assert rate == 2.0 * 0.01
    simulator.AdvanceTo(0.095)  # ticks at 0, 0.01, ..., 0.09: 10 steps of at most one rate each
    command, status = outputs(safety, simulator)
    np.testing.assert_allclose(command, np.minimum(Q0 + 10 * rate, upper), atol=1e-9)
    assert status[STATUS_SOLVER] == 1 and status[STATUS_FALLBACK] == 0 and status[STATUS_FALLBACKS] == 0
    assert status[STATUS_LIMIT] == limits.row("light-soft-slippery").total_max
    assert status[STATUS_CLASS] == 3
    simulator.AdvanceTo(2.0)
    command, _ = outputs(safety, simulator)
    np.testing.assert_allclose(command, upper)
    assert np.all(command >= lower)


def test_clamps_the_force_of_a_pressing_fingertip(layout, plain_limits, kinematics):
    limits = plain_limits  # the filter's own approach rules (the soft row's would slow the free middle finger)
    pad = [k for k in taxels_on(layout, "link_3_tip") if layout.normals[k][0] > 0.8][:4]
    tactile = press(layout, {k: 0.6 for k in pad})  # 2.4 N on the index tip; soft limit 2.5 N
    closing = Q0.copy()
    closing[1:4] += 0.5  # flex the index (presses harder) ...
    closing[5:8] += 0.5  # ... and the middle finger, which touches nothing
    safety, simulator = build(layout, limits, kinematics, closing, Q0, tactile)
    simulator.AdvanceTo(0.005)  # one tick, at t = 0
    command, status = outputs(safety, simulator)
    row = limits.row("light-soft-slippery")
    assert status[STATUS_CLAMPED] == 1.0 and status[STATUS_FALLBACK] == 0
    lin = safety.core.force_model.linearise(Q0, tactile, row.contact_stiffness)
    predicted = lin.predict(command, Q0)[0]
    assert row.finger_max - 0.01 < predicted <= row.finger_max  # closes right up to the limit
    assert status[STATUS_PREDICTED_TOTAL] == pytest.approx(predicted, abs=1e-9)
    rate = safety.core.qp.settings.rate_limit
    assert np.sum(command[1:4] - Q0[1:4]) < 3 * rate - 0.01  # held back: not all at full rate
    np.testing.assert_allclose(command[5:8], Q0[5:8] + rate, atol=1e-9)  # the free finger: full rate
    simulator.AdvanceTo(0.5)  # a constant skin: each tick may add what the limit leaves
    command, status = outputs(safety, simulator)
    assert np.all(command >= safety.core.lower) and np.all(command <= safety.core.upper)


def test_nan_state_falls_back_and_counts(layout, limits, kinematics):
    q = Q0.copy()
    q[5] = np.nan
    safety, simulator = build(layout, limits, kinematics, Q0 + 0.3, q, np.zeros(3 * 384),
                              initial_command=Q0)
    simulator.AdvanceTo(0.055)  # 6 ticks
    command, status = outputs(safety, simulator)
    np.testing.assert_allclose(command, Q0)  # NaN state at init: initial command, then held
    assert status[STATUS_SOLVER] == -1 and status[STATUS_FALLBACK] == 1 and status[STATUS_FALLBACKS] == 6
    assert np.isnan(status[STATUS_PREDICTED_TOTAL])


def test_invalid_labels_use_the_default_row(layout, limits, kinematics):
    safety, simulator = build(layout, limits, kinematics, Q0, Q0, np.zeros(3 * 384),
                              labels=np.array([1.0, 1.0, 0.0, 1.0, 1.0, 0.0]))
    simulator.AdvanceTo(0.02)
    _, status = outputs(safety, simulator)
    assert status[STATUS_CLASS] == -1 and status[STATUS_FALLBACK] == 0 and status[STATUS_PLAUSIBLE] == 0
    assert status[STATUS_LIMIT] == limits.row("default").total_max


def _pressing_index(layout):
    """2.4 N on the index tip (4 taxels), the index and middle fingers closing."""
    pad = [k for k in taxels_on(layout, "link_3_tip") if layout.normals[k][0] > 0.8][:4]
    closing = Q0.copy()
    closing[1:4] += 0.5
    closing[5:8] += 0.5
    return press(layout, {k: 0.6 for k in pad}), closing


UNSURE_WEIGHT_SOFT_SLIPPERY = np.array([0.55, 0.45, 0.02, 0.98, 0.03, 0.97])
SOFT_SLIPPERY = ("light-soft-slippery", "heavy-soft-slippery")


def test_uncertain_labels_use_and_report_the_cautious_row(layout, plain_limits, kinematics):
    """Weight unsure: the row in force is the cautious one over light- and heavy-soft-slippery
    (2.5 N a finger, the light row's) and the status says so; told heavy for sure, the index
    may press up to the heavy row's 3 N."""
    tactile, closing = _pressing_index(layout)
    cautious = plain_limits.cautious_row(SOFT_SLIPPERY)
    assert cautious.finger_max == 2.5 < plain_limits.row("heavy-soft-slippery").finger_max == 3.0
    forces = {}
    for name, labels in (("cautious", UNSURE_WEIGHT_SOFT_SLIPPERY), ("heavy", [0.04, 0.96, 0.02, 0.98, 0.03, 0.97])):
        safety, simulator = build(layout, plain_limits, kinematics, closing, Q0, tactile, labels=labels)
        simulator.AdvanceTo(0.005)  # one tick, at t = 0 (a constant skin: each tick may add what the limit leaves)
        command, status = outputs(safety, simulator)
        lin = safety.core.force_model.linearise(Q0, tactile, 1700.0)
        forces[name] = lin.predict(command, Q0)[0]
        assert status[STATUS_SOLVER] == 1 and status[STATUS_FALLBACK] == 0 and status[STATUS_CLAMPED] == 1
        if name == "cautious":
            assert status[STATUS_CLASS] == CLASS_CAUTIOUS == -2
            assert status[STATUS_PLAUSIBLE] == class_mask(SOFT_SLIPPERY)
            assert status[STATUS_LIMIT] == cautious.total_max == 5.0
        else:
            assert status[STATUS_CLASS] == CLASS_KEYS.index("heavy-soft-slippery")
            assert status[STATUS_PLAUSIBLE] == 1 << CLASS_KEYS.index("heavy-soft-slippery")
            assert status[STATUS_LIMIT] == 6.0
    assert 2.4 < forces["cautious"] <= 2.5 + 1e-9 < forces["heavy"] <= 3.0 + 1e-9


def test_sure_probabilities_give_what_their_zero_one_labels_give(layout, limits, kinematics):
    tactile, closing = _pressing_index(layout)
    state = np.concatenate([Q0, np.zeros(16)])
    ticks = {}
    for name, labels in (("0/1", [0, 1, 0, 1, 0, 1]), ("sure", [0.03, 0.97, 0.01, 0.99, 0.05, 0.95])):
        core = SafetyCore(layout, limits, "sponge", kinematics=kinematics)
        ticks[name] = core.step(closing, state, tactile, np.array(labels, float), Q0)
    a, b = ticks["0/1"], ticks["sure"]
    np.testing.assert_array_equal(a.command, b.command)
    assert (a.class_index, a.plausible, a.total_limit) == (b.class_index, b.plausible, b.total_limit) == (
        7, 1 << 7, limits.row("heavy-soft-slippery", "sponge").total_max)


@pytest.mark.parametrize("bad", [np.nan, 1.5, -0.2])
def test_bad_probabilities_put_the_cautious_row_over_every_class_in_force(layout, limits, kinematics, bad):
    """NaN or a value outside [0, 1]: the labels say nothing, every class is plausible; the
    filter still runs (no fallback) under the cautious row over all 8."""
    labels = LIGHT_SOFT_SLIPPERY.copy()
    labels[2] = bad
    safety, simulator = build(layout, limits, kinematics, Q0 + 0.1, Q0, np.zeros(3 * 384), labels=labels)
    simulator.AdvanceTo(0.02)
    _, status = outputs(safety, simulator)
    assert status[STATUS_SOLVER] == 1 and status[STATUS_FALLBACK] == 0 and status[STATUS_FALLBACKS] == 0
    assert status[STATUS_CLASS] == CLASS_CAUTIOUS and status[STATUS_PLAUSIBLE] == 255
    assert status[STATUS_LIMIT] == limits.cautious_row(CLASS_KEYS).total_max == 4.0


def test_the_confidence_threshold_reaches_the_core(layout, limits, kinematics):
    unsure = np.array([0.6, 0.4, 0.97, 0.03, 0.02, 0.98])
    strict = SafetyCore(layout, limits, kinematics=kinematics)  # 0.9
    lenient = SafetyCore(layout, limits, kinematics=kinematics, label_confidence=0.55)
    assert strict.row_for(unsure).index == CLASS_CAUTIOUS
    assert lenient.row_for(unsure) == (limits.row("light-hard-slippery"), 1, 2)
    # a cautious row takes the filter's own approach rules where a row leaves them unset
    mixed = SafetyCore(layout, limits, kinematics=kinematics, free_finger_speed=0.01, contact_memory=0.5)
    row = mixed.row_for(np.array([0.5, 0.5, 0.5, 0.5, 0.03, 0.97])).row
    assert row.free_finger_speed == 0.01 and row.contact_memory == 0.5 and row.free_finger_ramp == 0.35


def test_hold_input_keeps_the_command_at_the_measured_hand():
    """While ``hold`` is set (the hardware station in fault) the filter follows the measured q
    instead of walking toward the proposal, so release does not jump."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from plant.skin_layout import load_layout
    from safety_qp.system import STATUS_HELD, SafetyFilter

    layout = load_layout("paper-384")
    builder = DiagramBuilder()
    f = builder.AddSystem(SafetyFilter(layout))
    q = np.full(16, 0.3)
    q[12] = 0.5
    for port, value in (("proposal", np.full(16, 1.0)), ("hand.state", np.concatenate([q, np.zeros(16)])),
                        ("hand.tactile", np.zeros(3 * layout.num_taxels)), ("labels", [1, 0, 1, 0, 1, 0]),
                        ("hold", [1.0])):
        src = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(src.get_output_port(), f.GetInputPort(port))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.2)
    context = f.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_allclose(f.GetOutputPort("position_command").Eval(context), q)
    assert f.GetOutputPort("status").Eval(context)[0] == STATUS_HELD
