"""Meshcat markers for the :class:`safety_qp.system.SafetyFilter`: when and where it clamps.

Scene paths (``prefix`` ``/safety`` by default):

- ``<prefix>/status/{ok,clamped,fallback}``: a sphere above the hand, exactly one of the three
  visible: green (the proposal passed, or only joint/rate limits shaped it), red (a force limit
  shaped the command this tick), magenta (the filter held the last command: a fallback);
- ``<prefix>/fingers/<finger>/{clamped,limited}``: a translucent sphere around each fingertip
  (index, middle, ring, thumb), shown where the filter changed that finger's command this tick:
  red ``clamped`` while a force limit was active, yellow ``limited`` for the joint or rate limits
  alone; hidden where the finger got its proposal.

Inputs: ``status`` (the filter's 8-vector), ``proposal`` (16), ``position_command`` (16, the
filter's output) and ``hand.state`` (32: the fingertips are placed from the measured q with
:class:`safety_qp.kinematics.HandKinematics`, so it works on the sim and the hardware station).

The filter reads ``proposal`` at its tick and its output changes at that tick; this system keeps
the proposal the filter read (a discrete update at the same period and offset reads the same
pre-update input) and publishes right after, comparing that proposal with the new command.
Markers are shown and hidden through the ``visible`` property, which Meshcat records (unlike a
colour, see :mod:`plant.meshcat_skin`), so recordings replay them.
"""

from typing import Dict, Optional

import numpy as np
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from safety_qp.kinematics import HandKinematics
from safety_qp.system import NJ, STATUS_CLAMPED, STATUS_FALLBACK, STATUS_SIZE, STATUS_SOLVER

FINGER_TIPS = {"index": "link_3_tip", "middle": "link_7_tip", "ring": "link_11_tip", "thumb": "link_15_tip"}
COLOURS = {"ok": Rgba(0.1, 0.75, 0.2, 0.9), "clamped": Rgba(0.9, 0.05, 0.05, 0.55),
           "limited": Rgba(1.0, 0.8, 0.0, 0.45), "fallback": Rgba(0.8, 0.0, 0.8, 0.9)}


class SafetyVisualizer(LeafSystem):
    """Draws the filter's clamping state in Meshcat (paths in the module docstring).

    ``X_WR``: pose of the hand root in Meshcat's world (the stations' ``hand_root_pose``);
    ``tolerance``: rad, a finger counts as changed where a joint differs by more than this."""

    def __init__(self, meshcat: Meshcat, control_period: float, X_WR: Optional[RigidTransform] = None,
                 prefix: str = "/safety", tolerance: float = 1e-4, kinematics=None,
                 marker_radius: float = 0.011):
        super().__init__()
        self._meshcat, self._prefix = meshcat, prefix.rstrip("/")
        self._X_WR = X_WR if X_WR is not None else RigidTransform()
        self._tolerance, self._radius = float(tolerance), float(marker_radius)
        self._kinematics = kinematics or HandKinematics()
        self._status = self.DeclareVectorInputPort("status", STATUS_SIZE)
        self._proposal = self.DeclareVectorInputPort("proposal", NJ)
        self._command = self.DeclareVectorInputPort("position_command", NJ)
        self._state = self.DeclareVectorInputPort("hand.state", 2 * NJ)
        self._seen = self.DeclareDiscreteState(BasicVector(np.full(NJ, np.nan)))
        self.DeclarePeriodicDiscreteUpdateEvent(control_period, 0.0, self._remember)
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(control_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        self._reset()

    # ------------------------------------------------------------------ what is on screen
    @property
    def status_path(self) -> str:
        return f"{self._prefix}/status"

    def finger_path(self, finger: str, kind: str = "clamped") -> str:
        return f"{self._prefix}/fingers/{finger}/{kind}"

    @property
    def shown(self) -> Dict[str, str]:
        """``{finger: "clamped" | "limited" | ""}`` and ``{"status": "ok" | "clamped" | "fallback"}``
        as last published."""
        return dict(self._shown)

    def _reset(self):
        self._shown = {f: "" for f in FINGER_TIPS}
        self._shown["status"] = "ok"
        self.clamped_publishes = 0  # publishes with a force-clamped finger
        self.finger_clamps = {f: 0 for f in FINGER_TIPS}

    # ------------------------------------------------------------------ events
    def _remember(self, context, state):
        state.get_mutable_vector(self._seen).SetFromVector(self._proposal.Eval(context))

    def _initialize(self, context):
        self._reset()
        m = self._meshcat
        m.Delete(self._prefix)
        sphere = Sphere(self._radius)
        for finger in FINGER_TIPS:
            for kind in ("clamped", "limited"):
                m.SetObject(self.finger_path(finger, kind), sphere, COLOURS[kind])
                m.SetProperty(self.finger_path(finger, kind), "visible", False)
        X = RigidTransform(self._X_WR.translation() + np.array([0.0, 0.0, 0.06]))
        for kind in ("ok", "clamped", "fallback"):
            m.SetObject(f"{self.status_path}/{kind}", Sphere(0.008), COLOURS[kind])
            m.SetProperty(f"{self.status_path}/{kind}", "visible", kind == "ok")
        m.SetTransform(self.status_path, X)

    def _show(self, key: str, path_of, new: str, t: float):
        old = self._shown[key]
        if old == new:
            return
        if old:
            self._meshcat.SetProperty(path_of(old), "visible", False, t)
        if new:
            self._meshcat.SetProperty(path_of(new), "visible", True, t)
        self._shown[key] = new

    def _publish(self, context):
        t = context.get_time()
        status = self._status.Eval(context)
        seen = context.get_discrete_state(self._seen).get_value()
        command = self._command.Eval(context)
        ran = status[STATUS_SOLVER] != 0 and np.all(np.isfinite(seen))
        clamped = ran and status[STATUS_CLAMPED] > 0.5
        if ran and status[STATUS_FALLBACK] > 0.5:
            overall = "fallback"
        else:
            overall = "clamped" if clamped else "ok"
        self._show("status", lambda k: f"{self.status_path}/{k}", overall, t)
        changed = np.abs(command - seen) > self._tolerance if ran else np.zeros(NJ, bool)
        q = self._state.Eval(context)[:NJ]
        if np.all(np.isfinite(q)):
            self._kinematics.set_positions(q)
        any_clamped = False
        for f, (finger, tip) in enumerate(FINGER_TIPS.items()):
            kind = ("clamped" if clamped else "limited") if changed[4 * f: 4 * f + 4].any() else ""
            if kind == "clamped":
                any_clamped = True
                self.finger_clamps[finger] += 1
            if kind and np.all(np.isfinite(q)):
                p_R = self._kinematics.points_in_root(tip, np.zeros((1, 3)))[0]
                self._meshcat.SetTransform(f"{self._prefix}/fingers/{finger}",
                                           RigidTransform(self._X_WR @ p_R), t)
            self._show(finger, lambda k, finger=finger: self.finger_path(finger, k), kind, t)
        self.clamped_publishes += int(any_clamped)


__all__ = ["SafetyVisualizer", "FINGER_TIPS", "COLOURS"]
