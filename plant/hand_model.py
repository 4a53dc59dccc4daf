"""The project's own model of the right Allegro hand, generated from the figures.

:func:`add_hand` builds it in a MultibodyPlant; :func:`hand_sdf` writes the same model as
SDFormat for use elsewhere (``hybrid-ctrl info`` does not need it; tests check both agree).

Geometry: the public description's primitive collision shapes (boxes for the palm and the
phalanges, 12 mm spheres for the fingertips). The skin layouts place their taxels on these
surfaces, so what the skin reads is where the plant makes contact. Inertias are those of
solid primitives of the listed mass (the public table gives masses only).

Joints are position-controlled by Drake's PD-controlled actuators (evaluated implicitly by
the SAP solver, clamped to the 0.7 N*m effort limit). Default gains Kp = 3 N*m/rad,
Kd = 0.1 N*m*s/rad: the gains used on the real hand in learning work (Hora: p = 3, d = 0.1;
the SimLab ROS driver uses about 3.3 N*m/rad), soft enough that a position error of 0.1 rad
presses with 0.3 N*m, well under the effort limit.
"""


from dataclasses import dataclass
from typing import Dict, List, Sequence

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    CollisionFilterDeclaration,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PdControllerGains,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    WeldJoint,
)

from plant import allegro_figures as fig
from plant.config import bounded

MODEL_NAME = "allegro_hand_right"


@dataclass
class HandContact:
    """Contact parameters of the hand's skin surface (silicone over the links)."""

    mu_static: float = bounded(1.0, 0.0, 3.0)
    mu_dynamic: float = bounded(0.9, 0.0, 3.0)
    point_stiffness: float = bounded(2.0e4, 10.0, 1e8, "N/m")
    hunt_crossley_dissipation: float = bounded(5.0, 0.0, 100.0, "s/m")
    hydroelastic_modulus: float = bounded(5.0e6, 1e3, 1e10, "Pa")  # used only for compliant skin
    compliant: bool = False  # False: rigid hydroelastic links
    mesh_resolution_hint: float = bounded(0.006, 1e-3, 0.05, "m")  # hydroelastic mesh of the fingertip spheres


@dataclass
class PdGains:
    """Joint PD gains of the position-controlled actuators."""

    kp: float = bounded(3.0, 0.0, 100.0, "N*m/rad", low_open=True)
    kd: float = bounded(0.1, 0.0, 10.0, "N*m*s/rad")


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{float(v):.10g}" for v in values)


def _inertia(link: fig.LinkFigure) -> tuple:
    m = link.mass
    if link.shape == "sphere":
        r = link.size[0]
        i = 0.4 * m * r * r
        return (i, i, i)
    x, y, z = link.size
    return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)


def _geometry(link: fig.LinkFigure) -> str:
    if link.shape == "sphere":
        return f"<sphere><radius>{link.size[0]:.10g}</radius></sphere>"
    return f"<box><size>{_fmt(link.size)}</size></box>"


def _proximity(contact: HandContact) -> str:
    hydro = (
        f"<drake:compliant_hydroelastic/><drake:hydroelastic_modulus>{contact.hydroelastic_modulus:g}"
        "</drake:hydroelastic_modulus>"
        if contact.compliant
        else "<drake:rigid_hydroelastic/>"
    )
    return (
        "<drake:proximity_properties>"
        f"{hydro}"
        f"<drake:mesh_resolution_hint>{contact.mesh_resolution_hint:g}</drake:mesh_resolution_hint>"
        f"<drake:mu_static>{contact.mu_static:g}</drake:mu_static>"
        f"<drake:mu_dynamic>{contact.mu_dynamic:g}</drake:mu_dynamic>"
        f"<drake:point_contact_stiffness>{contact.point_stiffness:g}</drake:point_contact_stiffness>"
        f"<drake:hunt_crossley_dissipation>{contact.hunt_crossley_dissipation:g}"
        "</drake:hunt_crossley_dissipation>"
        "</drake:proximity_properties>"
    )


# Bodies near the wrist that touch each other by construction (knuckle blocks, thumb base).
_BASE_GROUP = ("palm_link", "link_0", "link_4", "link_8", "link_12", "link_13")


def hand_sdf(contact: HandContact | None = None) -> str:
    """SDFormat 1.9 text of the right Allegro hand built from :mod:`plant.allegro_figures`.

    Frame ``hand_root`` is the wrist; weld it to the world to mount the hand.
    """
    contact = contact or HandContact()
    proximity = _proximity(contact)
    parts: List[str] = [
        '<?xml version="1.0"?>',
        '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">',
        f'<model name="{MODEL_NAME}">',
    ]
    parent_joint: Dict[str, fig.JointFigure] = {j.child: j for j in fig.JOINTS}
    for link in fig.LINKS:
        joint = parent_joint[link.name]
        ixx, iyy, izz = _inertia(link)
        shade = "0.95 0.95 0.95 1" if link.shape == "sphere" else "0.15 0.15 0.15 1"
        if joint.parent == "hand_root":
            pose = f"<pose>{_fmt(joint.xyz)} {_fmt(joint.rpy)}</pose>"
        else:
            pose = f'<pose relative_to="{joint.name}">0 0 0 0 0 0</pose>'
        origin = f"<pose>{_fmt(link.origin)} 0 0 0</pose>"
        parts.append(
            f'<link name="{link.name}">{pose}'
            f"<inertial>{origin}<mass>{link.mass:g}</mass>"
            f"<inertia><ixx>{ixx:.6g}</ixx><iyy>{iyy:.6g}</iyy><izz>{izz:.6g}</izz>"
            "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
            f'<collision name="{link.name}_collision">{origin}'
            f"<geometry>{_geometry(link)}</geometry>{proximity}</collision>"
            f'<visual name="{link.name}_visual">{origin}'
            f"<geometry>{_geometry(link)}</geometry>"
            f"<material><diffuse>{shade}</diffuse></material></visual>"
            "</link>"
        )
    parts.append(
        '<frame name="hand_root" attached_to="palm_link"><pose relative_to="__model__">0 0 0 0 0 0</pose>'
        "</frame>"
    )
    for joint in fig.JOINTS[1:]:
        pose = f'<pose relative_to="{joint.parent}">{_fmt(joint.xyz)} {_fmt(joint.rpy)}</pose>'
        if joint.revolute:
            parts.append(
                f'<joint name="{joint.name}" type="revolute">{pose}'
                f"<parent>{joint.parent}</parent><child>{joint.child}</child>"
                f"<axis><xyz>{_fmt(joint.axis)}</xyz>"
                f"<limit><lower>{joint.lower:g}</lower><upper>{joint.upper:g}</upper>"
                f"<effort>{fig.EFFORT_LIMIT:g}</effort><velocity>{fig.VELOCITY_LIMIT:g}</velocity></limit>"
                f"<dynamics><damping>{fig.DAMPING:g}</damping></dynamics></axis></joint>"
            )
        else:
            parts.append(
                f'<joint name="{joint.name}" type="fixed">{pose}'
                f"<parent>{joint.parent}</parent><child>{joint.child}</child></joint>"
            )
    members = "".join(f"<drake:member>{name}</drake:member>" for name in _BASE_GROUP)
    parts.append(
        f'<drake:collision_filter_group name="wrist_base">{members}'
        "<drake:ignored_collision_filter_group>wrist_base</drake:ignored_collision_filter_group>"
        "</drake:collision_filter_group>"
    )
    parts.append("</model></sdf>")
    return "\n".join(parts)


def _proximity_properties(contact: HandContact):
    props = ProximityProperties()
    AddContactMaterial(dissipation=contact.hunt_crossley_dissipation,
                       point_stiffness=contact.point_stiffness,
                       friction=CoulombFriction(contact.mu_static, contact.mu_dynamic), properties=props)
    if contact.compliant:
        AddCompliantHydroelasticProperties(contact.mesh_resolution_hint, contact.hydroelastic_modulus, props)
    else:
        AddRigidHydroelasticProperties(contact.mesh_resolution_hint, props)
    return props


def _drake_shape(link: fig.LinkFigure):
    return Sphere(link.size[0]) if link.shape == "sphere" else Box(*link.size)


def add_hand(plant, X_WRoot=None, contact: HandContact | None = None, gains: PdGains | None = None,
             scene_graph=None):
    """Build the hand in ``plant`` from the figures (the same model as :func:`hand_sdf`),
    weld ``hand_root`` at ``X_WRoot`` and set the PD gains. Returns the model instance.

    Built through the MultibodyPlant API rather than the parser, so it needs no package map
    (Drake's default map declares a remote package, which fails with networking disabled).
    With ``scene_graph``, collisions among the wrist-side blocks (palm, knuckles, thumb
    base), which touch by construction, are filtered. Call before ``plant.Finalize()``.
    """

    contact = contact or HandContact()
    gains = gains or PdGains()
    model = plant.AddModelInstance(MODEL_NAME)
    props = _proximity_properties(contact)
    registered = plant.geometry_source_is_registered()
    bodies = {}
    for link in fig.LINKS:
        inertia = SpatialInertia.MakeFromCentralInertia(
            link.mass, np.array(link.origin), RotationalInertia(*_inertia(link)))
        body = plant.AddRigidBody(link.name, model, inertia)
        bodies[link.name] = body
        if registered:
            X_BG = RigidTransform(np.array(link.origin))
            shade = [0.95, 0.95, 0.95, 1] if link.shape == "sphere" else [0.15, 0.15, 0.15, 1]
            plant.RegisterCollisionGeometry(body, X_BG, _drake_shape(link), f"{link.name}_collision", props)
            plant.RegisterVisualGeometry(body, X_BG, _drake_shape(link), f"{link.name}_visual", np.array(shade))
    root = plant.AddFrame(FixedOffsetFrame("hand_root", bodies["palm_link"].body_frame(),
                                           RigidTransform(-np.array(fig.JOINTS[0].xyz)), model))
    for joint in fig.JOINTS[1:]:
        X_PJ = RigidTransform(RollPitchYaw(*joint.rpy), np.array(joint.xyz))
        parent = bodies[joint.parent].body_frame()
        child = bodies[joint.child].body_frame()
        if not joint.revolute:
            plant.AddJoint(WeldJoint(joint.name, parent, child, X_PJ))
            continue
        frame = plant.AddFrame(FixedOffsetFrame(f"{joint.name}_origin", parent, X_PJ, model))
        revolute = plant.AddJoint(RevoluteJoint(joint.name, frame, child, np.array(joint.axis, float),
                                                joint.lower, joint.upper, fig.DAMPING))
        revolute.set_velocity_limits([-fig.VELOCITY_LIMIT], [fig.VELOCITY_LIMIT])
        actuator = plant.AddJointActuator(joint.name, revolute, fig.EFFORT_LIMIT)
        actuator.set_controller_gains(PdControllerGains(p=gains.kp, d=gains.kd))
    plant.WeldFrames(plant.world_frame(), root, X_WRoot if X_WRoot is not None else RigidTransform())
    if registered and scene_graph is not None:
        group = plant.CollectRegisteredGeometries([bodies[n] for n in _BASE_GROUP])
        scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(group))
    return model


class HandIndexing:
    """Maps the hand's joints (figure order joint_0 .. joint_15) to plant vectors.

    ``q_index[i]`` / ``v_index[i]`` are the plant's position / velocity indices of joint_i;
    ``actuator_order[i]`` is the index of joint_i in the model instance's actuation vector
    (the order of ``get_desired_state_input_port``).
    """

    def __init__(self, plant, model):
        self.joint_names = list(fig.JOINT_NAMES)
        joints = [plant.GetJointByName(n, model) for n in self.joint_names]
        self.q_index = np.array([j.position_start() for j in joints])
        self.v_index = np.array([j.velocity_start() for j in joints])
        self.lower = np.array([j.position_lower_limits()[0] for j in joints])
        self.upper = np.array([j.position_upper_limits()[0] for j in joints])
        actuated = [plant.get_joint_actuator(i).joint().name()
                    for i in plant.GetJointActuatorIndices(model)]
        self.actuator_order = np.array([actuated.index(n) for n in self.joint_names])

    def to_actuator_order(self, values_in_joint_order: np.ndarray) -> np.ndarray:
        out = np.empty_like(values_in_joint_order)
        out[self.actuator_order] = values_in_joint_order
        return out


def joint_table() -> List[dict]:
    """Joint names and limits as plain data (for ``hybrid-ctrl info``)."""
    return [
        {"name": j.name, "finger": fig.finger_of_joint(i), "lower": j.lower, "upper": j.upper,
         "effort": fig.EFFORT_LIMIT, "velocity": fig.VELOCITY_LIMIT}
        for i, j in enumerate(fig.REVOLUTE_JOINTS)
    ]
