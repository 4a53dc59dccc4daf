"""Controller (hardware station + ramp) <-> memq LCM <-> emulator (sim station), one process."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hardware_rig import CURL, build_logged_loopback, ramp_value
from plant.hardware_station import HardwareConfig
from plant.lcm_systems import TolerantSkinFrame

DURATION = 2.0


@pytest.fixture(scope="module")
def run():
    config = HardwareConfig(lcm_url="memq://", driver_joint_order="drake_example")
    loop, logs = build_logged_loopback(config)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.setup_context(context)
    simulator.AdvanceTo(DURATION)
    return loop, logs, context


def _out(system, port, context):
    return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(context))


def test_command_reaches_emulated_hand_in_project_order(run):
    loop, logs, context = run
    hw, emu = loop.hardware_system, loop.emulator_system
    sent = _out(hw, "hand.position_commanded", context)
    np.testing.assert_array_equal(sent, CURL)  # within the limits: sent unchanged
    # the emulated driver tracks exactly what was sent (doubles over LCM, order mapped back)
    np.testing.assert_array_equal(_out(emu, "hand.position_commanded", context), CURL)
    t, tracked = logs.at(logs.emulator_commanded, context)
    during = (t > 0.3) & (t < 0.8)
    # commands follow the ramp with at most two publish periods of delay
    err = np.abs(tracked[during] - ramp_value(t[during] - 0.01)).max()
    assert err < 2.1 * np.abs(CURL).max() * 0.01 / 0.8
    # the emulated hand moved toward the command: index, middle, ring flexed
    q = _out(emu, "hand.state", context)[:16]
    assert q[1] > 1.0 and q[5] > 1.0 and q[9] > 1.0


def test_controller_sees_emulated_state_and_skin(run):
    loop, logs, context = run
    hw, emu = loop.hardware_system, loop.emulator_system
    x_hw, x_emu = _out(hw, "hand.state", context), _out(emu, "hand.state", context)
    np.testing.assert_allclose(x_hw[:16], x_emu[:16], atol=2e-3)  # one status period behind
    tactile = _out(hw, "hand.tactile", context)
    assert tactile.shape == (3 * loop.hardware.layout.num_taxels,)
    assert tactile[2::3].sum() > 0.5  # fingers pressing the palm: the skin reads it
    # exactly the last frame the emulated skin sampled (float32 on the wire)
    frame = loop.emulator.systems["skin"].GetMyContextFromRoot(context).get_abstract_state(0).get_value()
    np.testing.assert_array_equal(tactile, frame.values())
    np.testing.assert_allclose(tactile, _out(emu, "hand.tactile", context), atol=0.05)
    assert isinstance(loop.hardware.systems["tactile_subscriber"].get_output_port().Eval(
        loop.hardware.systems["tactile_subscriber"].GetMyContextFromRoot(context)), TolerantSkinFrame)


def test_no_fault_after_start_and_commands_flow_every_period(run):
    loop, logs, context = run
    t, fault = logs.at(logs.fault, context)
    assert fault[0, 0] == 1  # nothing received yet at t = 0
    assert np.all(fault[t > 0.05, 0] == 0)
    assert np.all(fault[t > 0.05, 2] <= 0.003 + 1e-9)  # status age: at most one period
    assert np.all(fault[t > 0.05, 3] <= 0.01 + 1e-9)
    published = loop.hardware.systems["publisher"].num_published
    assert DURATION / 0.01 - 6 <= published <= DURATION / 0.01 + 1
    t, stamp = logs.at(logs.emulator_command_stamp, context)
    assert np.all(stamp[t > 0.05, 2] == 1)
    assert np.all(t[t > 0.05] - stamp[t > 0.05, 1] < 0.0125)  # the last command is recent


def test_station_ports_match_the_sim_station(run):
    loop, _, _ = run
    hw = loop.hardware.diagram
    sim = loop.emulator.station.diagram
    for name in ("hand.state", "hand.tactile", "hand.position_commanded"):
        assert hw.GetOutputPort(name).size() == sim.GetOutputPort(name).size(), name
    assert hw.GetInputPort("hand.position_command").size() == sim.GetInputPort("hand.position_command").size() == 16
    assert hw.GetOutputPort("hardware.fault").size() == 4
    # the kinematics plant is not part of the dynamics: no continuous state anywhere
    assert hw.CreateDefaultContext().num_continuous_states() == 0
    assert loop.hardware.plant.num_positions() == 16
