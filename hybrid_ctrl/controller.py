"""The controller half of the diagram: labels, the proposer and the safety filter.

::

    labels (constant) ----------------------------+
    controller (scripted or policy) -----------> SafetyFilter --> station "hand.position_command"
                 station "hand.state", "hand.tactile" --^   (only when scenario.safety.enabled)

``scenario.controller`` picks the ``controller`` system: ``scripted``, the demonstrator's
:class:`~hybrid_ctrl.scripted.JointTrajectorySource` (keyframes planned for the object's
pose), or ``policy``, the learned prior (:mod:`learned_prior.policy`) loaded from
``scenario.policy`` (closed loop: it reads ``hand.state``, ``hand.tactile`` and the labels
every control period; it never sees the object's pose). Either way the hand starts in the
demonstrator's open posture (:func:`hybrid_ctrl.scripted.open_posture`), where every
demonstration the policy learned from started.

:func:`add_controller` connects only to the station's exported hand ports
(:mod:`plant.ports`), which the sim and the hardware station both export with the same sizes:
it never knows which one it drives.

The labels the filter gets: the object's (from the catalog), or
``scenario.safety.labels_override`` (the wrong-label test); with an override the filter uses
that label row of the limits table alone, without the object's per-name overrides. Either way
they come from the ``labels`` constant source into the filter's ``labels`` input port, which
reads them every tick: a label estimator's probabilities may take the source's place
(:mod:`safety_qp.row_in_force` says which row they put in force). The labels
the controller plans with: the object's, or ``scenario.controller_labels_override``
(:func:`planning_spec`). The two overrides are independent, so the paper's wrong-label test is
"controller told wrong labels, filter told the true ones".
"""

import dataclasses
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, MatrixGain

from hybrid_ctrl.disturbance import CommandDisturbance
from hybrid_ctrl.expert import StateExpert
from hybrid_ctrl.scenario import Scenario
from hybrid_ctrl.takeover import TakeoverSwitch
from hybrid_ctrl.scripted import JointTrajectorySource, open_posture, scripted_keyframes
from learned_prior.policy import policy_system
from plant import ports
from plant.labels import labels_from_names
from plant.objects import ObjectSpec
from plant.station import hand_root_pose
from safety_qp.limits import LimitsTable, load_limits
from safety_qp.meshcat_safety import SafetyVisualizer
from safety_qp.system import SafetyFilter


@dataclass
class ControllerHandles:
    """What :func:`add_controller` added to the builder."""

    controller: object  # the proposal source (JointTrajectorySource or the policy system)
    labels: object  # ConstantVectorSource of the 6 labels, or the LabelEstimatorSystem (labels: estimated)
    safety: Optional[object]  # safety_qp.system.SafetyFilter, or None (safety disabled)
    visualizer: Optional[object]  # safety_qp.meshcat_safety.SafetyVisualizer, or None
    proposal: object  # output port: the proposed joint targets
    command: object  # output port connected to the station's hand.position_command
    label_values: np.ndarray  # (6,) what the labels source gives (0.5 each: estimated before contact, unknown)
    limits_object: Optional[str]  # the object name the filter's per-object overrides use
    initial_positions: np.ndarray  # (16,) the hand's start: the trajectory's first knot (open posture)
    ik_converged: Optional[bool]  # None for the policy (it plans nothing)
    keyframes: Tuple[list, list] = field(default_factory=lambda: ([], []))  # (times, knots)
    # output port: what a recorded trajectory stores as its label q_commanded instead of the command
    # the hand got: the demonstrator's own command under scripted.command_noise, or the re-planning
    # demonstrator's under expert_labels (DAgger); None: the command the hand got
    label_command: Optional[object] = None
    expert: Optional[object] = None  # hybrid_ctrl.expert.StateExpert where one is in the diagram


    def status_ports(self) -> Dict[str, object]:
        """The controller half's status outputs to log: ``safety.status``, ``policy.status``."""
        out = {}
        if self.safety is not None:
            out["safety.status"] = self.safety.GetOutputPort("status")
        if self.controller.HasOutputPort("status"):
            out["policy.status"] = self.controller.GetOutputPort("status")
        if self.expert is not None:
            out["expert.phase"] = self.expert.GetOutputPort("phase")
        if self.labels.HasOutputPort("status"):  # the label estimator
            out["labels.status"] = self.labels.GetOutputPort("status")
            out["labels.labels"] = self.labels.GetOutputPort("labels")
        return out


def controller_labels(scenario: Scenario, spec: ObjectSpec, source: str = "<scenario>"
                      ) -> Tuple[np.ndarray, Optional[str]]:
    """(labels the filter is told, object name for the per-object limits)."""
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


def labels_ahead(scenario: Scenario) -> bool:
    """Whether a recorded trajectory's ``q_commanded`` is the expert's label of each visited
    state (:class:`hybrid_ctrl.expert.StateExpert`'s ``label``: its command, or its command
    ``expert.label_horizon`` ahead) rather than a command the hand got: with ``expert_labels``
    and whenever the expert drives. Such a target takes no further time shift."""
    return bool(scenario.expert_labels or scenario.controller == "expert")


def load_safety_limits(scenario: Scenario) -> LimitsTable:
    """The limits table the scenario's filter uses (the shipped one when ``safety.limits`` is
    empty): the one table :func:`safety_qp.limits.load_limits` keeps for that file, the same
    object scenario validation and the filter got (the file is parsed once)."""
    return load_limits(scenario.safety.limits or None)


def check_station(station_diagram, layout) -> None:
    """ValueError unless ``station_diagram`` exports the hand ports with the sizes for ``layout``."""
    for name, size in ports.port_sizes(layout.num_taxels).items():
        is_input = name == ports.HAND_POSITION_COMMAND
        has = station_diagram.HasInputPort(name) if is_input else station_diagram.HasOutputPort(name)
        if not has:
            raise ValueError(f"station {station_diagram.get_name()!r} exports no port {name!r}")
        port = station_diagram.GetInputPort(name) if is_input else station_diagram.GetOutputPort(name)
        if port.size() != size:
            raise ValueError(f"station port {name!r} has size {port.size()}, expected {size} "
                             f"(layout {layout.name}: {layout.num_taxels} taxels)")


def add_controller(builder: DiagramBuilder, station_diagram, scenario: Scenario, spec: ObjectSpec,
                   object_pose_xy_yaw: Sequence[float], layout, meshcat=None, noise_seed: int = 0) -> ControllerHandles:
    """Add the controller half for ``scenario`` to ``builder`` and drive ``station_diagram``.

    ``station_diagram``: the station as a system already in ``builder`` (sim or hardware);
    ``spec``: the object (the controller is told :func:`planning_spec`'s labels);
    ``object_pose_xy_yaw``: (x, y, yaw deg) the scripted demonstrator plans for (unused by the
    policy); ``layout``: the station's skin layout. Systems added (by name): ``controller``,
    ``labels`` (``controller_labels`` too for a policy told other labels than the filter), and
    with ``scenario.safety.enabled`` ``safety_filter`` (plus ``safety_visualizer`` when
    ``meshcat`` is given). With ``scenario.scripted.command_noise`` > 0 a
    ``command_disturbance`` (seeded by ``noise_seed``) disturbs the demonstrator's command
    before the filter and the station; ``label_command`` is then the demonstrator's own output.
    With ``scenario.expert_labels`` an ``expert`` (:class:`hybrid_ctrl.expert.ReplanningDemonstrator`)
    reads the station's ``object.state`` and ``label_command`` is its command for each visited state."""
    check_station(station_diagram, layout)
    label_values, limits_object = controller_labels(scenario, spec)
    if scenario.labels != "given":  # the filter knows neither the labels nor the object
        label_values, limits_object = np.full(6, 0.5), None  # what it reads before it knows anything
    if scenario.labels == "estimated":  # from touch
        labels = _add_label_estimator(builder, station_diagram, scenario, layout)
    else:  # given, or unknown: every class plausible for the filter
        labels = builder.AddNamedSystem("labels", ConstantVectorSource(label_values))
    label_command, expert = None, None
    if scenario.controller == "expert" or scenario.expert_labels or scenario.takeover > 0:
        expert = _add_expert(builder, station_diagram, scenario, spec, layout)
    if scenario.controller == "policy":
        controller = _add_policy(builder, station_diagram, scenario, spec, labels, label_values, layout)
        times, knots, ik_ok = [0.0], [open_posture(scenario.scripted.open_thumb)], None
        proposal = controller.GetOutputPort("proposal")
    elif scenario.controller == "expert":
        controller, proposal = expert, expert.GetOutputPort("joint_targets")
        times, knots, ik_ok = [0.0], [open_posture(scenario.scripted.open_thumb)], None
        label_command = expert.GetOutputPort("label")  # a demonstration's label: the expert's
        if scenario.scripted.command_noise > 0:  # DART noise on the expert's command; its label stays
            proposal = _add_disturbance(builder, scenario, proposal, noise_seed)
    else:
        controller, times, knots, ik_ok = _add_scripted(builder, scenario, spec, object_pose_xy_yaw)
        proposal = controller.get_output_port()
        if scenario.scripted.command_noise > 0:
            label_command, proposal = proposal, _add_disturbance(builder, scenario, proposal, noise_seed)
    if scenario.takeover > 0:  # the scenario's controller until takeover, the expert after
        switch = builder.AddNamedSystem("takeover", TakeoverSwitch(scenario.takeover))
        builder.Connect(proposal, switch.GetInputPort("before"))
        builder.Connect(expert.GetOutputPort("joint_targets"), switch.GetInputPort("after"))
        builder.Connect(switch.GetOutputPort("driver"), expert.GetInputPort("driving"))
        builder.Connect(switch.GetOutputPort("handover"), expert.GetInputPort("handover"))
        proposal = switch.GetOutputPort("command")
    if scenario.expert_labels:
        label_command = expert.GetOutputPort("label")
        if scenario.controller != "expert" and scenario.takeover <= 0:  # it only labels: it watches for good
            watching = builder.AddNamedSystem("expert_watching", ConstantVectorSource([0.0]))
            builder.Connect(watching.get_output_port(), expert.GetInputPort("driving"))
            builder.Connect(proposal, expert.GetInputPort("handover"))
    command, safety, visualizer = proposal, None, None
    if scenario.safety.enabled:
        safety = _add_safety(builder, station_diagram, scenario, layout, limits_object, proposal, labels,
                             np.asarray(knots[0]))
        command = safety.GetOutputPort("position_command")
        if meshcat is not None:
            visualizer = _add_safety_visualizer(builder, station_diagram, scenario, meshcat, safety, proposal, command)
    builder.Connect(command, station_diagram.GetInputPort(ports.HAND_POSITION_COMMAND))
    return ControllerHandles(controller, labels, safety, visualizer, proposal, command, label_values,
                             limits_object, np.asarray(knots[0], float), ik_ok, (times, knots), label_command, expert)


def _add_scripted(builder, scenario: Scenario, spec: ObjectSpec, object_pose_xy_yaw):
    """The demonstrator's keyframes for the object at (x, y, yaw): (system, times, knots, ik_ok)."""
    x, y, yaw = (float(v) for v in object_pose_xy_yaw)
    p_WO = np.array([x, y, spec.half_height])
    times, knots, ik_ok = scripted_keyframes(planning_spec(scenario, spec), p_WO,
                                             scenario.station.hand_height, yaw, scenario.scripted)
    controller = builder.AddNamedSystem("controller", JointTrajectorySource(times, knots, scenario.control_period))
    return controller, times, knots, bool(ik_ok)


def _add_expert(builder, station_diagram, scenario: Scenario, spec: ObjectSpec, layout) -> StateExpert:
    """The state-feedback expert (:class:`hybrid_ctrl.expert.StateExpert`, named ``expert``),
    reading the station's object state, hand state and skin: the controller, the takeover's
    second driver or the labeller of visited states."""
    told = planning_spec(scenario, spec)
    row = load_safety_limits(scenario).for_labels(told.labels, told.name)
    expert = builder.AddNamedSystem("expert", StateExpert(
        told, scenario.station.hand_height, scenario.scripted, scenario.control_period,
        layout.fingers, scenario.expert, (row.finger_max, row.total_max)))
    for name in (ports.OBJECT_STATE, ports.HAND_STATE, ports.HAND_TACTILE):
        builder.Connect(station_diagram.GetOutputPort(name), expert.GetInputPort(name))
    return expert


def _add_disturbance(builder, scenario: Scenario, proposal, noise_seed: int):
    """DART noise on the demonstrator's command (:class:`CommandDisturbance`); -> disturbed port."""
    noise = scenario.scripted
    disturbance = builder.AddNamedSystem("command_disturbance", CommandDisturbance(
        noise.command_noise, noise.command_noise_time, scenario.control_period, scenario.duration, noise_seed))
    builder.Connect(proposal, disturbance.get_input_port())
    return disturbance.get_output_port()


def _add_safety(builder, station_diagram, scenario: Scenario, layout, limits_object, proposal, labels,
                initial_command: np.ndarray) -> SafetyFilter:
    """The filter between ``proposal`` and the station; held while the hardware reports a fault."""
    safety = builder.AddNamedSystem("safety_filter", SafetyFilter.from_config(
        scenario.safety, layout, limits_object, kp=scenario.station.gains.kp, control_period=scenario.control_period,
        initial_command=initial_command))
    builder.Connect(proposal, safety.GetInputPort("proposal"))
    builder.Connect(station_diagram.GetOutputPort(ports.HAND_STATE), safety.GetInputPort(ports.HAND_STATE))
    builder.Connect(station_diagram.GetOutputPort(ports.HAND_TACTILE), safety.GetInputPort(ports.HAND_TACTILE))
    builder.Connect(labels.GetOutputPort("labels") if labels.HasOutputPort("labels") else labels.get_output_port(),
                    safety.GetInputPort("labels"))
    holds = []
    if station_diagram.HasOutputPort(ports.HARDWARE_FAULT):  # hold while the hand is not live
        fault = station_diagram.GetOutputPort(ports.HARDWARE_FAULT)
        flag = builder.AddNamedSystem("fault_flag", MatrixGain(np.eye(1, fault.size())))
        builder.Connect(fault, flag.get_input_port())
        holds.append(flag.get_output_port())
    if labels.HasOutputPort("hold") and scenario.label_estimator.hold > 0:  # wait for the estimate
        holds.append(labels.GetOutputPort("hold"))
    if len(holds) == 1:
        builder.Connect(holds[0], safety.GetInputPort("hold"))
    elif holds:  # either one holds (each is 0 or 1)
        either = builder.AddNamedSystem("hold_either", Adder(len(holds), 1))
        for k, port in enumerate(holds):
            builder.Connect(port, either.get_input_port(k))
        builder.Connect(either.get_output_port(), safety.GetInputPort("hold"))
    return safety


def _add_safety_visualizer(builder, station_diagram, scenario: Scenario, meshcat, safety, proposal, command):
    visualizer = builder.AddNamedSystem("safety_visualizer", SafetyVisualizer(
        meshcat, scenario.control_period, hand_root_pose(scenario.station.hand_height),
        kinematics=safety.core.force_model.kinematics))
    builder.Connect(safety.GetOutputPort("status"), visualizer.GetInputPort("status"))
    builder.Connect(proposal, visualizer.GetInputPort("proposal"))
    builder.Connect(command, visualizer.GetInputPort("position_command"))
    builder.Connect(station_diagram.GetOutputPort(ports.HAND_STATE), visualizer.GetInputPort(ports.HAND_STATE))
    return visualizer


def _add_policy(builder: DiagramBuilder, station_diagram, scenario: Scenario, spec: ObjectSpec, labels,
                label_values: np.ndarray, layout):
    """Add the policy (:func:`learned_prior.policy.policy_system`, named ``controller``) and
    connect its inputs; the labels it reads are the controller's (:func:`planning_spec`), a
    ``controller_labels`` source when they differ from the filter's."""
    policy = builder.AddNamedSystem("controller", policy_system(scenario.policy, layout, scenario.control_period))
    builder.Connect(station_diagram.GetOutputPort(ports.HAND_STATE), policy.GetInputPort(ports.HAND_STATE))
    builder.Connect(station_diagram.GetOutputPort(ports.HAND_TACTILE), policy.GetInputPort(ports.HAND_TACTILE))
    if labels.HasOutputPort("policy_labels"):  # the estimator: its policy_labels output
        builder.Connect(labels.GetOutputPort("policy_labels"), policy.GetInputPort("labels"))
        return policy
    if scenario.labels == "unknown":  # the unsure prior (label_estimator.unsure) or 0.5 for every label
        prior = scenario.label_estimator.unsure
        values = labels_from_names(prior, "<scenario>", "label_estimator.unsure") if prior else np.full(6, 0.5)
        unknown = builder.AddNamedSystem("controller_labels", ConstantVectorSource(np.asarray(values, float)))
        builder.Connect(unknown.get_output_port(), policy.GetInputPort("labels"))
        return policy
    planned = np.asarray(planning_spec(scenario, spec).labels, dtype=float)
    if not np.array_equal(planned, label_values):
        labels = builder.AddNamedSystem("controller_labels", ConstantVectorSource(planned))
    builder.Connect(labels.get_output_port(), policy.GetInputPort("labels"))
    return policy


def _add_label_estimator(builder, station_diagram, scenario: Scenario, layout):
    """The label estimator (:class:`learned_prior.label_system.LabelEstimatorSystem`, named
    ``labels``) reading the station's hand state and skin; latched at the filter's confidence."""
    from learned_prior.label_system import label_estimator_system

    estimator = builder.AddNamedSystem("labels", label_estimator_system(
        scenario.label_estimator, layout, scenario.control_period, scenario.safety.label_confidence))
    for name in (ports.HAND_STATE, ports.HAND_TACTILE):
        builder.Connect(station_diagram.GetOutputPort(name), estimator.GetInputPort(name))
    return estimator
