"""The controller half of the diagram, built by one function for either station.

::

    labels (constant) ----------------------------+
    controller (scripted or policy) -----------> SafetyFilter --> station "hand.position_command"
                 station "hand.state", "hand.tactile" --^   (only when scenario.safety.enabled)

``scenario.controller`` picks the ``controller`` system: ``scripted``, the demonstrator's
:class:`~hybrid_ctrl.scripted.JointTrajectorySource` (open-loop keyframes planned for the
object's pose), or ``policy``, :class:`learned_prior.policy.GcnPolicy` loaded from
``scenario.policy.checkpoint`` (closed loop: it reads ``hand.state``, ``hand.tactile`` and the
labels every control period; it never sees the object's pose). Either way the hand starts in
the demonstrator's open posture (:func:`hybrid_ctrl.scripted.open_posture`), which is where
every demonstration the policy learned from started.

:func:`add_controller` connects only to the station's exported ports ``hand.state``,
``hand.tactile`` and ``hand.position_command``, which the sim station
(:func:`plant.station.build_sim_station`) and the hardware station
(:func:`plant.hardware_station.build_hardware_station`) both export with the same sizes: it
never knows which one it drives. :func:`build_hardware_loopback` is the hardware path in one
process (controller + hardware station <-> LCM <-> emulator), with the same controller half.

The labels the filter gets: the object's (from the catalog), or
``scenario.safety.labels_override`` (the wrong-label test); with an override the filter uses
that label row of the limits table alone, without the object's per-name overrides (it is told
about a different object). The labels the controller plans with: the object's, or
``scenario.controller_labels_override`` (:func:`planning_spec`): the scripted demonstrator then
squeezes as it would for an object with those labels, and the policy reads those labels (from
the ``labels`` source when they equal the filter's, else from a ``controller_labels`` source). The two overrides are independent, so
the paper's wrong-label test is "controller told wrong labels, filter told the true ones".
"""

import dataclasses
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from hybrid_ctrl.scenario import Scenario
from hybrid_ctrl.scripted import JointTrajectorySource, open_posture, scripted_keyframes
from plant.objects import LABEL_NAMES, ObjectSpec, labels_from_names

STATION_PORTS = ("hand.state", "hand.tactile", "hand.position_command")
# the scenario's safety keys that are SafetyCore's keyword arguments of the same name
SAFETY_CORE_KEYS = ("contact_memory", "force_rise_time", "free_finger_speed", "free_finger_engage",
                    "free_finger_ramp", "max_joint_speed", "contact_finger_speed")


@dataclass
class ControllerHandles:
    """What :func:`add_controller` added to the builder."""

    controller: object  # the proposal source (JointTrajectorySource or learned_prior.policy.GcnPolicy)
    labels: object  # ConstantVectorSource of the 6 labels
    safety: Optional[object]  # safety_qp.system.SafetyFilter, or None (safety disabled)
    visualizer: Optional[object]  # safety_qp.meshcat_safety.SafetyVisualizer, or None
    proposal: object  # output port: the proposed joint targets
    command: object  # output port connected to the station's hand.position_command
    label_values: np.ndarray  # (6,) what the labels source gives
    limits_object: Optional[str]  # the object name the filter's per-object overrides use
    initial_positions: np.ndarray  # (16,) the hand's start: the trajectory's first knot (open posture)
    ik_converged: Optional[bool]  # None for the policy (it plans nothing)
    keyframes: Tuple[list, list] = field(default_factory=lambda: ([], []))  # (times, knots)
    undisturbed: Optional[object] = None  # output port: the demonstrator's command before scripted.command_noise

    def status_ports(self) -> Dict[str, object]:
        """The controller half's status outputs to log: ``safety.status``, ``policy.status``."""
        ports = {}
        if self.safety is not None:
            ports["safety.status"] = self.safety.GetOutputPort("status")
        if self.controller.HasOutputPort("status"):
            ports["policy.status"] = self.controller.GetOutputPort("status")
        return ports


def controller_labels(scenario: Scenario, spec: ObjectSpec, source: str = "<scenario>"
                      ) -> Tuple[np.ndarray, Optional[str]]:
    """(labels the controller and filter are told, object name for the per-object limits)."""
    override = scenario.safety.labels_override
    if override:
        return np.array(labels_from_names(override, source, "safety.labels_override")), None
    return np.asarray(spec.labels, dtype=float), spec.name


def planning_spec(scenario: Scenario, spec: ObjectSpec, source: str = "<scenario>") -> ObjectSpec:
    """The object as the controller is told about it: ``spec`` with
    ``scenario.controller_labels_override`` as its labels when that is set (same geometry)."""
    override = scenario.controller_labels_override
    if not override:
        return spec
    return dataclasses.replace(spec, labels=labels_from_names(override, source, "controller_labels_override"))


def load_safety_limits(scenario: Scenario):
    from safety_qp.limits import load_limits

    return load_limits(scenario.safety.limits or None)


def _check_station(station_diagram, layout) -> None:
    sizes = {"hand.state": 32, "hand.tactile": 3 * layout.num_taxels, "hand.position_command": 16}
    for name, size in sizes.items():
        has = station_diagram.HasInputPort(name) if name == "hand.position_command" \
            else station_diagram.HasOutputPort(name)
        if not has:
            raise ValueError(f"station {station_diagram.get_name()!r} exports no port {name!r}")
        port = station_diagram.GetInputPort(name) if name == "hand.position_command" \
            else station_diagram.GetOutputPort(name)
        if port.size() != size:
            raise ValueError(f"station port {name!r} has size {port.size()}, expected {size} "
                             f"(layout {layout.name}: {layout.num_taxels} taxels)")


def add_controller(builder: DiagramBuilder, station_diagram, scenario: Scenario, spec: ObjectSpec,
                   object_pose_xy_yaw: Sequence[float], layout, meshcat=None, noise_seed: int = 0) -> ControllerHandles:
    """Add the controller half for ``scenario`` to ``builder`` and drive ``station_diagram``.

    ``station_diagram``: the station as a system already in ``builder`` (sim or hardware);
    ``spec``: the object (the controller is told :func:`planning_spec`'s labels);
    ``object_pose_xy_yaw``: (x, y, yaw deg) the scripted demonstrator plans for (unused by the
    policy); ``layout``: the station's skin layout. Systems added (by name): ``controller``
    (scripted or policy, per ``scenario.controller``), ``labels`` (``controller_labels`` too
    for a policy told other labels than the filter), and with ``scenario.safety.enabled``
    ``safety_filter`` (plus ``safety_visualizer`` when ``meshcat`` is given). With
    ``scenario.scripted.command_noise`` > 0 a ``command_disturbance``
    (:class:`hybrid_ctrl.disturbance.CommandDisturbance`, seeded by ``noise_seed``) disturbs the
    demonstrator's command before the filter and the station; ``undisturbed`` is then the
    demonstrator's own output (what a demonstration records as its command)."""
    _check_station(station_diagram, layout)
    undisturbed = None
    label_values, limits_object = controller_labels(scenario, spec)
    labels = builder.AddNamedSystem("labels", ConstantVectorSource(label_values))
    if scenario.controller == "policy":
        controller = _add_policy(builder, station_diagram, scenario, spec, layout, labels, label_values)
        times, knots, ik_ok = [0.0], [open_posture()], None
        proposal = controller.GetOutputPort("proposal")
    else:
        x, y, yaw = (float(v) for v in object_pose_xy_yaw)
        p_WO = np.array([x, y, spec.half_height])
        times, knots, ik_ok = scripted_keyframes(planning_spec(scenario, spec), p_WO,
                                                 scenario.station.hand_height, yaw, scenario.scripted)
        ik_ok = bool(ik_ok)
        controller = builder.AddNamedSystem("controller",
                                            JointTrajectorySource(times, knots, scenario.control_period))
        proposal = controller.get_output_port()
        noise = scenario.scripted
        if noise.command_noise > 0:
            from hybrid_ctrl.disturbance import CommandDisturbance

            undisturbed = proposal
            disturbance = builder.AddNamedSystem("command_disturbance", CommandDisturbance(
                noise.command_noise, noise.command_noise_time, scenario.control_period, scenario.duration,
                noise_seed))
            builder.Connect(proposal, disturbance.get_input_port())
            proposal = disturbance.get_output_port()
    command, safety, visualizer = proposal, None, None
    if scenario.safety.enabled:
        from safety_qp.system import SafetyFilter

        safety = builder.AddNamedSystem("safety_filter", SafetyFilter(
            layout, load_safety_limits(scenario), limits_object, horizon=scenario.safety.horizon,
            kp=scenario.station.gains.kp, control_period=scenario.control_period,
            initial_command=np.asarray(knots[0]),
            **{key: getattr(scenario.safety, key) for key in SAFETY_CORE_KEYS}))
        builder.Connect(proposal, safety.GetInputPort("proposal"))
        builder.Connect(station_diagram.GetOutputPort("hand.state"), safety.GetInputPort("hand.state"))
        builder.Connect(station_diagram.GetOutputPort("hand.tactile"), safety.GetInputPort("hand.tactile"))
        builder.Connect(labels.get_output_port(), safety.GetInputPort("labels"))
        if station_diagram.HasOutputPort("hardware.fault"):  # hold while the hand is not live
            from pydrake.systems.primitives import MatrixGain

            fault = station_diagram.GetOutputPort("hardware.fault")
            flag = builder.AddNamedSystem("fault_flag", MatrixGain(np.eye(1, fault.size())))
            builder.Connect(fault, flag.get_input_port())
            builder.Connect(flag.get_output_port(), safety.GetInputPort("hold"))
        command = safety.GetOutputPort("position_command")
        if meshcat is not None:
            from plant.station import hand_root_pose
            from safety_qp.meshcat_safety import SafetyVisualizer

            visualizer = builder.AddNamedSystem("safety_visualizer", SafetyVisualizer(
                meshcat, scenario.control_period, hand_root_pose(scenario.station.hand_height),
                kinematics=safety.core.force_model.kinematics))
            builder.Connect(safety.GetOutputPort("status"), visualizer.GetInputPort("status"))
            builder.Connect(proposal, visualizer.GetInputPort("proposal"))
            builder.Connect(command, visualizer.GetInputPort("position_command"))
            builder.Connect(station_diagram.GetOutputPort("hand.state"), visualizer.GetInputPort("hand.state"))
    builder.Connect(command, station_diagram.GetInputPort("hand.position_command"))
    return ControllerHandles(controller, labels, safety, visualizer, proposal, command, label_values,
                             limits_object, np.asarray(knots[0], float), ik_ok, (times, knots), undisturbed)


def _add_policy(builder: DiagramBuilder, station_diagram, scenario: Scenario, spec: ObjectSpec, layout,
                labels, label_values: np.ndarray):
    """Add the policy (:func:`learned_prior.policy.policy_system`, named ``controller``) and
    connect its inputs; the labels it reads are the controller's (:func:`planning_spec`), a
    ``controller_labels`` source when they differ from the filter's."""
    from learned_prior.policy import policy_system  # torch: heavy, and only a policy needs it

    policy = builder.AddNamedSystem("controller", policy_system(scenario.policy, layout, scenario.control_period))
    planned = np.asarray(planning_spec(scenario, spec).labels, dtype=float)
    if not np.array_equal(planned, label_values):
        labels = builder.AddNamedSystem("controller_labels", ConstantVectorSource(planned))
    builder.Connect(station_diagram.GetOutputPort("hand.state"), policy.GetInputPort("hand.state"))
    builder.Connect(station_diagram.GetOutputPort("hand.tactile"), policy.GetInputPort("hand.tactile"))
    builder.Connect(labels.get_output_port(), policy.GetInputPort("labels"))
    return policy


# ----------------------------------------------------------------------------- logs, summary

def add_logs(builder: DiagramBuilder, sources: Dict[str, object], period: float) -> Dict[str, VectorLogSink]:
    """A VectorLogSink at ``period`` on each output port of ``sources`` ({name: port})."""
    logs = {}
    for name, port in sources.items():
        sink = builder.AddNamedSystem(f"log:{name}", VectorLogSink(port.size(), period))
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    return logs


def safety_summary(scenario: Scenario, spec: ObjectSpec, handles: ControllerHandles,
                   normal_total: np.ndarray, status: Optional[np.ndarray]) -> dict:
    """The summary's safety fields.

    ``normal_total``: (T,) measured total normal force (sum of the taxel normals) at the control
    steps; ``status``: (7, T) the filter's status at the same steps (None: safety disabled).
    ``safety_max_force_ratio`` is max over the steps of measured total / the total limit of the
    labels' row (the row the filter uses; with safety disabled, the row it would use), so runs
    with and without the filter compare."""
    from safety_qp.limits import ALL_KEYS, class_key
    from safety_qp.system import STATUS_CLAMPED, STATUS_FALLBACKS, STATUS_SOLVER

    key = class_key(handles.label_values)
    row = load_safety_limits(scenario).row(key, handles.limits_object)
    normal_total = np.asarray(normal_total, float)
    ratio = float(np.max(normal_total) / row.total_max) if normal_total.size else float("nan")
    out = {
        "safety_enabled": bool(scenario.safety.enabled),
        "safety_labels": [n for n, v in zip(LABEL_NAMES, handles.label_values) if v],
        "controller_labels": planning_spec(scenario, spec).label_names,
        "safety_limits_row": key,
        "safety_limits_class_index": ALL_KEYS.index(key),
        "safety_total_limit": float(row.total_max),
        "safety_max_force_ratio": ratio,
        "safety_fallbacks": None,
        "safety_clamped_fraction": None,
        "safety_ticks": 0,
    }
    if status is not None and status.size:
        ran = status[STATUS_SOLVER] != 0
        out["safety_ticks"] = int(ran.sum())
        out["safety_fallbacks"] = int(status[STATUS_FALLBACKS, -1])
        out["safety_clamped_fraction"] = float(status[STATUS_CLAMPED, ran].mean()) if ran.any() else 0.0
    return out


# ----------------------------------------------------------------------------- hardware path

def nominal_object_pose(scenario: Scenario) -> Tuple[float, float, float]:
    """(x, y, yaw deg) of the object as configured (hardware mode: no randomisation; the
    emulator places its object there too)."""
    st = scenario.station
    return float(st.object_position[0]), float(st.object_position[1]), float(st.object_yaw)


def hardware_layout(scenario: Scenario):
    from plant.skin_layout import load_layout

    return load_layout(scenario.hardware.skin_layout or scenario.station.skin_layout)


def scenario_object(scenario: Scenario) -> ObjectSpec:
    from plant.objects import load_catalog

    return load_catalog(scenario.station.catalog or None).get(scenario.station.object)


@dataclass
class HardwareLoopback:
    """Controller half + hardware station and the emulator in one Diagram over one LCM."""

    diagram: object
    hardware: object  # plant.hardware_station.HardwareStation
    emulator: object  # plant.hardware_emulator.HardwareEmulator
    hardware_system: object
    emulator_system: object
    controller: ControllerHandles
    object_pose: Tuple[float, float, float]

    def setup_context(self, root_context) -> None:
        from plant.hardware_emulator import emulator_context_setup

        x, y, yaw = self.object_pose
        emulator_context_setup(self.emulator, root_context, (x, y), yaw)
        self.emulator.station.set_hand_positions(root_context, self.controller.initial_positions)


def build_hardware_loopback(scenario: Scenario, lcm=None, extra=None) -> HardwareLoopback:
    """The scenario's controller half on the hardware station, talking over LCM
    (``scenario.hardware.lcm_url``, normally ``memq://``) to the emulator running the sim
    station, all in one Diagram. ``extra(builder, hardware_system, emulator_system)`` may add
    logs before the build."""
    from pydrake.lcm import DrakeLcm

    from plant.hardware_emulator import build_hardware_emulator
    from plant.hardware_station import build_hardware_station

    hw_config = scenario.hardware
    lcm = lcm if lcm is not None else DrakeLcm(hw_config.lcm_url)
    emu = build_hardware_emulator(None, hw_config, lcm, scenario.emulator, scenario.station)
    layout = hardware_layout(scenario)
    hardware = build_hardware_station(hw_config, layout, lcm)
    builder = DiagramBuilder()
    emu_sys = builder.AddNamedSystem("emulator", emu.diagram)
    hw_sys = builder.AddNamedSystem("station", hardware.diagram)
    pose = nominal_object_pose(scenario)
    handles = add_controller(builder, hw_sys, scenario, emu.station.object_spec, pose, layout)
    if extra is not None:
        extra(builder, hw_sys, emu_sys)
    diagram = builder.Build()
    diagram.set_name("hardware_loopback")
    return HardwareLoopback(diagram, hardware, emu, hw_sys, emu_sys, handles, pose)


__all__ = ["ControllerHandles", "add_controller", "controller_labels", "planning_spec", "add_logs", "safety_summary",
           "build_hardware_loopback", "HardwareLoopback", "nominal_object_pose", "STATION_PORTS"]
