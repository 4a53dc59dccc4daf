"""The hardware station: the sim station's hand ports, served by LCM instead of physics.

There is no dynamics here: LCM subscribers for the hand status (``lcmt_allegro_status``) and
the skin (``lcmt_skin_frame``, :mod:`plant.lcm_tactile`), a gated publisher for the command
(``lcmt_allegro_command``), watchdogs (:mod:`plant.watchdog`) and a kinematics-only
MultibodyPlant of the hand (``HardwareStation.plant``, for Jacobians; drawn in Meshcat from
the measured positions when a Meshcat is given).

==========================  ====  =====================================================
port                        size  meaning
==========================  ====  =====================================================
hand.position_command (in)   16   joint targets, project order (joint_0 .. joint_15)
hand.state                   32   measured q then v, project order (last received)
hand.tactile                 3N   taxel k at [3k:3k+3] = (shear t1, shear t2, normal), N;
                                  zeros while the frame's layout fingerprint is wrong
hand.position_commanded      16   the command latched for sending (held during a fault)
hardware.fault                4   [fault, reason bits, status age s, tactile age s]
hardware.driver_commanded    16   the target the driver reports tracking (from status)
==========================  ====  =====================================================

Timing, with T = ``publish_period`` and d = ``publish_offset``: the watchdog ticks every
``watchdog_period`` (default: the status period); the command is latched at ``kT + d/2`` and
sent at ``kT + d`` only while ``hardware.fault[0] == 0``, so a controller updating at ``kT``
reaches the wire ``d`` later. Joint vectors on the wire are in ``driver_joint_order``.

Real time: run the diagram with :func:`make_realtime_simulator` (``set_target_realtime_rate``
and a frozen garbage collector); ``HardwareStation.jitter`` (:class:`LoopJitterMonitor`)
reports the control tick's period jitter. Drake paces the start of a step, not a publish, so
every timed send has a pacing event just before it (``plant.lcm_systems.declare_pacing_event``).
LCM is polled once per simulator step: a message waits at most until the next event.
"""


import gc
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem
from pydrake.systems.primitives import MatrixGain
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from plant import ports
from plant.allegro_figures import NUM_JOINTS
from plant.hand_model import HandIndexing, add_hand
from plant.joint_order import JointOrder, joint_order
from plant.lcm_systems import (
    AllegroCommand,
    AllegroCommandEncoder,
    AllegroStatusDecoder,
    GatedLcmPublisher,
    open_lcm,
    SkinFrameDecoder,
    TolerantSkinFrame,
    TolerantStatus,
    declare_pacing_event,
)
from plant.skin_layout import load_layout
from plant.station import hand_root_pose
from plant.watchdog import ChannelClock, HardwareWatchdog, SafeHold, StreamLimits


@dataclass
class HardwareConfig:
    """LCM channels, rates and watchdog limits of the real hand (scenario field ``hardware``).

    Periods in seconds. ``skin_layout`` empty: the station's layout. The emulator reads the
    same config, so both sides agree on channels, rates and joint order."""

    lcm_url: str = "memq://"
    status_channel: str = "ALLEGRO_STATUS"
    command_channel: str = "ALLEGRO_COMMAND"
    tactile_channel: str = "SKIN_FRAME"
    driver_joint_order: str = "drake_example"  # see plant.joint_order
    skin_layout: str = ""
    status_period: float = 0.003  # the hand's CAN cycle
    tactile_period: float = 0.01  # the skin's frame rate
    control_period: float = 0.01  # the controller's period (read by the controller)
    publish_period: float = 0.01  # command publishing
    publish_offset: float = 0.001  # command goes out this long after each publish tick
    watchdog_period: float = 0.0  # 0: status_period
    max_status_age_periods: float = 5.0
    max_status_gap_periods: float = 3.5
    max_tactile_age_periods: float = 5.0
    max_tactile_gap_periods: float = 3.5
    recover_messages: int = 3
    watch_tactile: bool = True
    hand_height: float = 0.13  # m, hand root above the desk (kinematics plant, drawing)
    realtime_rate: float = 1.0

    def status_limits(self) -> StreamLimits:
        return StreamLimits(self.status_period, self.max_status_age_periods,
                            self.max_status_gap_periods, self.recover_messages)

    def tactile_limits(self) -> StreamLimits:
        return StreamLimits(self.tactile_period, self.max_tactile_age_periods,
                            self.max_tactile_gap_periods, self.recover_messages)

    def validate(self) -> "HardwareConfig":
        for key in ("status_period", "tactile_period", "control_period", "publish_period"):
            if not getattr(self, key) > 0:
                raise ValueError(f"hardware.{key}: expected a positive number, got {getattr(self, key)!r}")
        if not 0 <= self.publish_offset < self.publish_period:
            raise ValueError(f"hardware.publish_offset must be in [0, publish_period), got {self.publish_offset}")
        joint_order(self.driver_joint_order)  # raises with the known names
        return self


class LoopJitterMonitor(LeafSystem):
    """Records the wall clock (``time.perf_counter``) at every tick of a periodic publish
    event (period T, with a pacing event), in a ring of ``capacity``. Period jitter
    ``|dt_wall - T|``.

    Diagnostics only: the ring lives in the Python object, not in the Context."""

    def __init__(self, period: float, offset: float = 0.0, capacity: int = 100_000):
        super().__init__()
        self.period = period
        self._times = np.zeros(capacity)
        self._count = 0
        self.DeclarePeriodicPublishEvent(period, offset, self._tick)
        declare_pacing_event(self, period, offset)

    def _tick(self, context):
        self._times[self._count % len(self._times)] = time.perf_counter()
        self._count += 1

    def reset(self) -> None:
        self._count = 0

    def wall_times(self) -> np.ndarray:
        n, cap = self._count, len(self._times)
        if n <= cap:
            return self._times[:n].copy()
        i = n % cap
        return np.concatenate([self._times[i:], self._times[:i]])

    def stats(self, skip: int = 1) -> dict:
        """p50 / p99 / max of the period jitter (ms) over the recorded ticks."""
        t = self.wall_times()[skip:]
        if len(t) < 3:
            return {"ticks": int(len(t)), "p50_ms": float("nan"), "p99_ms": float("nan"),
                    "max_ms": float("nan"), "mean_period_ms": float("nan")}
        jitter = np.abs(np.diff(t) - self.period) * 1e3
        return {"ticks": int(len(t)), "p50_ms": float(np.percentile(jitter, 50)),
                "p99_ms": float(np.percentile(jitter, 99)), "max_ms": float(jitter.max()),
                "mean_period_ms": float(np.mean(np.diff(t)) * 1e3)}


@dataclass
class HardwareStation:
    """The built diagram and the handles a runner needs."""

    diagram: object
    plant: MultibodyPlant  # kinematics only: not part of the diagram's dynamics
    indexing: HandIndexing
    order: JointOrder
    layout: object
    config: HardwareConfig
    lcm: object
    systems: dict = field(default_factory=dict)

    @property
    def jitter(self) -> LoopJitterMonitor:
        return self.systems["jitter"]


def _permutation(indices, size: int) -> np.ndarray:
    P = np.zeros((len(indices), size))
    P[np.arange(len(indices)), indices] = 1.0
    return P


def _kinematics_plant(config: HardwareConfig, scene_graph=None):
    plant = MultibodyPlant(0.0)
    if scene_graph is not None:
        plant.RegisterAsSourceForSceneGraph(scene_graph)
    model = add_hand(plant, hand_root_pose(config.hand_height))
    plant.Finalize()
    plant.set_name("hand_kinematics")
    return plant, model


def _add_meshcat(builder, plant, indexing, scene_graph, q_source, meshcat):
    to_plant = builder.AddNamedSystem(
        "measured_q_to_plant", MatrixGain(_permutation(indexing.q_index, plant.num_positions()).T
                                          @ _permutation(np.arange(NUM_JOINTS), ports.STATE_SIZE)))
    builder.Connect(q_source, to_plant.get_input_port())
    to_pose = builder.AddNamedSystem("measured_hand_pose", MultibodyPositionToGeometryPose(plant))
    builder.Connect(to_plant.get_output_port(), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                   MeshcatVisualizerParams(prefix="hardware"))


def add_hardware_station(builder: DiagramBuilder, config: HardwareConfig, layout, lcm=None,
                         meshcat=None) -> HardwareStation:
    """Add the hardware station's systems to ``builder``; ports are not exported (the
    returned ``systems`` name them). ``layout`` has ``name``, ``num_taxels``, ``fingerprint``
    (a :class:`plant.skin_layout.SkinLayout`). ``lcm`` defaults to ``open_lcm(config.lcm_url)``;
    an ``LcmInterfaceSystem`` polling it is added either way."""
    config.validate()
    order = joint_order(config.driver_joint_order)
    lcm = lcm if lcm is not None else open_lcm(config.lcm_url)
    builder.AddNamedSystem("hardware_lcm", LcmInterfaceSystem(lcm))
    scene_graph = None
    if meshcat is not None:
        scene_graph = builder.AddNamedSystem("hardware_scene_graph", SceneGraph())
    plant, model = _kinematics_plant(config, scene_graph)
    indexing = HandIndexing(plant, model)
    q0 = np.clip(np.zeros(NUM_JOINTS), indexing.lower, indexing.upper)

    status_sub = builder.AddNamedSystem(
        "status_subscriber", LcmSubscriberSystem.Make(config.status_channel, TolerantStatus, lcm))
    status = builder.AddNamedSystem("status_decoder",
                                    AllegroStatusDecoder(order, q0, indexing.lower, indexing.upper))
    builder.Connect(status_sub.get_output_port(), status.get_input_port())
    tactile_sub = builder.AddNamedSystem(
        "tactile_subscriber", LcmSubscriberSystem.Make(config.tactile_channel, TolerantSkinFrame, lcm))
    tactile = builder.AddNamedSystem("tactile_decoder",
                                     SkinFrameDecoder(layout.num_taxels, layout.fingerprint))
    builder.Connect(tactile_sub.get_output_port(), tactile.get_input_port())

    watchdog = builder.AddNamedSystem("watchdog", HardwareWatchdog(
        config.status_limits(), config.tactile_limits(),
        config.watchdog_period or config.status_period, config.watch_tactile, watch_clocks=True))
    builder.Connect(status.GetOutputPort("stamp"), watchdog.GetInputPort("status_stamp"))
    builder.Connect(tactile.GetOutputPort("stamp"), watchdog.GetInputPort("tactile_stamp"))
    clocks = {}
    for stream, channel in (("status", config.status_channel), ("tactile", config.tactile_channel)):
        clocks[stream] = builder.AddNamedSystem(f"{stream}_clock", ChannelClock(
            lcm, channel, config.watchdog_period or config.status_period))
        builder.Connect(clocks[stream].get_output_port(), watchdog.GetInputPort(f"{stream}_clock"))

    hold = builder.AddNamedSystem("safe_hold", SafeHold(
        indexing.lower, indexing.upper, q0, config.publish_period, config.publish_offset / 2))
    builder.Connect(watchdog.GetOutputPort("fault"), hold.GetInputPort("fault"))
    builder.Connect(status.GetOutputPort("state"), hold.GetInputPort("state"))
    encoder = builder.AddNamedSystem("command_encoder", AllegroCommandEncoder(order))
    builder.Connect(hold.GetOutputPort("position_commanded"), encoder.get_input_port())
    publisher = builder.AddNamedSystem("command_publisher", GatedLcmPublisher(
        config.command_channel, lcm, config.publish_period, config.publish_offset,
        AllegroCommand))
    builder.Connect(encoder.get_output_port(), publisher.GetInputPort("message"))
    builder.Connect(hold.GetOutputPort("enable"), publisher.GetInputPort("enable"))
    jitter = builder.AddNamedSystem("loop_jitter", LoopJitterMonitor(config.control_period))
    if meshcat is not None:
        _add_meshcat(builder, plant, indexing, scene_graph, status.GetOutputPort("state"), meshcat)

    systems = dict(status_subscriber=status_sub, status=status, tactile_subscriber=tactile_sub,
                   tactile=tactile, watchdog=watchdog, hold=hold, encoder=encoder,
                   publisher=publisher, jitter=jitter, status_clock=clocks["status"],
                   tactile_clock=clocks["tactile"])
    return HardwareStation(None, plant, indexing, order, layout, config, lcm, systems)


def build_hardware_station(config: Optional[HardwareConfig] = None, meshcat=None, *, lcm=None,
                           layout=None) -> HardwareStation:
    """The hardware station as a Diagram with the ports in the module docstring.

    ``layout``: a SkinLayout or its name; None: ``config.skin_layout`` or ``paper-384``."""
    config = config or HardwareConfig()
    if layout is None or isinstance(layout, str):
        layout = load_layout(layout or config.skin_layout or "paper-384")
    builder = DiagramBuilder()
    station = add_hardware_station(builder, config, layout, lcm, meshcat)
    s = station.systems
    builder.ExportInput(s["hold"].GetInputPort("position_command"), ports.HAND_POSITION_COMMAND)
    builder.ExportOutput(s["status"].GetOutputPort("state"), ports.HAND_STATE)
    builder.ExportOutput(s["tactile"].GetOutputPort("tactile"), ports.HAND_TACTILE)
    builder.ExportOutput(s["hold"].GetOutputPort("position_commanded"), ports.HAND_POSITION_COMMANDED)
    builder.ExportOutput(s["watchdog"].GetOutputPort("fault"), ports.HARDWARE_FAULT)
    builder.ExportOutput(s["status"].GetOutputPort("position_commanded_measured"),
                         ports.HARDWARE_DRIVER_COMMANDED)
    station.diagram = builder.Build()
    station.diagram.set_name("hardware_station")
    return station


def wait_for_status(lcm, channel: str, timeout: float) -> bool:
    """Block until one message arrives on ``channel`` (e.g. the driver or emulator is up), at
    most ``timeout`` seconds; True if one did."""
    seen = []
    lcm.Subscribe(channel, seen.append)
    deadline = time.monotonic() + timeout
    while not seen and time.monotonic() < deadline:
        lcm.HandleSubscriptions(100)
    return bool(seen)


def make_realtime_simulator(diagram, realtime_rate: float = 1.0, freeze_gc: bool = True):
    """A Simulator paced at ``realtime_rate`` (1: wall clock), as hardware mode needs.

    ``freeze_gc``: ``gc.freeze()`` the objects that exist now (the diagram), so the collector's
    passes during the loop stay short (generation-1 passes over the unfrozen heap took 2-4 ms
    here, longer than a tick's budget)."""

    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    if freeze_gc:
        gc.collect()
        gc.freeze()
    return simulator
