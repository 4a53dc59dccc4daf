"""Hardware mode: the scenario's controller half on the hardware station, paced to the wall clock.

``station_type: hardware`` in a scenario makes :func:`hybrid_ctrl.episode.run_episode` (and so
``hybrid-ctrl simulate``) call :func:`run_hardware_episode`: the hardware station
(:mod:`plant.hardware_station`: LCM status/skin in, command out, watchdogs) + the same
:func:`hybrid_ctrl.diagram.add_controller` as the sim, run by ``make_realtime_simulator``.
The other end of the LCM channels is the real hand's driver, or ``hybrid-ctrl
emulate-hardware --scenario FILE`` (the sim station behind the same channels) in another
process: use a ``udpm://`` URL then (``memq://`` stays inside one process).

The scripted demonstrator plans from the configured object pose (``station.object_position``,
``station.object_yaw``), without the randomisation: the emulator puts its object there.
"""

import time
from dataclasses import asdict
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from hybrid_ctrl import __version__
from hybrid_ctrl.diagram import (add_controller, add_logs, hardware_layout, nominal_object_pose,
                                 safety_summary, scenario_object)
from hybrid_ctrl.episode import policy_summary, write_outputs
from hybrid_ctrl.scenario import Scenario


def build_hardware_diagram(scenario: Scenario, lcm=None, meshcat=None):
    """(diagram, HardwareStation, ControllerHandles, logs) for hardware mode."""
    from plant.hardware_station import build_hardware_station

    layout = hardware_layout(scenario)
    spec = scenario_object(scenario)
    hardware = build_hardware_station(scenario.hardware, layout, lcm, meshcat)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", hardware.diagram)
    handles = add_controller(builder, station, scenario, spec, nominal_object_pose(scenario), layout, meshcat)
    ports = {p: station.GetOutputPort(p) for p in
             ("hand.state", "hand.tactile", "hand.position_commanded", "hardware.fault")}
    ports.update(handles.status_ports())
    logs = add_logs(builder, ports, scenario.control_period)
    diagram = builder.Build()
    diagram.set_name("hardware_controller")
    return diagram, hardware, handles, logs, spec


def run_hardware_episode(scenario: Scenario, out_dir: Optional[Path | str] = None, meshcat=None,
                         lcm=None) -> dict:
    """Run ``scenario`` against the hand (or the emulator) in real time for ``duration`` and
    return the summary; with ``out_dir`` also write ``summary.json`` (and ``recording.html``)."""
    from plant.hardware_station import make_realtime_simulator

    if meshcat is None and (scenario.meshcat or (out_dir is not None and scenario.recording)):
        from plant.meshcat_skin import start_meshcat
        meshcat = start_meshcat()
    diagram, hardware, handles, logs, spec = build_hardware_diagram(scenario, lcm, meshcat)
    simulator = make_realtime_simulator(diagram, scenario.hardware.realtime_rate)
    context = simulator.get_mutable_context()
    if meshcat is not None and scenario.recording:
        meshcat.StartRecording(set_visualizations_while_recording=scenario.meshcat)
    simulator.Initialize()
    hardware.jitter.reset()
    start = time.perf_counter()
    try:
        simulator.AdvanceTo(scenario.duration)
    finally:
        import gc
        gc.unfreeze()
    wall = time.perf_counter() - start

    def log(port):
        return logs[port].FindLog(context).data()

    layout = hardware.layout
    tactile = log("hand.tactile").reshape(layout.num_taxels, 3, -1)
    normal_total = tactile[:, 2, :].sum(0)
    fault = log("hardware.fault")
    q = log("hand.state")[:16]
    summary = {
        "version": __version__,
        "station_type": "hardware",
        "lcm_url": scenario.hardware.lcm_url,
        "object": spec.name,
        "labels": list(spec.labels),
        "label_class": spec.label_class,
        "controller": scenario.controller,
        "skin_layout": layout.name,
        "duration": scenario.duration,
        "sim_time": context.get_time(),
        "wall_time": wall,
        "real_time_factor": context.get_time() / wall if wall > 0 else float("nan"),
        "ik_converged": handles.ik_converged,
        "object_pose_planned": dict(zip(("x", "y", "yaw_deg"), nominal_object_pose(scenario))),
        "loop_jitter": hardware.jitter.stats(),
        "fault_fraction": float(np.mean(fault[0] > 0)) if fault.size else None,
        "commands_published": int(hardware.systems["publisher"].num_published),
        "status_received": bool(np.any(fault[0] == 0)) if fault.size else False,
        "final_q": q[:, -1].tolist() if q.size else None,
        "peak_total_normal_force": float(normal_total.max()) if normal_total.size else 0.0,
        "final_total_normal_force": float(normal_total[-1]) if normal_total.size else 0.0,
        **safety_summary(scenario, spec, handles, normal_total,
                         log("safety.status") if handles.safety is not None else None),
        **policy_summary(scenario, log("policy.status") if scenario.controller == "policy" else None),
        "scenario": asdict(scenario),
    }
    write_outputs(summary, out_dir, meshcat if scenario.recording else None)
    return summary


__all__ = ["build_hardware_diagram", "run_hardware_episode"]
