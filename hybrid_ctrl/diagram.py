"""One function that builds the whole Diagram of a scenario, for either station type.

:func:`build_diagram` (in the spirit of ``manipulation.station.MakeHardwareStation``) adds the
station the scenario names and the controller half (:func:`hybrid_ctrl.controller.add_controller`)
and logs the ports a summary needs::

    station_type: sim       sim station (plant.station) <-- controller half
    station_type: hardware  hardware station (plant.hardware_station, LCM) <-- controller half
    loopback=True           hardware station <-- LCM --> emulator (the sim station behind the
                            driver's channels), all in one Diagram: the hardware path in one process

The controller half never knows which station it drives: both export the hand ports of
:mod:`plant.ports` with the same sizes.
"""

from dataclasses import dataclass, field
from typing import Callable, Dict, Optional, Tuple

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from hybrid_ctrl.controller import ControllerHandles, add_controller
from hybrid_ctrl.scenario import Scenario
from plant import ports
from plant.hardware_emulator import build_hardware_emulator, emulator_context_setup
from plant.hardware_station import build_hardware_station
from plant.lcm_systems import open_lcm
from plant.objects import ObjectSpec, load_catalog
from plant.skin_layout import load_layout
from plant.station import build_sim_station

SIM_LOGGED = (ports.HAND_TACTILE, ports.OBJECT_STATE, ports.OBJECT_PENETRATION, ports.HAND_STATE,
              ports.HAND_POSITION_COMMANDED, ports.HAND_UNSENSED_EXTERNAL_FORCE)
HARDWARE_LOGGED = (ports.HAND_STATE, ports.HAND_TACTILE, ports.HAND_POSITION_COMMANDED, ports.HARDWARE_FAULT)


@dataclass
class HybridDiagram:
    """The built Diagram and the handles a runner needs.

    ``station``: the :class:`plant.station.SimStation` or
    :class:`plant.hardware_station.HardwareStation` the controller drives; ``emulator``: the
    :class:`plant.hardware_emulator.HardwareEmulator` of a loopback (else None);
    ``object_pose``: (x, y, yaw deg) the object starts at (sim) or is planned for (hardware);
    ``logs``: a VectorLogSink per logged port at the control period, by port name."""

    diagram: object
    scenario: Scenario
    spec: ObjectSpec
    layout: object
    station: object
    station_system: object
    controller: ControllerHandles
    object_pose: Tuple[float, float, float]
    trial: int = 0
    emulator: Optional[object] = None
    emulator_system: Optional[object] = None
    logs: Dict[str, VectorLogSink] = field(default_factory=dict)

    @property
    def station_type(self) -> str:
        return self.scenario.station_type

    @property
    def hardware(self):
        """The hardware station (hardware and loopback diagrams)."""
        return self.station

    @property
    def hardware_system(self):
        return self.station_system

    def setup_context(self, root_context) -> None:
        """Place the object and the hand at their start in ``root_context`` (sim, loopback);
        on the real hardware there is nothing to set."""
        x, y, yaw = self.object_pose
        q0 = self.controller.initial_positions
        if self.emulator is not None:
            emulator_context_setup(self.emulator, root_context, (x, y), yaw)
            self.emulator.station.set_hand_positions(root_context, q0)
        elif self.station_type == "sim":
            self.station.set_object_pose(root_context, x, y, yaw)
            self.station.set_hand_positions(root_context, q0)

    def log(self, name: str, root_context) -> np.ndarray:
        """The logged samples of port ``name``, (size, T)."""
        return self.logs[name].FindLog(root_context).data()

    def log_times(self, root_context) -> np.ndarray:
        return self.logs[ports.HAND_STATE].FindLog(root_context).sample_times()


def scenario_object(scenario: Scenario) -> ObjectSpec:
    """The scenario's object from its catalog (``station.catalog``, else the built-in one)."""
    return load_catalog(scenario.station.catalog or None).get(scenario.station.object)


def nominal_object_pose(scenario: Scenario) -> Tuple[float, float, float]:
    """(x, y, yaw deg) of the object as configured, without the randomisation."""
    st = scenario.station
    return float(st.object_position[0]), float(st.object_position[1]), float(st.object_yaw)


def hardware_layout(scenario: Scenario):
    """The skin layout of the hardware station (``hardware.skin_layout``, else the station's)."""
    return load_layout(scenario.hardware.skin_layout or scenario.station.skin_layout)


def add_logs(builder: DiagramBuilder, sources: Dict[str, object], period: float) -> Dict[str, VectorLogSink]:
    """A VectorLogSink at ``period`` on each output port of ``sources`` ({name: port})."""
    logs = {}
    for name, port in sources.items():
        sink = builder.AddNamedSystem(f"log:{name}", VectorLogSink(port.size(), period))
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    return logs


def build_diagram(scenario: Scenario, meshcat=None, lcm=None, *, trial: int = 0, loopback: bool = False,
                  extra: Optional[Callable] = None) -> HybridDiagram:
    """The whole Diagram of ``scenario``: its station (``scenario.station_type``), the
    controller half, and logs at the control period.

    ``trial``: the pose draw of the sim object (``scenario.randomization``); the hardware plans
    for the configured pose. ``lcm``: the hardware station's LCM (default
    ``DrakeLcm(scenario.hardware.lcm_url)``). ``loopback``: the hardware station talks over
    ``lcm`` to an emulator in the same Diagram (``scenario.emulator``). ``extra(builder,
    station_system, emulator_system)`` may add systems (more logs) before the build."""
    hardware = loopback or scenario.station_type == "hardware"
    builder = DiagramBuilder()
    emulator = emulator_system = None
    if hardware:
        lcm = lcm if lcm is not None else open_lcm(scenario.hardware.lcm_url)
        layout = hardware_layout(scenario)
        if loopback:
            emulator = build_hardware_emulator(None, scenario.hardware, lcm, scenario.emulator, scenario.station)
            emulator_system = builder.AddNamedSystem("emulator", emulator.diagram)
        station = build_hardware_station(scenario.hardware, None if loopback else meshcat, lcm=lcm, layout=layout)
        spec = emulator.station.object_spec if loopback else scenario_object(scenario)
        pose, logged = nominal_object_pose(scenario), HARDWARE_LOGGED
    else:
        station = build_sim_station(scenario.station, meshcat=meshcat)
        layout, spec = station.layout, station.object_spec
        st = scenario.station
        pose, logged = scenario.randomization.sample(spec, st.object_position, st.object_yaw, trial), SIM_LOGGED
    station_system = builder.AddNamedSystem("station", station.diagram)
    handles = add_controller(builder, station_system, scenario, spec, pose, layout, meshcat,
                             noise_seed=1_000_003 * scenario.randomization.seed + trial)
    sources = {name: station_system.GetOutputPort(name) for name in logged if station_system.HasOutputPort(name)}
    sources.update(handles.status_ports())
    if handles.label_command is not None:
        sources["controller.label_command"] = handles.label_command
    logs = add_logs(builder, sources, scenario.control_period)
    if extra is not None:
        extra(builder, station_system, emulator_system)
    diagram = builder.Build()
    diagram.set_name("hardware_loopback" if loopback else f"{scenario.station_type}_hybrid_controller")
    return HybridDiagram(diagram, scenario, spec, layout, station, station_system, handles,
                         tuple(float(v) for v in pose), trial, emulator, emulator_system, logs)
