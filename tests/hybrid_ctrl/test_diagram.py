"""add_controller: one controller half for the sim and the hardware station; the safety filter in
the loop of a short episode; wrong labels; the Meshcat markers of the filter."""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hybrid_ctrl.controller import add_controller
from hybrid_ctrl.diagram import nominal_object_pose
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import Scenario, SafetyConfig, validate
from plant.hardware_station import HardwareConfig, build_hardware_station
from plant.station import build_sim_station
from safety_qp.limits import ALL_KEYS
from safety_qp.system import STATUS_CLASS, STATUS_LIMIT, STATUS_SIZE, STATUS_HELD, STATUS_SOLVER

CONTROLLER_SYSTEMS = ("controller", "labels", "safety_filter")


def _scenario(**safety):
    scenario = Scenario()
    scenario.station.object = "sponge"
    scenario.recording = False
    scenario.safety = SafetyConfig(enabled=True, **safety)
    return validate(scenario, "test")


@pytest.fixture
def sim_station():  # a station diagram goes into one diagram only: a new one per test
    return build_sim_station(_scenario().station)


@pytest.fixture
def hardware_station(sim_station):
    return build_hardware_station(HardwareConfig(lcm_url="memq://"), lcm=DrakeLcm("memq://"), layout=sim_station.layout)


def _controller_diagram(station_diagram, layout, scenario, spec):
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station_diagram)
    handles = add_controller(builder, station_diagram, scenario, spec, nominal_object_pose(scenario), layout)
    return builder.Build(), handles


def _ports(system):
    return ({system.get_input_port(i).get_name(): system.get_input_port(i).size()
             for i in range(system.num_input_ports())},
            {system.get_output_port(i).get_name(): system.get_output_port(i).size()
             for i in range(system.num_output_ports())})


def _connections(diagram):
    """{(system, input port): (system, output port)} among the controller half and the station."""
    out = {}
    for (dst, iport), (src, oport) in diagram.connection_map().items():
        a, b = dst.get_name(), src.get_name()
        out[(a, dst.get_input_port(iport).get_name())] = (b, src.get_output_port(oport).get_name())
    return out


def test_same_controller_half_on_both_stations(sim_station, hardware_station):
    scenario = _scenario()
    spec = sim_station.object_spec
    sim_diagram, sim = _controller_diagram(sim_station.diagram, sim_station.layout, scenario, spec)
    hw_diagram, hw = _controller_diagram(hardware_station.diagram, hardware_station.layout, scenario, spec)
    for name in CONTROLLER_SYSTEMS:
        assert _ports(sim_diagram.GetSubsystemByName(name)) == _ports(hw_diagram.GetSubsystemByName(name)), name
    # wired identically, to the station's exported port names only; the hardware station's
    # fault flag also holds the filter while the hand is not live
    hw_connections = _connections(hw_diagram)
    assert hw_connections.pop(("safety_filter", "hold")) == ("fault_flag", "y0")
    assert hw_connections.pop(("fault_flag", "u0")) == ("station", "hardware.fault")
    assert _connections(sim_diagram) == hw_connections == {
        ("safety_filter", "proposal"): ("controller", "joint_targets"),
        ("safety_filter", "hand.state"): ("station", "hand.state"),
        ("safety_filter", "hand.tactile"): ("station", "hand.tactile"),
        ("safety_filter", "labels"): ("labels", "y0"),
        ("station", "hand.position_command"): ("safety_filter", "position_command"),
    }
    # same behaviour: the same proposals, and the filter ticks on both
    results = []
    for diagram, handles in ((sim_diagram, sim), (hw_diagram, hw)):
        simulator = Simulator(diagram)
        simulator.Initialize()
        simulator.AdvanceTo(0.6)
        context = simulator.get_context()
        safety_context = handles.safety.GetMyContextFromRoot(context)
        status = handles.safety.GetOutputPort("status").Eval(safety_context)
        # no hand answers the hardware station here: its fault holds the filter
        assert status[STATUS_SOLVER] == (1 if handles is sim else STATUS_HELD)
        results.append(handles.proposal.Eval(handles.controller.GetMyContextFromRoot(context)))
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(sim.label_values, hw.label_values)


def test_without_safety_the_proposal_drives_the_station(sim_station):
    scenario = _scenario()
    scenario.safety.enabled = False
    diagram, handles = _controller_diagram(sim_station.diagram, sim_station.layout, scenario,
                                           sim_station.object_spec)
    assert handles.safety is None and handles.command is handles.proposal
    assert not diagram.HasSubsystemNamed("safety_filter")
    assert _connections(diagram) == {("station", "hand.position_command"): ("controller", "joint_targets")}


def test_a_station_without_the_ports_is_refused(sim_station):
    builder = DiagramBuilder()
    other = builder.AddNamedSystem("not_a_station", ConstantVectorSource(np.zeros(3)))
    with pytest.raises(ValueError, match="exports no port 'hand.state'"):
        add_controller(builder, other, _scenario(), sim_station.object_spec, (0.095, 0, 0), sim_station.layout)


def test_wrong_labels_select_that_row(sim_station):
    scenario = _scenario(labels_override=["heavy", "hard", "slippery"])
    diagram, handles = _controller_diagram(sim_station.diagram, sim_station.layout, scenario,
                                           sim_station.object_spec)
    np.testing.assert_array_equal(handles.label_values, [0, 1, 1, 0, 0, 1])
    assert handles.limits_object is None  # the sponge's own overrides do not apply
    simulator = Simulator(diagram)
    sim_station.set_hand_positions(simulator.get_mutable_context(), handles.initial_positions)
    simulator.AdvanceTo(0.03)
    status = handles.safety.GetOutputPort("status").Eval(handles.safety.GetMyContextFromRoot(simulator.get_context()))
    assert status[STATUS_CLASS] == ALL_KEYS.index("heavy-hard-slippery")
    assert status[STATUS_LIMIT] == 15.0  # the heavy-hard-slippery row of the shipped table


@pytest.fixture(scope="module")
def safe_episode():
    """3.5 s of the scripted pinch on the sponge with the filter in the loop, and a Meshcat."""
    from plant.meshcat_skin import start_meshcat

    meshcat = start_meshcat()
    scenario = _scenario()
    scenario.duration = 3.5
    return run_episode(scenario, meshcat=meshcat), meshcat


def test_safety_episode_fills_the_summary(safe_episode):
    summary, _ = safe_episode
    assert summary["safety_enabled"] is True
    assert summary["safety_ticks"] == 350  # one status per control step
    assert summary["safety_fallbacks"] == 0
    assert 0.0 <= summary["safety_clamped_fraction"] <= 1.0
    assert summary["safety_limits_row"] == "light-soft-non_slippery"
    assert summary["safety_total_limit"] == 3.0  # the sponge's override in limits.yaml
    ratio = summary["peak_total_normal_force"] / summary["safety_total_limit"]
    assert summary["safety_max_force_ratio"] == pytest.approx(ratio)
    assert 0.0 < summary["safety_max_force_ratio"] < 1.0  # the pinch touches, under the limit
    for key in ("lift", "peak_total_normal_force", "ik_converged", "final_pose"):  # unchanged keys
        assert key in summary


def test_meshcat_shows_the_filter(safe_episode):
    summary, meshcat = safe_episode
    for path in ("/safety/status/ok", "/safety/status/clamped", "/safety/status/fallback",
                 "/safety/fingers/index/clamped", "/safety/fingers/thumb/limited"):
        assert meshcat.HasPath(path), path


def test_episode_without_safety_reports_the_ratio_only():
    scenario = _scenario()
    scenario.safety.enabled = False
    scenario.duration = 0.1
    summary = run_episode(scenario)
    assert summary["safety_enabled"] is False
    assert summary["safety_fallbacks"] is None and summary["safety_clamped_fraction"] is None
    assert summary["safety_total_limit"] == 3.0 and summary["safety_max_force_ratio"] >= 0.0


# ----------------------------------------------------------------------------- the markers

def _visible(meshcat, path) -> bool:
    return meshcat._GetPackedProperty(path, "visible")[-1:] == b"\xc3"  # msgpack true


def _marker_diagram(meshcat, status, proposal, command):
    from safety_qp.meshcat_safety import SafetyVisualizer

    builder = DiagramBuilder()
    viz = builder.AddSystem(SafetyVisualizer(meshcat, 0.01))
    for name, value in (("status", status), ("proposal", proposal), ("position_command", command),
                        ("hand.state", np.zeros(32))):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(source.get_output_port(), viz.GetInputPort(name))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.015)
    return viz


@pytest.mark.parametrize("clamped", [1.0, 0.0])
def test_markers_colour_the_fingers_the_filter_changed(clamped):
    from plant.meshcat_skin import start_meshcat

    meshcat = start_meshcat()
    status = np.zeros(STATUS_SIZE)
    status[STATUS_SOLVER], status[3] = 1, clamped
    proposal = np.full(16, 0.3)
    command = proposal.copy()
    command[13] -= 0.05  # the thumb held back
    viz = _marker_diagram(meshcat, status, proposal, command)
    kind = "clamped" if clamped else "limited"
    assert viz.shown == {"index": "", "middle": "", "ring": "", "thumb": kind,
                         "status": "clamped" if clamped else "ok"}
    assert _visible(meshcat, f"/safety/fingers/thumb/{kind}")
    assert not _visible(meshcat, "/safety/fingers/index/clamped")
    assert _visible(meshcat, "/safety/status/clamped") == bool(clamped)
    # the publish at t = 0 precedes the first tick (nothing shown); the one at 0.01 follows it
    assert viz.finger_clamps["thumb"] == (1 if clamped else 0)


def test_markers_show_a_fallback():
    from plant.meshcat_skin import start_meshcat

    meshcat = start_meshcat()
    status = np.zeros(STATUS_SIZE)
    status[STATUS_SOLVER], status[1], status[2] = -1, 1, 1
    viz = _marker_diagram(meshcat, status, np.zeros(16), np.zeros(16))
    assert viz.shown["status"] == "fallback" and _visible(meshcat, "/safety/status/fallback")
    assert not _visible(meshcat, "/safety/status/ok")


def test_the_scenario_safety_keys_reach_the_filter(sim_station):
    scenario = _scenario(force_rise_time=0.5, free_finger_speed=0.3, free_finger_engage=0.7, max_joint_speed=4.0,
                         contact_finger_speed=1.5, free_finger_ramp=0.4)
    diagram, handles = _controller_diagram(sim_station.diagram, sim_station.layout, scenario, sim_station.object_spec)
    core = diagram.GetSubsystemByName("safety_filter").core
    assert core.force_rise_time == 0.5 and core.free_finger_engage == 0.7 and core.free_finger_ramp == 0.4
    assert core.free_finger_step == pytest.approx(0.3 * scenario.control_period)
    assert core.qp.settings.rate_limit == pytest.approx(4.0 * scenario.control_period)
    assert core.contact_finger_step == pytest.approx(1.5 * scenario.control_period)
