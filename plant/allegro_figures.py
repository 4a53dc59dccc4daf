"""Public figures of the right Allegro hand, as data.

Transcribed from the public Allegro description kept for Drake (`allegro_hand_description`,
BSD licence); see ``shared/reference/allegro-and-uskin-figures.md``. Conventions are URDF's:
the child frame sits at the joint origin (``xyz``, ``rpy`` in the parent frame, roll-pitch-yaw
as fixed-axis X-Y-Z) and a revolute joint turns about ``axis`` in the child frame.

The palm's +z points from the wrist toward the fingers; finger flexion (+y) turns a finger's
+z toward +x, so the pads and the palm surface face +x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

Vec3 = Tuple[float, float, float]

EFFORT_LIMIT = 0.7  # N*m, every joint
VELOCITY_LIMIT = 7.0  # rad/s, every joint
DAMPING = 0.015  # N*m*s/rad, every joint

FINGERS = ("index", "middle", "ring", "thumb")
"""Finger names in joint order: index 0-3, middle 4-7, ring (the paper's "little") 8-11,
thumb 12-15."""
PARTS = FINGERS + ("palm",)
"""The hand's skinned parts: the fingers in joint order, then the palm (per-part force order)."""


@dataclass(frozen=True)
class JointFigure:
    name: str
    parent: str
    child: str
    xyz: Vec3
    rpy: Vec3
    axis: Optional[Vec3] = None  # None for a fixed joint
    lower: float = 0.0
    upper: float = 0.0

    @property
    def revolute(self) -> bool:
        return self.axis is not None


@dataclass(frozen=True)
class LinkFigure:
    name: str
    mass: float
    shape: str  # "box" or "sphere"
    size: Vec3  # box: full extents; sphere: (radius, 0, 0)
    origin: Vec3 = (0.0, 0.0, 0.0)  # collision origin in the link frame


_R = 0.08726646255
JOINTS: Tuple[JointFigure, ...] = (
    JointFigure("root_to_base", "hand_root", "palm_link", (0, 0, 0.095), (0, 0, 0)),
    JointFigure("joint_0", "palm_link", "link_0", (0, 0.0435, -0.001542), (-_R, 0, 0), (0, 0, 1), -0.47, 0.47),
    JointFigure("joint_1", "link_0", "link_1", (0, 0, 0.0164), (0, 0, 0), (0, 1, 0), -0.196, 1.61),
    JointFigure("joint_2", "link_1", "link_2", (0, 0, 0.054), (0, 0, 0), (0, 1, 0), -0.174, 1.709),
    JointFigure("joint_3", "link_2", "link_3", (0, 0, 0.0384), (0, 0, 0), (0, 1, 0), -0.227, 1.618),
    JointFigure("joint_3_tip", "link_3", "link_3_tip", (0, 0, 0.0267), (0, 0, 0)),
    JointFigure("joint_4", "palm_link", "link_4", (0, 0, 0.0007), (0, 0, 0), (0, 0, 1), -0.47, 0.47),
    JointFigure("joint_5", "link_4", "link_5", (0, 0, 0.0164), (0, 0, 0), (0, 1, 0), -0.196, 1.61),
    JointFigure("joint_6", "link_5", "link_6", (0, 0, 0.054), (0, 0, 0), (0, 1, 0), -0.174, 1.709),
    JointFigure("joint_7", "link_6", "link_7", (0, 0, 0.0384), (0, 0, 0), (0, 1, 0), -0.227, 1.618),
    JointFigure("joint_7_tip", "link_7", "link_7_tip", (0, 0, 0.0267), (0, 0, 0)),
    JointFigure("joint_8", "palm_link", "link_8", (0, -0.0435, -0.001542), (_R, 0, 0), (0, 0, 1), -0.47, 0.47),
    JointFigure("joint_9", "link_8", "link_9", (0, 0, 0.0164), (0, 0, 0), (0, 1, 0), -0.196, 1.61),
    JointFigure("joint_10", "link_9", "link_10", (0, 0, 0.054), (0, 0, 0), (0, 1, 0), -0.174, 1.709),
    JointFigure("joint_11", "link_10", "link_11", (0, 0, 0.0384), (0, 0, 0), (0, 1, 0), -0.227, 1.618),
    JointFigure("joint_11_tip", "link_11", "link_11_tip", (0, 0, 0.0267), (0, 0, 0)),
    JointFigure("joint_12", "palm_link", "link_12", (-0.0182, 0.019333, -0.045987),
                (0, -1.65806278845, -1.5707963259), (-1, 0, 0), 0.263, 1.396),
    JointFigure("joint_13", "link_12", "link_13", (-0.027, 0.005, 0.0399), (0, 0, 0), (0, 0, 1), -0.105, 1.163),
    JointFigure("joint_14", "link_13", "link_14", (0, 0, 0.0177), (0, 0, 0), (0, 1, 0), -0.189, 1.644),
    JointFigure("joint_15", "link_14", "link_15", (0, 0, 0.0514), (0, 0, 0), (0, 1, 0), -0.162, 1.719),
    JointFigure("joint_15_tip", "link_15", "link_15_tip", (0, 0, 0.0423), (0, 0, 0)),
)

_FB = (0.0196, 0.0275)  # finger box cross-section (x, y)
LINKS: Tuple[LinkFigure, ...] = (
    LinkFigure("palm_link", 0.4154, "box", (0.0408, 0.1130, 0.095), (-0.0093, 0, -0.0475)),
    LinkFigure("link_0", 0.0119, "box", (*_FB, 0.0164), (0, 0, 0.0082)),
    LinkFigure("link_1", 0.065, "box", (*_FB, 0.054), (0, 0, 0.027)),
    LinkFigure("link_2", 0.0355, "box", (*_FB, 0.0384), (0, 0, 0.0192)),
    LinkFigure("link_3", 0.0096, "box", (*_FB, 0.0267), (0, 0, 0.01335)),
    LinkFigure("link_3_tip", 0.0168, "sphere", (0.012, 0, 0)),
    LinkFigure("link_4", 0.0119, "box", (*_FB, 0.0164), (0, 0, 0.0082)),
    LinkFigure("link_5", 0.065, "box", (*_FB, 0.054), (0, 0, 0.027)),
    LinkFigure("link_6", 0.0355, "box", (*_FB, 0.0384), (0, 0, 0.0192)),
    LinkFigure("link_7", 0.0096, "box", (*_FB, 0.0267), (0, 0, 0.01335)),
    LinkFigure("link_7_tip", 0.0168, "sphere", (0.012, 0, 0)),
    LinkFigure("link_8", 0.0119, "box", (*_FB, 0.0164), (0, 0, 0.0082)),
    LinkFigure("link_9", 0.065, "box", (*_FB, 0.054), (0, 0, 0.027)),
    LinkFigure("link_10", 0.0355, "box", (*_FB, 0.0384), (0, 0, 0.0192)),
    LinkFigure("link_11", 0.0096, "box", (*_FB, 0.0267), (0, 0, 0.01335)),
    LinkFigure("link_11_tip", 0.0168, "sphere", (0.012, 0, 0)),
    LinkFigure("link_12", 0.0176, "box", (0.0358, 0.034, 0.0455), (-0.0179, 0.009, 0.0145)),
    LinkFigure("link_13", 0.0119, "box", (*_FB, 0.0177), (0, 0, 0.00885)),
    LinkFigure("link_14", 0.038, "box", (*_FB, 0.0514), (0, 0, 0.0257)),
    LinkFigure("link_15", 0.0388, "box", (*_FB, 0.0423), (0, 0, 0.02115)),
    LinkFigure("link_15_tip", 0.0168, "sphere", (0.012, 0, 0)),
)

REVOLUTE_JOINTS: Tuple[JointFigure, ...] = tuple(j for j in JOINTS if j.revolute)
JOINT_NAMES: Tuple[str, ...] = tuple(j.name for j in REVOLUTE_JOINTS)
NUM_JOINTS = len(JOINT_NAMES)  # 16: index 0-3, middle 4-7, ring 8-11, thumb 12-15
FINGERTIP_LINKS: Tuple[str, ...] = ("link_3_tip", "link_7_tip", "link_11_tip", "link_15_tip")


def finger_of_joint(joint_index: int) -> str:
    """Finger owning joint ``joint_index`` (0-15)."""
    return FINGERS[joint_index // 4]


def link(name: str) -> LinkFigure:
    for figure in LINKS:
        if figure.name == name:
            return figure
    raise KeyError(f"no Allegro link named {name!r}; known: {[f.name for f in LINKS]}")


def finger_of_link(name: str) -> str:
    """'index', 'middle', 'ring', 'thumb' or 'palm' for a link name."""
    if name in ("palm_link", "hand_root"):
        return "palm"
    number = int(name.split("_")[1])
    return FINGERS[number // 4]
