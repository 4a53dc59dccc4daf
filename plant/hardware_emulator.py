"""The hardware emulator: the sim station behind the hardware's LCM channels.

It plays the hand and the skin for the hardware station (:mod:`plant.hardware_station`)::

    controller diagram (hardware station) <-> LCM <-> emulator (sim station)

- ``command_channel`` (``lcmt_allegro_command``, driver order) -> ``hand.position_command``;
  until the first command the hand holds its initial position, and it keeps tracking the last
  command it got (as the real driver does).
- ``hand.state`` and ``hand.position_commanded`` -> ``status_channel``
  (``lcmt_allegro_status``) every ``status_period`` (3 ms).
- ``hand.tactile`` sampled every ``tactile_period`` (10 ms) -> ``tactile_channel``
  (``lcmt_skin_frame`` with the layout's fingerprint), sent ``tactile_latency`` later.

Fault injection (:class:`FaultWindow`, times in the emulator's clock): ``drop_status`` and
``drop_tactile`` send nothing; ``freeze_tactile`` re-sends the last frame, utime included;
``wrong_fingerprint`` sends frames with another layout fingerprint.
"""


from dataclasses import dataclass, field
from typing import List, Sequence

from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem

from plant import ports
from plant.hardware_station import HardwareConfig, build_hardware_station
from plant.joint_order import joint_order
from plant.lcm_systems import (
    AllegroCommandDecoder,
    AllegroStatus,
    AllegroStatusEncoder,
    GatedLcmPublisher,
    SkinFrameEncoder,
    TolerantCommand,
    open_lcm,
)
from plant.lcm_tactile import lcmt_skin_frame
from plant.station import StationConfig, build_sim_station

FAULT_KINDS = ("drop_status", "drop_tactile", "freeze_tactile", "wrong_fingerprint")


@dataclass
class FaultWindow:
    kind: str = "drop_status"  # one of FAULT_KINDS
    start: float = 0.0  # s
    stop: float = 0.0  # s

    def active(self, t: float) -> bool:
        return self.start <= t < self.stop


@dataclass
class EmulatorConfig:
    """Emulator-only settings (scenario field ``emulator``)."""

    tactile_latency: float = 0.001  # s, frame sampled at k*T, sent this much later
    faults: List[FaultWindow] = field(default_factory=list)

    def validate(self) -> "EmulatorConfig":
        for i, w in enumerate(self.faults):
            if w.kind not in FAULT_KINDS:
                raise ValueError(f"emulator.faults[{i}].kind: unknown {w.kind!r}; known: {', '.join(FAULT_KINDS)}")
        return self


class FaultSchedule(LeafSystem):
    """Time -> ``status_enable``, ``tactile_enable``, ``tactile_freeze``,
    ``tactile_corrupt`` (each 1, 0/1) from a list of :class:`FaultWindow`."""

    def __init__(self, faults: Sequence[FaultWindow]):
        super().__init__()
        self._faults = list(faults)
        for name, kind, invert in (("status_enable", "drop_status", True),
                                   ("tactile_enable", "drop_tactile", True),
                                   ("tactile_freeze", "freeze_tactile", False),
                                   ("tactile_corrupt", "wrong_fingerprint", False)):
            self.DeclareVectorOutputPort(name, 1, self._make(kind, invert),
                                         prerequisites_of_calc={self.time_ticket()})

    def _make(self, kind: str, invert: bool):
        def calc(context, output):
            t = context.get_time()
            on = any(w.kind == kind and w.active(t) for w in self._faults)
            output.SetAtIndex(0, float(on != invert))
        return calc


@dataclass
class HardwareEmulator:
    diagram: object
    station: object  # the SimStation it runs
    config: HardwareConfig
    lcm: object
    systems: dict


def add_hardware_emulator(builder: DiagramBuilder, station, config: HardwareConfig, lcm=None,
                          emulator: EmulatorConfig | None = None) -> dict:
    """Add ``station`` (a built SimStation) and its LCM front end to ``builder``; returns the
    systems by name (``station``: the station's diagram)."""
    config.validate()
    emulator = (emulator or EmulatorConfig()).validate()
    order = joint_order(config.driver_joint_order)
    lcm = lcm if lcm is not None else open_lcm(config.lcm_url)
    layout = station.layout
    builder.AddNamedSystem("emulator_lcm", LcmInterfaceSystem(lcm))
    sim = builder.AddNamedSystem("sim_station", station.diagram)
    faults = builder.AddNamedSystem("fault_schedule", FaultSchedule(emulator.faults))

    command_sub = builder.AddNamedSystem(
        "command_subscriber", LcmSubscriberSystem.Make(config.command_channel, TolerantCommand, lcm))
    command = builder.AddNamedSystem("command_decoder", AllegroCommandDecoder(order))
    builder.Connect(command_sub.get_output_port(), command.get_input_port())
    builder.Connect(command.GetOutputPort("position_command"), sim.GetInputPort(ports.HAND_POSITION_COMMAND))

    status = builder.AddNamedSystem("status_encoder", AllegroStatusEncoder(order))
    builder.Connect(sim.GetOutputPort(ports.HAND_STATE), status.GetInputPort("state"))
    builder.Connect(sim.GetOutputPort(ports.HAND_POSITION_COMMANDED), status.GetInputPort("position_commanded"))
    status_pub = builder.AddNamedSystem("status_publisher", GatedLcmPublisher(
        config.status_channel, lcm, config.status_period, 0.0, AllegroStatus))
    builder.Connect(status.get_output_port(), status_pub.GetInputPort("message"))
    builder.Connect(faults.GetOutputPort("status_enable"), status_pub.GetInputPort("enable"))

    skin = builder.AddNamedSystem("skin_encoder", SkinFrameEncoder(
        layout.name, layout.fingerprint, layout.num_taxels, config.tactile_period))
    builder.Connect(sim.GetOutputPort(ports.HAND_TACTILE), skin.GetInputPort("tactile"))
    builder.Connect(faults.GetOutputPort("tactile_freeze"), skin.GetInputPort("freeze"))
    builder.Connect(faults.GetOutputPort("tactile_corrupt"), skin.GetInputPort("corrupt_fingerprint"))
    tactile_pub = builder.AddNamedSystem("tactile_publisher", GatedLcmPublisher(
        config.tactile_channel, lcm, config.tactile_period, emulator.tactile_latency, lcmt_skin_frame))
    builder.Connect(skin.get_output_port(), tactile_pub.GetInputPort("message"))
    builder.Connect(faults.GetOutputPort("tactile_enable"), tactile_pub.GetInputPort("enable"))
    return dict(station=sim, faults=faults, command_subscriber=command_sub, command=command,
                status=status, status_publisher=status_pub, skin=skin, tactile_publisher=tactile_pub)


def build_hardware_emulator(station=None, config: HardwareConfig | None = None, lcm=None,
                            emulator: EmulatorConfig | None = None,
                            station_config=None) -> HardwareEmulator:
    """The emulator as its own Diagram. ``station``: a built SimStation; None builds one from
    ``station_config`` (a ``plant.station.StationConfig``). For observation only it exports the
    emulated hand's ``hand.state``, ``hand.tactile``, ``hand.position_commanded`` (what the
    emulated driver tracks) and ``emulator.command_stamp`` ([received, utime_s, valid] of the
    last command received)."""
    config = config or HardwareConfig()
    if station is None:
        station = build_sim_station(station_config or StationConfig())
    lcm = lcm if lcm is not None else open_lcm(config.lcm_url)
    builder = DiagramBuilder()
    systems = add_hardware_emulator(builder, station, config, lcm, emulator)
    sim = systems["station"]
    for name in (ports.HAND_STATE, ports.HAND_TACTILE, ports.HAND_POSITION_COMMANDED):
        builder.ExportOutput(sim.GetOutputPort(name), name)
    builder.ExportOutput(systems["command"].GetOutputPort("stamp"), "emulator.command_stamp")
    diagram = builder.Build()
    diagram.set_name("hardware_emulator")
    return HardwareEmulator(diagram, station, config, lcm, systems)


@dataclass
class Loopback:
    """Controller side (hardware station + ``command_source``) and emulator in one Diagram,
    talking over one LCM instance (``memq://`` by default): the hardware path in one process."""

    diagram: object
    hardware: object  # HardwareStation
    emulator: HardwareEmulator
    hardware_system: object  # the hardware station's diagram inside ``diagram``
    emulator_system: object
    extra: object = None  # what ``extra(builder, hardware_system, emulator_system)`` returned

    def setup_context(self, root_context) -> None:
        emulator_context_setup(self.emulator, root_context)


def build_loopback(command_source, config: HardwareConfig | None = None, station_config=None,
                   emulator: EmulatorConfig | None = None, lcm=None, station=None,
                   extra=None) -> Loopback:
    """``command_source``: a System whose output port 0 gives ``hand.position_command``.
    ``extra(builder, hardware_system, emulator_system)``, if given, may add more systems (logs)
    before the build; its result is kept as ``Loopback.extra``."""

    config = config or HardwareConfig()
    lcm = lcm if lcm is not None else open_lcm(config.lcm_url)
    emu = build_hardware_emulator(station, config, lcm, emulator, station_config)
    hardware = build_hardware_station(config, lcm=lcm, layout=emu.station.layout)
    builder = DiagramBuilder()
    emu_sys = builder.AddNamedSystem("emulator", emu.diagram)
    hw_sys = builder.AddNamedSystem("hardware_station", hardware.diagram)
    source = builder.AddNamedSystem("command_source", command_source)
    builder.Connect(source.get_output_port(0), hw_sys.GetInputPort(ports.HAND_POSITION_COMMAND))
    added = extra(builder, hw_sys, emu_sys) if extra is not None else None
    diagram = builder.Build()
    diagram.set_name("hardware_loopback")
    return Loopback(diagram, hardware, emu, hw_sys, emu_sys, added)


def emulator_context_setup(emulator: HardwareEmulator, root_context, object_xy=None,
                           object_yaw: float | None = None) -> None:
    """Place the station's object at its configured pose in ``root_context``."""
    st = emulator.station
    cfg = st.config
    xy = object_xy if object_xy is not None else cfg.object_position
    yaw = cfg.object_yaw if object_yaw is None else object_yaw
    st.set_object_pose(root_context, float(xy[0]), float(xy[1]), float(yaw))


__all__ = ["FaultWindow", "EmulatorConfig", "FaultSchedule", "HardwareEmulator", "Loopback",
           "build_loopback",
           "add_hardware_emulator", "build_hardware_emulator", "emulator_context_setup",
           "FAULT_KINDS"]
