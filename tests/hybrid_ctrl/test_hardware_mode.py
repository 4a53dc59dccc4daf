"""Hardware mode: the controller half of add_controller (scripted + safety filter) on the
hardware station, over memq:// LCM to the emulator, in one process; and `hybrid-ctrl simulate`
with station_type: hardware (real time, loop jitter in the summary)."""

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import LogVectorOutput

from hybrid_ctrl.diagram import build_diagram
from hybrid_ctrl.scenario import Scenario, SafetyConfig, validate
from plant.hardware_station import HardwareConfig
from safety_qp.system import STATUS_FALLBACKS, STATUS_SOLVER

DURATION = 3.2  # s: open, hover, pre-pinch, into the pinch


def _scenario():
    scenario = Scenario(station_type="hardware", hardware=HardwareConfig(lcm_url="memq://"),
                        safety=SafetyConfig(enabled=True))
    scenario.station.object = "sponge"
    scenario.recording = False
    return validate(scenario, "test")


@pytest.fixture(scope="module")
def run():
    logs = {}

    def add_logs(builder, hw, emu):
        logs["sent"] = LogVectorOutput(hw.GetOutputPort("hand.position_commanded"), builder, 0.01)
        logs["tracked"] = LogVectorOutput(emu.GetOutputPort("hand.position_commanded"), builder, 0.01)
        logs["tactile"] = LogVectorOutput(hw.GetOutputPort("hand.tactile"), builder, 0.01)

    loop = build_diagram(_scenario(), loopback=True, extra=add_logs)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.setup_context(context)
    simulator.AdvanceTo(DURATION)
    return loop, logs, context


def _out(system, port, context):
    return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(context))


def test_the_controller_half_is_the_sim_one(run):
    """Wired exactly as on the sim station (tests/hybrid_ctrl/test_diagram.py)."""
    loop, _, _ = run
    half = {"controller", "labels", "safety_filter"}
    wiring = {}
    for (dst, iport), (src, oport) in loop.diagram.connection_map().items():
        if (dst.get_name() in half or src.get_name() in half) and not dst.get_name().startswith("log:"):
            wiring[(dst.get_name(), dst.get_input_port(iport).get_name())] = \
                (src.get_name(), src.get_output_port(oport).get_name())
    assert wiring == {
        ("safety_filter", "proposal"): ("controller", "joint_targets"),
        ("safety_filter", "hand.state"): ("station", "hand.state"),
        ("safety_filter", "hand.tactile"): ("station", "hand.tactile"),
        ("safety_filter", "labels"): ("labels", "y0"),
        ("station", "hand.position_command"): ("safety_filter", "position_command"),
        ("safety_filter", "hold"): ("fault_flag", "y0"),  # the hardware fault holds the filter
    }
    assert loop.controller.limits_object == "sponge"


def test_scripted_command_reaches_the_emulated_hand(run):
    loop, logs, context = run
    handles = loop.controller
    safe = handles.command.Eval(handles.safety.GetMyContextFromRoot(context))
    proposal = handles.proposal.Eval(handles.controller.GetMyContextFromRoot(context))
    # the filter's command is what the hardware station latched and sent ...
    t, sent = logs["sent"].FindLog(context).sample_times(), logs["sent"].FindLog(context).data()
    _, tracked = logs["tracked"].FindLog(context).sample_times(), logs["tracked"].FindLog(context).data()
    np.testing.assert_array_equal(_out(loop.hardware_system, "hand.position_commanded", context), safe)
    # ... and what the emulated driver tracks (doubles over LCM): the command latched at
    # kT + d/2 goes out at kT + d, so at each log time (k + 1)T both hold tick k's command
    later = t > 0.1
    np.testing.assert_array_equal(tracked[:, later], sent[:, later])
    assert np.ptp(sent[:, later], axis=1).max() > 0.5  # and it moved
    # the filter passes the scripted motion up to its rate limit (2 rad/s: 0.02 rad a tick)
    assert np.abs(safe - proposal).max() < 0.2
    # the emulated hand moved into the pinch: the thumb rotated under the palm
    q = _out(loop.emulator_system, "hand.state", context)[:16]
    assert q[12] > 1.0
    np.testing.assert_allclose(q, safe, atol=0.3)


def test_the_controller_sees_the_emulated_skin(run):
    loop, logs, context = run
    tactile = _out(loop.hardware_system, "hand.tactile", context)
    assert tactile[2::3].sum() > 0.3  # the pinch presses the sponge
    # exactly the last frame the emulated skin sampled (float32 on the wire)
    frame = loop.emulator.systems["skin"].GetMyContextFromRoot(context).get_abstract_state(0).get_value()
    np.testing.assert_array_equal(tactile, frame.values())
    # the filter reads the same skin, and ran every tick without a fallback
    safety = loop.controller.safety
    np.testing.assert_array_equal(safety.GetInputPort("hand.tactile").Eval(safety.GetMyContextFromRoot(context)),
                                  tactile)
    status = _out(safety, "status", context)
    assert status[STATUS_SOLVER] == 1 and status[STATUS_FALLBACKS] == 0
    assert _out(loop.hardware_system, "hardware.fault", context)[0] == 0


def test_simulate_in_hardware_mode_runs_in_real_time(tmp_path, capsys):
    """No hand on the memq:// bus: the watchdog holds, the loop still runs paced and reports, and
    the run is a failure (exit 1) whose verdict says no hand answered."""
    from hybrid_ctrl.cli import main

    path = tmp_path / "hw.yaml"
    path.write_text("station_type: hardware\nstation: {object: sponge}\nsafety: {enabled: true}\n"
                    "hardware: {lcm_url: 'memq://'}\nduration: 0.3\nrecording: false\n")
    assert main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "out")]) == 1
    assert "failed: no hand answered on memq://" in capsys.readouterr().out.splitlines()[-1]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["station_type"] == "hardware" and summary["sim_time"] == pytest.approx(0.3)
    assert summary["wall_time"] >= 0.25  # paced to the wall clock
    jitter = summary["loop_jitter"]
    assert jitter["ticks"] >= 25 and jitter["mean_period_ms"] == pytest.approx(10.0, rel=0.2)
    assert summary["fault_fraction"] == 1.0 and summary["commands_published"] == 0  # nothing heard
    assert summary["safety_enabled"] and summary["safety_ticks"] >= 30
    assert summary["status_received"] is False and "status_missing" in summary["fault_reasons"]


def test_an_lcm_url_that_does_not_open_is_an_error_before_the_loop(tmp_path, capsys):
    from hybrid_ctrl.cli import main

    path = tmp_path / "hw.yaml"
    path.write_text("station_type: hardware\nstation: {object: sponge}\n"
                    "hardware: {lcm_url: 'bogus://x'}\nduration: 0.3\nrecording: false\n")
    assert main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'bogus://x' does not open" in err[0]
    assert main(["emulate-hardware", "--lcm-url", "udpm://300.1.1.1:7667", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not open" in err[0]
    assert not (tmp_path / "out" / "summary.json").exists()
