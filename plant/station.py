"""The sim station: the hand palm-down over a desk with one object, its skin, as one Diagram.

Exported ports (the hardware station exports the same hand ports):

=========================  ====  =====================================================
port                       size  meaning
=========================  ====  =====================================================
hand.position_command (in)  16   joint targets joint_0..joint_15 (rad); clamped to the
                                 joint limits, non-finite entries hold their last valid value
hand.state                  32   q then v, joint order
hand.position_commanded     16   the command actually applied (after clamping)
hand.tactile                3N   taxel k at [3k:3k+3] = (shear t1, shear t2, normal), N
hand.unsensed_force         3B   force on each skinned body away from its taxels, world
hand.unsensed_external_force 3B  the part of it from the object or the desk (not the hand itself)
object.state                13   [qw qx qy qz x y z, w_xyz, v_xyz] of the free object
object.penetration           1   deepest penetration of the hand into the object (m)
contact_results, query_object, body_poses: the plant's and scene graph's own outputs
=========================  ====  =====================================================

With ``pull.enabled`` an :class:`plant.object_pull.ObjectPull` drives the plant's
``applied_spatial_force`` input: a force at the object's centre of mass during a window.

World frame: the desk top is z = 0; the hand root is at (0, 0, hand_height), rotated +90 deg
about y, so the fingers point along +x and the pads face down (-z).
"""


import math
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    Box,
    ProximityProperties,
    QueryObject,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from plant import ports
from plant.allegro_figures import NUM_JOINTS
from plant.config import bounded
from plant.hand_model import HandContact, HandIndexing, PdGains, add_hand
from plant.meshcat_skin import add_meshcat
from plant.object_pull import ObjectPullConfig, add_object_pull, pull_direction
from plant.objects import ObjectSpec, add_object, load_catalog
from plant.skin_layout import load_layout
from plant.tactile_skin import SkinConfig, TactileSkin

CONTACT_MODELS = ("point", "hydroelastic_with_fallback", "hydroelastic")


@dataclass
class StationConfig:
    """What the sim station is made of (a part of the scenario YAML)."""

    skin_layout: str = "paper-384"
    object: str = "potato_chip_cylinder"
    catalog: str = ""  # empty: the built-in catalog
    contact_model: str = "hydroelastic_with_fallback"
    time_step: float = bounded(0.005, 1e-4, 0.02, "s")
    hand_height: float = bounded(0.13, 0.05, 0.5, "m")  # hand root above the desk top
    object_position: List[float] = bounded([0.10, 0.0], -0.3, 0.3, "m")  # x, y on the desk
    object_yaw: float = bounded(0.0, -180.0, 180.0, "deg")
    desk_friction: float = bounded(0.5, 0.0, 3.0)
    # Pa; the desk top is compliant hydroelastic, as hard as the catalog's hard objects: against a
    # rigid desk a hard box landing flat at a 5 ms step gains energy (docs/station.md, Numerical stability)
    desk_hydroelastic_modulus: float = bounded(1.0e7, 1e5, 1e10, "Pa")
    object_resolution_hint: float = bounded(0.01, 1e-3, 0.05, "m")  # hydroelastic mesh of the object
    with_skin: bool = True
    skin: SkinConfig = field(default_factory=SkinConfig)
    gains: PdGains = field(default_factory=PdGains)
    hand_contact: HandContact = field(default_factory=HandContact)
    pull: ObjectPullConfig = field(default_factory=ObjectPullConfig)  # a force on the object (disturbance test)


def hand_root_pose(hand_height: float) -> RigidTransform:
    return RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), [0.0, 0.0, hand_height])


class CommandSanitizer(LeafSystem):
    """Joint targets -> the targets applied: clamp to limits, replace non-finite entries by the
    last valid value (initially ``q_hold``), output ``position_commanded`` (16, joint order).

    The station turns that into the PD desired state (``actuator_order``, zero desired velocity)
    with :func:`desired_state_map`, a matrix gain: no Python runs for it at each plant step.
    ``position_commanded`` depends on the command and the last valid value alone, so it is
    computed once per change of either and the periodic update reads it from that port's cache."""

    def __init__(self, lower, upper, actuator_order, q_hold, period: float):
        super().__init__()
        self._lower, self._upper = np.asarray(lower), np.asarray(upper)
        self.actuator_order = np.asarray(actuator_order)
        self._command = self.DeclareVectorInputPort("position_command", NUM_JOINTS)
        self._last = self.DeclareDiscreteState(np.clip(np.asarray(q_hold, float), self._lower, self._upper))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._remember)
        self._commanded_port = self.DeclareVectorOutputPort(
            "position_commanded", NUM_JOINTS, self._commanded,
            prerequisites_of_calc={self.input_port_ticket(self._command.get_index()),
                                   self.discrete_state_ticket(self._last)})

    def sanitized(self, context) -> np.ndarray:
        if not self._command.HasValue(context):
            return context.get_discrete_state(self._last).value().copy()
        raw = self._command.Eval(context)
        if math.isfinite(np.add.reduce(raw)):  # one finite sum vouches for every entry: nothing to replace
            return np.minimum(np.maximum(raw, self._lower), self._upper)  # np.clip's numbers
        last = context.get_discrete_state(self._last).value()
        return np.where(np.isfinite(raw), np.clip(raw, self._lower, self._upper), last)

    def _remember(self, context, state):
        state.get_mutable_vector(self._last).SetFromVector(self._commanded_port.Eval(context))

    def _commanded(self, context, output):
        output.SetFromVector(self.sanitized(context))


class ObjectPenetration(LeafSystem):
    """Deepest penetration of any hand geometry into the object's geometry (m): how far the
    hand squeezes a soft object (the hand's own stiffness is far higher)."""

    def __init__(self, plant, object_body, hand_model):
        super().__init__()
        self._object = set(plant.GetCollisionGeometriesForBody(object_body))
        self._hand = {g for b in plant.GetBodyIndices(hand_model)
                      for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
        self._query = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self.DeclareVectorOutputPort("penetration", 1, self._calc)

    def _calc(self, context, output):
        query = self._query.Eval(context)
        depth = 0.0
        obj, hand = self._object, self._hand  # disjoint: a pair counts when one side is in each
        for pair in query.ComputePointPairPenetration():
            d = pair.depth
            if d > depth:  # only a deeper pair can raise the maximum: its geometries are checked
                a, b = pair.id_A, pair.id_B
                if (a in obj and b in hand) or (b in obj and a in hand):
                    depth = d
        output.SetAtIndex(0, depth)


@dataclass
class SimStation:
    """The built diagram and the handles a runner needs."""

    diagram: object
    plant: object
    scene_graph: object
    hand: object
    object_model: object
    object_body: object
    object_spec: ObjectSpec
    layout: object
    indexing: HandIndexing
    config: StationConfig
    skin: Optional[TactileSkin] = None
    systems: dict = field(default_factory=dict)  # the station's own systems, by role

    # Both setters take the root context of whatever diagram holds the station.
    def set_object_pose(self, context, x: float, y: float, yaw_deg: float, z: float | None = None):
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        height = self.object_spec.half_height if z is None else z
        X = RigidTransform(RollPitchYaw(0, 0, np.radians(yaw_deg)), [x, y, height + 1e-4])
        self.plant.SetFreeBodyPose(plant_context, self.object_body, X)

    def set_hand_positions(self, context, q: np.ndarray):
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        positions = self.plant.GetPositions(plant_context, self.hand)
        positions[self.indexing.q_index - self.indexing.q_index.min()] = q
        self.plant.SetPositions(plant_context, self.hand, positions)


DESK = Box(0.6, 0.6, 0.05)  # the desk's shape ...
X_W_DESK = RigidTransform([0.1, 0.0, -0.025])  # ... and its pose in the world: top at z = 0


def _add_desk(plant, friction: float, hydroelastic_modulus: float):
    """The desk (:data:`DESK` at :data:`X_W_DESK`): a 0.6 x 0.6 x 0.05 m box, top at z = 0, compliant hydroelastic.

    Compliant, not rigid: against a rigid surface the contact normal is that surface's, and in
    the edge regions of a compliant box's pressure field (the field grows away from the nearest
    face) the pressure gradient lies almost in the contact plane. Those faces carry pressure with
    next to no normal stiffness, so SAP applies their force explicitly; a hard box that lands
    flat within one step (penetrating millimetres) is thrown off. Between two compliant fields
    the normal follows the difference of the gradients and every face is stiff along it."""
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, point_stiffness=1e5,
                       friction=CoulombFriction(friction, friction), properties=props)
    AddCompliantHydroelasticProperties(0.05, hydroelastic_modulus, props)
    plant.RegisterCollisionGeometry(plant.world_body(), X_W_DESK, DESK, "desk_collision", props)
    plant.RegisterVisualGeometry(plant.world_body(), X_W_DESK, DESK, "desk_visual", np.array([0.55, 0.45, 0.35, 1.0]))


def _permutation(indices: np.ndarray, size: int) -> np.ndarray:
    P = np.zeros((len(indices), size))
    P[np.arange(len(indices)), indices] = 1.0
    return P


def desired_state_map(actuator_order: np.ndarray, size: int = 2 * NUM_JOINTS) -> MatrixGain:
    """The joint targets (16, joint order) -> the PD desired state (``size``): target k at
    ``actuator_order[k]``, desired velocities 0 (a 0/1 matrix: each entry is its target exactly)."""
    return MatrixGain(_permutation(np.asarray(actuator_order), size).T)


def add_sim_station(builder: DiagramBuilder, config: StationConfig, object_spec: ObjectSpec | None = None):
    """Add the station's systems to ``builder`` (ports not exported). Returns a SimStation
    whose ``diagram`` is None; :func:`build_sim_station` wraps it into its own Diagram."""
    if config.contact_model not in CONTACT_MODELS:
        raise ValueError(f"contact_model {config.contact_model!r}: known: {', '.join(CONTACT_MODELS)}")
    if not (np.isfinite(config.desk_hydroelastic_modulus) and config.desk_hydroelastic_modulus > 0):
        raise ValueError(f"desk_hydroelastic_modulus: expected a positive number (Pa), got {config.desk_hydroelastic_modulus!r}")
    if config.pull.enabled:
        pull_direction(config.pull.direction)  # an unknown direction fails before anything is built
    spec = object_spec or load_catalog(config.catalog or None).get(config.object)
    layout = load_layout(config.skin_layout)
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, contact_model=config.contact_model,
                             discrete_contact_approximation="sap"), builder)
    hand = add_hand(plant, hand_root_pose(config.hand_height), config.hand_contact, config.gains, scene_graph)
    _add_desk(plant, config.desk_friction, config.desk_hydroelastic_modulus)
    object_model, object_body = add_object(plant, spec, config.object_resolution_hint)
    plant.Finalize()
    plant.set_name("plant")
    indexing = HandIndexing(plant, hand)
    q0 = np.clip(np.zeros(NUM_JOINTS), indexing.lower, indexing.upper)
    sanitizer = builder.AddNamedSystem(
        "command_sanitizer",
        CommandSanitizer(indexing.lower, indexing.upper, indexing.actuator_order, q0, config.time_step))
    desired = builder.AddNamedSystem("desired_state", desired_state_map(indexing.actuator_order))
    builder.Connect(sanitizer.GetOutputPort("position_commanded"), desired.get_input_port())
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(hand))
    station = SimStation(None, plant, scene_graph, hand, object_model, object_body, spec, layout,
                         indexing, config)
    x_index = np.concatenate([indexing.q_index, plant.num_positions(hand) + indexing.v_index
                              - indexing.v_index.min()]) - indexing.q_index.min()
    state_map = builder.AddNamedSystem("hand_state_map", MatrixGain(_permutation(x_index, ports.STATE_SIZE)))
    builder.Connect(plant.get_state_output_port(hand), state_map.get_input_port())
    if config.with_skin:
        skin = builder.AddNamedSystem("tactile_skin", TactileSkin(plant, layout, config.skin, hand))
        builder.Connect(plant.get_contact_results_output_port(), skin.GetInputPort("contact_results"))
        builder.Connect(plant.get_body_poses_output_port(), skin.GetInputPort("body_poses"))
        station.skin = skin
    penetration = builder.AddNamedSystem("object_penetration", ObjectPenetration(plant, object_body, hand))
    builder.Connect(scene_graph.get_query_output_port(), penetration.get_input_port())
    station.systems.update(sanitizer=sanitizer, state_map=state_map, penetration=penetration)
    pull = add_object_pull(builder, plant, object_body, config.pull)
    if pull is not None:
        station.systems["pull"] = pull
    return station


def build_sim_station(config: StationConfig | None = None, meshcat=None, *,
                      object_spec: ObjectSpec | None = None) -> SimStation:
    """Build the sim station as a Diagram with the ports in the module docstring."""
    config = config or StationConfig()
    builder = DiagramBuilder()
    station = add_sim_station(builder, config, object_spec)
    s = station.systems
    plant, scene_graph = station.plant, station.scene_graph
    builder.ExportInput(s["sanitizer"].GetInputPort("position_command"), ports.HAND_POSITION_COMMAND)
    builder.ExportOutput(s["state_map"].get_output_port(), ports.HAND_STATE)
    builder.ExportOutput(s["sanitizer"].GetOutputPort("position_commanded"), ports.HAND_POSITION_COMMANDED)
    if station.skin is not None:
        builder.ExportOutput(station.skin.GetOutputPort("tactile"), ports.HAND_TACTILE)
        builder.ExportOutput(station.skin.GetOutputPort("unsensed_force"), ports.HAND_UNSENSED_FORCE)
        builder.ExportOutput(station.skin.GetOutputPort("unsensed_external_force"), ports.HAND_UNSENSED_EXTERNAL_FORCE)
    else:
        zeros = builder.AddNamedSystem("no_skin", ConstantVectorSource(np.zeros(station.layout.num_values)))
        builder.ExportOutput(zeros.get_output_port(), ports.HAND_TACTILE)
    builder.ExportOutput(plant.get_state_output_port(station.object_model), ports.OBJECT_STATE)
    builder.ExportOutput(s["penetration"].get_output_port(), ports.OBJECT_PENETRATION)
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    if meshcat is not None:
        add_meshcat(builder, station, meshcat)
    station.diagram = builder.Build()
    station.diagram.set_name("sim_station")
    return station
