"""One episode: build the scenario's diagram, run it, summarise it, write summary.json.

The same runner serves both station types: ``station_type: sim`` advances the physics as
fast as it goes; ``station_type: hardware`` paces the diagram to the wall clock
(:func:`plant.hardware_station.make_realtime_simulator`) against the real hand's driver or
``hybrid-ctrl emulate-hardware`` in another process (a ``udpm://`` URL then; ``memq://``
stays inside one process). The summary is :func:`hybrid_ctrl.summary.episode_summary`.
"""

import gc
import time
from pathlib import Path
from typing import Optional

from pydrake.systems.analysis import Simulator

from hybrid_ctrl.diagram import build_diagram
from hybrid_ctrl.scenario import Scenario
from hybrid_ctrl.summary import FINGER_FORCE_ORDER, episode_summary, trajectory, write_outputs
from plant.hardware_station import make_realtime_simulator
from plant.meshcat_skin import start_meshcat

__all__ = ["run_episode", "FINGER_FORCE_ORDER"]


def run_episode(scenario: Scenario, out_dir: Optional[Path | str] = None, trial: int = 0,
                meshcat=None, record: bool = False, lcm=None) -> dict:
    """Run ``scenario`` once (sim: trial ``trial`` of its pose randomisation) and return the
    summary; with ``out_dir`` also write ``summary.json`` and ``recording.html`` there. With
    ``record`` the summary holds the ``trajectory`` arrays (not written to summary.json)."""
    if meshcat is None and (scenario.meshcat or (out_dir is not None and scenario.recording)):
        meshcat = start_meshcat()
    hd = build_diagram(scenario, meshcat, lcm, trial=trial)
    hardware = scenario.station_type == "hardware"
    simulator = make_realtime_simulator(hd.diagram, scenario.hardware.realtime_rate) if hardware \
        else Simulator(hd.diagram)
    context = simulator.get_mutable_context()
    hd.setup_context(context)
    if meshcat is not None and scenario.recording:
        meshcat.StartRecording(set_visualizations_while_recording=scenario.meshcat)
    simulator.Initialize()
    if hardware:
        hd.hardware.jitter.reset()
    start = time.perf_counter()
    try:
        simulator.AdvanceTo(scenario.duration)
    finally:
        if hardware:  # make_realtime_simulator froze the heap for the loop
            gc.unfreeze()
    wall = time.perf_counter() - start
    summary = episode_summary(hd, context, wall)
    write_outputs(summary, out_dir, meshcat if scenario.recording else None)
    if record:
        summary["trajectory"] = trajectory(hd, context)
    return summary
