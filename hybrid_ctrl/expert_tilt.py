"""The expert's tilt feedback: turn a held object back toward its target orientation.

A pinch leaves the object free to turn about the line through its contacts, and the tips roll
on it as the fingers curl to lift, so a held object tilts as it rises. The expert reads the
object's orientation and turns it back with the tips it holds it by. With ``a`` the object's
grasp axis in the world (body z for boxes and ellipsoids, body y for cylinders: the axis
:mod:`hybrid_ctrl.success` judges), sign-aligned with its target ``t``, the rotation that would
take ``a`` onto ``t`` is, to first order, ``omega = a x t`` (magnitude ``sin`` of the error). Its
horizontal part (a tilt), and on a cylinder with ``turn`` its vertical part too (a cylinder's
axis turned about the vertical, off world y, is an error the metric counts; a box's or an
ellipsoid's turn about its vertical axis is not), moves each gripping tip, at ``r`` from the
object's centre, by ``omega x r``: a motion tangent to the object that keeps the squeeze.
The joints' share of it is the damped least-squares solution of the tip's translational
Jacobian ``J`` (3 x 4, that finger's joints)::

    dq_f = J^T (J J^T + lambda^2 I)^-1 (omega x r_f)

The expert adds ``gain * dq`` to a correction it keeps in its memory each tick while the object
is held off the desk, each joint's total bounded by ``limit``: an integral action that also
cancels the rolling the plan does not model.
"""

from typing import Sequence

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from hybrid_ctrl.scripted import FINGER_TIPS, THUMB_TIP, _kinematic_hand
from plant.allegro_figures import NUM_JOINTS
from plant.objects import ObjectSpec

TIP_OF_FINGER = (FINGER_TIPS["index"], FINGER_TIPS["middle"], FINGER_TIPS["ring"], THUMB_TIP)
DAMPING = 0.01  # m, lambda of the damped least squares


def tilt_rotation(spec: ObjectSpec, quaternion_wxyz: np.ndarray, turn: bool = False) -> np.ndarray:
    """``omega`` (3,): the horizontal part of ``a x t``, the small rotation that turns the
    object's grasp axis ``a`` back onto its target ``t`` (zero for a sphere); with ``turn`` on a
    cylinder, all of it (its axis turned about the vertical is an error too)."""
    if spec.shape == "sphere":
        return np.zeros(3)
    q = np.asarray(quaternion_wxyz, float)
    R = RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()
    a, t = (R[:, 1], np.array([0.0, 1.0, 0.0])) if spec.shape == "cylinder" else (R[:, 2], np.array([0.0, 0.0, 1.0]))
    if a @ t < 0:
        a = -a
    omega = np.cross(a, t)
    if not (turn and spec.shape == "cylinder"):
        omega[2] = 0.0
    return omega


class TiltCorrector:
    """Joint increments that turn a held object toward its target orientation (module docstring)."""

    def __init__(self, hand_height: float):
        self._plant, _, self._indexing = _kinematic_hand(hand_height)
        self._context = self._plant.CreateDefaultContext()
        self._tips = [self._plant.GetFrameByName(name) for name in TIP_OF_FINGER]
        self._world = self._plant.world_frame()

    def tip_positions(self, q: np.ndarray) -> np.ndarray:
        """(4, 3) m: each finger's tip point in the world at joints ``q`` (index, middle, ring, thumb)."""
        self._set(q)
        return np.array([self._plant.CalcPointsPositions(self._context, frame, np.zeros(3), self._world).ravel()
                         for frame in self._tips])

    def _set(self, q: np.ndarray) -> None:
        positions = self._plant.GetPositions(self._context)
        positions[self._indexing.q_index] = q
        self._plant.SetPositions(self._context, positions)

    def increment(self, q: np.ndarray, spec: ObjectSpec, object_state: np.ndarray,
                  fingers: Sequence[int], gain: float = 1.0, translation: np.ndarray | None = None,
                  turn: bool = False) -> np.ndarray:
        """``dq`` (16,) for the gripping ``fingers`` at joints ``q``, object state
        ``[qw qx qy qz x y z, ...]`` (zero elsewhere): ``gain`` of the tilt's joint step (with
        ``turn``, a cylinder's turn about the vertical too: :func:`tilt_rotation`), plus
        the joints' share of moving every tip by ``translation`` (m; the object carried with
        the tips)."""
        dq = np.zeros(NUM_JOINTS)
        omega = gain * tilt_rotation(spec, object_state[:4], turn)
        shift = np.zeros(3) if translation is None else np.asarray(translation, float)
        if not (np.any(omega) or np.any(shift)):
            return dq
        self._set(q)
        centre = np.asarray(object_state[4:7], float)
        for f in fingers:
            frame = self._tips[f]
            p = self._plant.CalcPointsPositions(self._context, frame, np.zeros(3), self._world).ravel()
            J = self._plant.CalcJacobianTranslationalVelocity(
                self._context, JacobianWrtVariable.kQDot, frame, np.zeros(3), self._world, self._world)
            cols = self._indexing.q_index[4 * f: 4 * f + 4]
            Jf = J[:, cols]
            step = np.cross(omega, p - centre) + shift
            dq[4 * f: 4 * f + 4] = Jf.T @ np.linalg.solve(Jf @ Jf.T + DAMPING ** 2 * np.eye(3), step)
        return dq
