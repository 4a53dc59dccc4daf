"""Meshcat for the sim station: the plant's geometry and the tactile skin, live and recorded.

Scene paths: ``/drake/visualizer`` (illustration: hand, object, desk), ``/drake/proximity``
(collision shapes, hidden by default) and ``/drake/taxels/<body>/<k>`` (one flat box per taxel,
coloured by its normal force: grey at 0 N, yellow at half scale, red at full scale).

Recording: ``start_recording(meshcat)``, simulate, ``save_recording(meshcat, path)``. Taxels
move with their body nodes (``Meshcat.SetTransform(path, X, time)``, recorded by Meshcat).
Their colour is keyed straight into ``meshcat.get_mutable_recording()`` as the property
``material.color``: a ``color`` track (what ``Meshcat.SetProperty`` records) binds to nothing
in three.js, and sending ``material.color`` live would break the material. Colour keys are
written whenever the visualiser publishes, recording or not, so start a recording with
:func:`start_recording` (it drops keys from before).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    SurfaceTriangle,
    TriangleSurfaceMesh,
)
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from plant.jsonio import write_text_atomic

TAXEL_PREFIX = "/drake/taxels"
# In front of the fingertips, off to the side and low, looking up at the pads (hand root at
# (0, 0, 0.13), fingers along +x to x = 0.23, pads facing the desk at z = 0).
CAMERA_IN_WORLD = (0.34, -0.12, 0.05)
CAMERA_TARGET = (0.08, 0.0, 0.10)


@dataclass
class TaxelStyle:
    """How a taxel is drawn: a box (t1, t2, n extents) lifted off the skin, coloured by force."""

    size: Tuple[float, float, float] = (0.0034, 0.0034, 0.0008)  # m
    lift: float = 0.0004  # m, box centre along the outward normal
    full_scale: float = 1.0  # N of normal force drawn fully red
    levels: int = 16  # colour steps; a taxel is re-sent only when its step changes
    zero: Tuple[float, float, float] = (0.55, 0.62, 0.70)
    half: Tuple[float, float, float] = (1.0, 0.85, 0.0)
    full: Tuple[float, float, float] = (0.9, 0.0, 0.0)


def color_table(style: TaxelStyle) -> np.ndarray:
    """(levels + 1, 4) RGBA: step 0 is ``zero``, ``levels // 2`` is ``half``, the last ``full``."""
    s = np.linspace(0.0, 1.0, style.levels + 1)[:, None]
    zero, half, full = (np.asarray(c, float) for c in (style.zero, style.half, style.full))
    rgb = np.where(s <= 0.5, zero + (half - zero) * (2 * s), half + (full - half) * (2 * s - 1))
    return np.hstack([rgb, np.ones((len(s), 1))])


# A unit box: 8 corners (+-0.5) and 12 triangles wound outward.
_CORNERS = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
_FACES = ((0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
          (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3))


def taxel_box(position, frame, style: "TaxelStyle") -> TriangleSurfaceMesh:
    """The box of one taxel in its body's frame (``frame``: R_BT, columns t1, t2, n)."""
    centre = np.asarray(position) + style.lift * np.asarray(frame)[:, 2]
    corners = centre + (_CORNERS * np.asarray(style.size)) @ np.asarray(frame).T
    return TriangleSurfaceMesh([SurfaceTriangle(*f) for f in _FACES], list(corners))


def force_levels(normal_force: np.ndarray, style: TaxelStyle) -> np.ndarray:
    """Normal force (N,) in newtons -> nearest colour step 0..levels (negative, NaN: 0)."""
    f = np.nan_to_num(np.asarray(normal_force, float), nan=0.0)
    return np.rint(np.clip(f / style.full_scale, 0.0, 1.0) * style.levels).astype(int)


class TaxelVisualizer(LeafSystem):
    """Draws every taxel of ``layout`` in Meshcat, coloured by its normal force.

    Inputs: ``tactile`` (3N: shear t1, shear t2, normal per taxel) and ``body_poses`` (the
    plant's). Publishes periodically, at initialization and on forced publish.
    """

    def __init__(self, plant, layout, meshcat: Meshcat, hand_model=None, publish_period: float = 0.05,
                 style: Optional[TaxelStyle] = None, prefix: str = TAXEL_PREFIX):
        super().__init__()
        self._meshcat, self._layout, self._prefix = meshcat, layout, prefix.rstrip("/")
        self._style = style or TaxelStyle()
        self._colors = color_table(self._style)
        names = list(dict.fromkeys(layout.bodies.tolist()))
        get = (lambda n: plant.GetBodyByName(n, hand_model)) if hand_model is not None else plant.GetBodyByName
        self._body_index = [int(get(n).index()) for n in names]
        self._body_path = [f"{self._prefix}/{n}" for n in names]
        self._paths = [f"{self._prefix}/{b}/{k}" for k, b in enumerate(layout.bodies)]
        self._objects = [p + "/<object>" for p in self._paths]
        self._tactile = self.DeclareVectorInputPort("tactile", layout.num_taxels * 3)
        self._poses = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        self._reset()

    @property
    def paths(self):
        """Meshcat path of each taxel, in layout order."""
        return list(self._paths)

    @property
    def shown_levels(self) -> np.ndarray:
        """Colour step of each taxel as last published (0: no load)."""
        return self._shown.copy()

    def _reset(self):
        n = self._layout.num_taxels
        self._shown = np.zeros(n, int)  # colour step on screen
        self._key_frame = np.full(n, -1)  # last animation frame keyed per taxel
        self._last_frame = -1  # animation frame of the previous publish
        self.publish_count = 0

    def _initialize(self, context):
        """(Re)create the taxel boxes, all grey, then publish. Each box is a mesh already in its
        body's frame: one Meshcat message per taxel, not two (a recording's page replays
        every message; fewer load faster)."""
        self._reset()
        m, layout = self._meshcat, self._layout
        m.Delete(self._prefix)
        grey = Rgba(*self._colors[0])
        for k, path in enumerate(self._paths):
            m.SetObject(path, taxel_box(layout.positions[k], layout.frames[k], self._style), grey)
        self._publish(context)

    def _publish(self, context):
        t = context.get_time()
        m = self._meshcat
        poses = self._poses.Eval(context)
        for index, path in zip(self._body_index, self._body_path):
            m.SetTransform(path, poses[index], t)
        levels = force_levels(self._tactile.Eval(context)[2::3], self._style)
        changed = np.flatnonzero(levels != self._shown)
        anim = m.get_mutable_recording()
        frame = anim.frame(t) if t >= anim.start_time() else -1
        if changed.size:
            if frame >= 0:
                self._record(anim, frame, changed, levels)
            for k in changed:
                m.SetProperty(self._objects[k], "color", self._colors[levels[k]].tolist())
            self._shown[changed] = levels[changed]
        self._last_frame = frame
        self.publish_count += 1

    def _record(self, anim, frame: int, changed: np.ndarray, levels: np.ndarray):
        """Key the new colours at ``frame``; a taxel not keyed at the previous publish first gets
        its old colour keyed there, so it holds until then instead of fading in from afar."""
        last = self._last_frame
        for k in changed:
            path = self._objects[k]
            if 0 <= last < frame and self._key_frame[k] < last:
                anim.SetProperty(last, path, "material.color", self._colors[self._shown[k]].tolist())
            anim.SetProperty(frame, path, "material.color", self._colors[levels[k]].tolist())
            self._key_frame[k] = frame


@dataclass
class MeshcatParts:
    """The systems :func:`add_meshcat` added."""

    illustration: MeshcatVisualizer
    proximity: Optional[MeshcatVisualizer]
    taxels: TaxelVisualizer


def add_meshcat(builder, station, meshcat: Meshcat, publish_period: float = 0.05, proximity: bool = True,
                style: Optional[TaxelStyle] = None) -> MeshcatParts:
    """Add the illustration (and hidden proximity) visualisers and the taxels to ``builder``,
    and point the camera at the hand. ``station`` is a SimStation (plant/station.py)."""
    params = MeshcatVisualizerParams()
    params.publish_period = publish_period
    params.role, params.prefix = Role.kIllustration, "visualizer"
    illustration = MeshcatVisualizer.AddToBuilder(builder, station.scene_graph, meshcat, params)
    collision = None
    if proximity:
        params = MeshcatVisualizerParams()
        params.publish_period = publish_period
        params.role, params.prefix, params.visible_by_default = Role.kProximity, "proximity", False
        collision = MeshcatVisualizer.AddToBuilder(builder, station.scene_graph, meshcat, params)
    taxels = builder.AddNamedSystem("taxel_visualizer", TaxelVisualizer(
        station.plant, station.layout, meshcat, station.hand, publish_period, style))
    if station.skin is not None:
        builder.Connect(station.skin.GetOutputPort("tactile"), taxels.GetInputPort("tactile"))
    else:
        zeros = builder.AddNamedSystem("taxel_visualizer_zeros",
                                       ConstantVectorSource(np.zeros(3 * station.layout.num_taxels)))
        builder.Connect(zeros.get_output_port(), taxels.GetInputPort("tactile"))
    builder.Connect(station.plant.get_body_poses_output_port(), taxels.GetInputPort("body_poses"))
    meshcat.SetCameraPose(np.array(CAMERA_IN_WORLD), np.array(CAMERA_TARGET))
    return MeshcatParts(illustration, collision, taxels)


def start_meshcat(port: Optional[int] = None) -> Meshcat:
    """A Meshcat server listening on localhost only (``port`` None: the first free from 7000)."""
    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = port
    return Meshcat(params)


def start_recording(meshcat: Meshcat, frames_per_second: float = 64.0,
                    set_visualizations_while_recording: bool = True):
    """Drop any earlier recording and start a new one."""
    meshcat.DeleteRecording()
    meshcat.StartRecording(frames_per_second, set_visualizations_while_recording)


def save_recording(meshcat: Meshcat, path) -> Path:
    """Publish the recording and write a self-contained HTML page that replays it offline
    (atomically: a full disk leaves no truncated page, :func:`plant.jsonio.write_text_atomic`)."""
    meshcat.PublishRecording()
    return write_text_atomic(path, meshcat.StaticHtml())


__all__ = ["TaxelStyle", "TaxelVisualizer", "MeshcatParts", "add_meshcat", "start_meshcat",
           "start_recording", "save_recording", "color_table", "force_levels", "TAXEL_PREFIX"]
