"""Hand kinematics for the force model: body poses and Jacobians from joint angles alone.

A private, kinematics-only ``MultibodyPlant`` (time step 0, no SceneGraph) holds the project's
hand model with ``hand_root`` welded at the origin, so "world" below is the hand-root frame. It
needs only the 16 measured joint angles, so it works the same on the real hand.

For a body B, :meth:`HandKinematics.body_jacobian` returns the spatial Jacobian of B's origin,
``[J_w; J_v]`` (6 x 16, rows angular then translational, expressed in the root frame, columns in
joint order joint_0 .. joint_15), and the rotation ``R_WB``. The velocity of a point P of B is then
``v_P = J_v qdot + (J_w qdot) x r``, with ``r = R_WB p_BP``.
"""

from __future__ import annotations

from typing import Dict, Tuple

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from plant.hand_model import HandIndexing, add_hand


class HandKinematics:
    """Poses and spatial Jacobians of the hand's bodies at joint angles ``q`` (joint order)."""

    def __init__(self):
        self._plant = MultibodyPlant(0.0)
        self._model = add_hand(self._plant)
        self._plant.Finalize()
        self._context = self._plant.CreateDefaultContext()
        self.indexing = HandIndexing(self._plant, self._model)
        self.lower = self.indexing.lower.copy()
        self.upper = self.indexing.upper.copy()
        self._wrt = JacobianWrtVariable.kV
        self._world = self._plant.world_frame()
        self._frames: Dict[str, object] = {}
        self._origin = np.zeros(3)
        self._q_plant = np.zeros(self._plant.num_positions())
        self._q = None  # the bytes of the q last set
        # the plant's own order is the joint order (the hand alone): no reordering per call
        n = len(self.indexing.q_index)
        self._in_order = (self._plant.num_positions() == n == self._plant.num_velocities()
                          and np.array_equal(self.indexing.q_index, np.arange(n))
                          and np.array_equal(self.indexing.v_index, np.arange(n)))

    def _frame(self, body: str):
        frame = self._frames.get(body)
        if frame is None:
            frame = self._plant.GetBodyByName(body, self._model).body_frame()
            self._frames[body] = frame
        return frame

    def set_positions(self, q: np.ndarray) -> None:
        """The joint angles ``q`` (16, rad); the same bytes as the last call keep the poses computed."""
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key == self._q:
            return
        if self._in_order:
            self._plant.SetPositions(self._context, q)
        else:
            self._q_plant[self.indexing.q_index] = q
            self._plant.SetPositions(self._context, self._q_plant)
        self._q = key

    def body_jacobian(self, body: str) -> Tuple[np.ndarray, np.ndarray]:
        """``(J, R_WB)``: 6 x 16 spatial Jacobian ``[J_w; J_v]`` of body's origin and its rotation."""
        frame = self._frame(body)
        J = self._plant.CalcJacobianSpatialVelocity(
            self._context, self._wrt, frame, self._origin, self._world, self._world)
        R = frame.CalcRotationMatrixInWorld(self._context).matrix()
        return (J if self._in_order else J[:, self.indexing.v_index]), R

    def points_in_root(self, body: str, p_BP: np.ndarray) -> np.ndarray:
        """Positions (k, 3) in the root frame of points ``p_BP`` (k, 3) fixed in ``body``."""
        p = np.asarray(p_BP, dtype=float).reshape(-1, 3).T
        return self._plant.CalcPointsPositions(self._context, self._frame(body), p, self._world).T
