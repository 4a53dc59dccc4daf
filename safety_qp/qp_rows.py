r"""The force rows of the safety QP: where the force model's Jacobian enters the problem.

Finger i's predicted force change over a step :math:`\delta x` (16, rad) is

.. math::

    \Delta F_i = \sum_k g_{ik}\, \delta x_{j_{ik}}, \qquad j_{ik} = \texttt{FORCE\_JOINTS}[i, k]

with :math:`g` = ``ForceBounds.gain`` (4, k) and ``FORCE_JOINTS`` (4, k) the joints the force
model lets finger i's force depend on (:mod:`safety_qp.force_model`; its own four joints there).
The QP has one finger row per finger and step and one total row per step, whose coefficient of
joint j is :math:`t_j = \sum_{(i,k):\, j_{ik} = j} g_{ik}`.

:class:`ForceRows` is the one place that knows this shape: the entries of the constraint
matrix, their values for a tick (:meth:`ForceRows.values`, the finger entries first, in the
order of ``gain.ravel()``), the range of each finger's force change over a box of steps
(:meth:`ForceRows.ranges`, for the relaxed bounds) and the change of one step
(:meth:`ForceRows.change`, for the post-check). A force model of another shape (coupling
between fingers: each finger's force on all 16 joints, ``FORCE_JOINTS`` (4, 16) and ``gain``
(4, 16)) changes the force model; the QP follows from the pattern.
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np

NJ, NF = 16, 4  # joints, fingers


def _sums4(v: list) -> list:
    """The 4 sums of consecutive groups of 4 of a 16-list, in order (Python additions:
    cheaper than a numpy reduction on 16 numbers)."""
    return [v[0] + v[1] + v[2] + v[3], v[4] + v[5] + v[6] + v[7], v[8] + v[9] + v[10] + v[11],
            v[12] + v[13] + v[14] + v[15]]


class ForceRows:
    """The force rows for a force Jacobian of fixed sparsity ``joints`` (4, k): entry k of
    finger i acts on joint ``joints[i, k]``."""

    def __init__(self, joints: np.ndarray):
        joints = np.asarray(joints, dtype=int)
        if joints.ndim != 2 or joints.shape[0] != NF or joints.min() < 0 or joints.max() >= NJ:
            raise ValueError(f"force joints: expected (4, k) joint indices in [0, 16), got {joints.tolist()}")
        self.joints = joints
        self.per_finger = k = joints.shape[1]
        flat = joints.ravel()
        self.size = len(flat)  # finger entries
        # block-diagonal in joint order (the shipped model): the entries are the joints themselves
        self._gather = None if np.array_equal(flat, np.arange(NJ)) else flat
        self.total_joints = sorted(set(flat.tolist()))
        if len(self.total_joints) == len(flat):  # no joint shared: t_j is finger entry j's gain
            self._total = None
            self.total_source = [int(np.flatnonzero(flat == j)[0]) for j in self.total_joints]
        else:  # shared joints: t = S g, appended to the values
            self._total = np.array([[float(f == j) for f in flat] for j in self.total_joints])
            self.total_source = list(range(len(flat), len(flat) + len(self.total_joints)))
        self._sums = _sums4 if k == 4 else (lambda v: [sum(v[i * k:(i + 1) * k]) for i in range(NF)])

    def finger_entries(self) -> List[Tuple[int, int, int]]:
        """``(finger, joint, source)`` of each finger-row entry; ``source`` indexes :meth:`values`."""
        return [(i, int(self.joints[i, c]), i * self.per_finger + c)
                for i in range(NF) for c in range(self.per_finger)]

    def total_entries(self) -> List[Tuple[int, int]]:
        """``(joint, source)`` of each total-row entry."""
        return list(zip(self.total_joints, self.total_source))

    def values(self, g: np.ndarray) -> np.ndarray:
        """A's coefficients for the finger entries ``g`` (``gain.ravel()``): ``g`` itself, then
        the total row's where joints are shared."""
        return g if self._total is None else np.concatenate((g, self._total @ g))

    def ranges(self, g: np.ndarray, down: np.ndarray, up: np.ndarray, work, high: bool) -> Tuple[list, Optional[list]]:
        """The least and (``high``) the most force change of each finger over the box
        ``down..up`` of dx_h (H, 16), separable per entry: per step a list of 4 floats (one step
        where the box is 1-D, (16,)). ``work``: 4 buffers shaped as the box (for the entries
        where they are gathered), for g * down, g * up, their minimum and maximum."""
        if self._gather is not None:
            down, up = down[..., self._gather], up[..., self._gather]
        a, b, low, most = work
        np.multiply(g, down, out=a)
        np.multiply(g, up, out=b)
        sums = self._sums
        low = np.minimum(a, b, out=low).tolist()
        most = np.maximum(a, b, out=most).tolist() if high else None
        if down.ndim == 1:
            return [sums(low)], (None if most is None else [sums(most)])
        return [sums(row) for row in low], (None if most is None else [sums(row) for row in most])

    def change(self, g: np.ndarray, dx: np.ndarray) -> list:
        """Each finger's force change (N, 4 floats) for the step ``dx`` (16; overwritten where
        no gather is needed)."""
        if self._gather is not None:
            return self._sums((g * dx[self._gather]).tolist())
        return self._sums(np.multiply(g, dx, out=dx).tolist())
