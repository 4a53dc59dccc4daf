r"""How a change of the joint targets moves the contact forces: a quasi-static linearisation.

Inputs are what the real hand has too: the skin (taxel normal forces on known bodies, positions
and outward normals from the layout) and the 16 joint angles (kinematics only, no physics).

Aggregation per finger i (index, middle, ring, thumb). With taxel k of finger i reading the
pressing force :math:`f_k \ge 0` (readings under ``taxel_threshold`` count as no contact), at
:math:`r_k = R_{WB} p_k` from its body's origin with outward normal :math:`n_k = R_{WB} n_{B,k}`:

.. math::

    F_i = \sum_k f_k, \qquad w_k = f_k / F_i, \qquad
    a_i = \sum_k w_k \left(J_{v,B_k}^T n_k + J_{\omega,B_k}^T (r_k \times n_k)\right)

:math:`a_i^T \delta q` is the force-weighted mean displacement of the finger's touching skin
along its outward normals (into the object), since :math:`n^T v_P = n^T J_v \dot q +
(r \times n)^T J_\omega \dot q`.

Series stiffness. The joints are PD servos, :math:`\tau = K_p (q_{cmd} - q)`; quasi-statically
:math:`\tau = a_i F_i`, so the finger yields by :math:`K_p^{-1} a_i F_i` under its load, while the
contact (skin and object) pushes back with :math:`F_i = k_c\,\delta_i`. A change
:math:`\delta q_{cmd}` of the command then gives
:math:`\delta F_i = k_c (a_i^T \delta q_{cmd} - a_i^T K_p^{-1} a_i\, \delta F_i)`, i.e.

.. math::

    \delta F_i = k_{eff,i}\, a_i^T \delta q_{cmd}, \qquad
    k_{eff,i} = \left(\frac{1}{k_c} + \frac{1}{k_{servo,i}}\right)^{-1}, \qquad
    k_{servo,i} = \frac{1}{a_i^T K_p^{-1} a_i}

and the prediction :math:`\hat F_i(q_{cmd}) = \max(0,\ F_i + g_i^T (q_{cmd} - q_{base}))` with the
gain :math:`g_i = k_{eff,i} a_i` (N/rad; nonzero on finger i's own four joints only) and
:math:`q_{base}` the command in force when the skin was read. The palm is rigid to the root:
its force does not depend on the command. The largest taxel share :math:`s_i = \max_k f_k / F_i`
turns the per-taxel limit into a per-finger one, :math:`\hat F_i \le f_{taxel,max} / s_i`.

Assumptions (state them wherever the filter is used):

1. quasi-static: the hand is at rest under its servos and the reading belongs to ``q_base``
   (inertia, damping, gravity on the links and the servo's effort limit are ignored);
2. the object does not move during a step: each contact is a spring against a fixed object,
   so coupling between fingers through the object (squeezing the index of a pinch also loads
   the thumb) is neglected;
3. the contact set and each finger's force distribution keep their shape: a finger that does
   not touch now is predicted to stay at 0 N (only the rate limit bounds a new contact);
4. only normal forces: shear readings take no part.

The linear prediction is clipped at 0 (a finger lifting off presses with 0 N, not less); the
QP keeps that clip exact with an epigraph variable per finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safety_qp.kinematics import HandKinematics

FINGERS = ("index", "middle", "ring", "thumb")
NUM_JOINTS = 16
FORCE_JOINTS = np.arange(NUM_JOINTS).reshape(4, 4)
"""(4, 4): the joints finger i's force depends on, row i (its own 4i..4i+3: assumption 2);
``ForceLinearisation.gain[i, k]`` is dF_i / dq_cmd of joint
``FORCE_JOINTS[i, k]``. The safety QP builds its force rows from this pattern
(:class:`safety_qp.qp_rows.ForceRows`): a model with coupling between fingers widens the rows
(e.g. all 16 joints, ``gain`` (4, 16)) here."""


@dataclass
class ForceLinearisation:
    """Per-finger contact forces now and their gain w.r.t. the joint command (finger order)."""

    force: np.ndarray  # (4,) N, sum of the finger's taxel normal forces now
    palm: float  # N, palm normal force now (independent of the command)
    gain: np.ndarray  # (4, 4) N/rad, row i: dF_i / dq_cmd over the joints FORCE_JOINTS[i] (4i..4i+3)
    share: np.ndarray  # (4,) largest taxel's share of F_i (1 where no contact)
    peak: np.ndarray  # (4,) N, largest taxel reading of each finger
    k_servo: np.ndarray  # (4,) N/m, joint servo stiffness seen at the contact (inf: none)
    k_eff: np.ndarray  # (4,) N/m, servo in series with the contact stiffness
    in_contact: np.ndarray  # (4,) bool

    @property
    def total(self) -> float:
        return float(_sum(self.force) + self.palm)

    def predict(self, q_cmd: np.ndarray, q_base: np.ndarray) -> np.ndarray:
        """Predicted per-finger normal forces (clipped at 0) for command ``q_cmd``."""
        dq = (np.asarray(q_cmd, float) - np.asarray(q_base, float))[FORCE_JOINTS]
        return np.maximum(0.0, self.force + np.einsum("ij,ij->i", self.gain, dq))

    def predict_total(self, q_cmd: np.ndarray, q_base: np.ndarray) -> float:
        return float(self.predict(q_cmd, q_base).sum() + self.palm)


_ONES, _INFS = np.ones(4), np.full(4, np.inf)
_sum = np.add.reduce  # ndarray.sum's ufunc, without its Python-level wrapper (the tick's path)


class ForceModel:
    """Linearises the per-finger normal forces from a skin reading and the joint angles.

    ``layout``: a :class:`plant.skin_layout.SkinLayout` (or anything with ``bodies``,
    ``positions``, ``normals``, ``fingers`` arrays); ``kinematics``: a
    :class:`safety_qp.kinematics.HandKinematics`; ``kp``: joint PD gain (N*m/rad, scalar or 16).
    """

    def __init__(self, layout, kinematics=None, kp=3.0, taxel_threshold: float = 0.01):
        self.kinematics = HandKinematics() if kinematics is None else kinematics
        self.num_taxels = len(layout.bodies)
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (NUM_JOINTS,)).copy()
        if not np.all(self.kp > 0):
            raise ValueError(f"kp: expected positive gains, got {self.kp.tolist()}")
        self.taxel_threshold = float(taxel_threshold)
        bodies = np.asarray(layout.bodies)
        fingers = np.asarray(layout.fingers)
        positions = np.asarray(layout.positions, dtype=float)
        normals = np.asarray(layout.normals, dtype=float)
        self._palm = np.flatnonzero(fingers == "palm")
        # per finger: list of (body, taxel indices, r x n in body frame, normals in body frame)
        self._groups = []
        for finger in FINGERS:
            groups = []
            for body in dict.fromkeys(bodies[fingers == finger].tolist()):
                idx = np.flatnonzero((bodies == body) & (fingers == finger))
                groups.append((body, idx, np.cross(positions[idx], normals[idx]), normals[idx]))
            self._groups.append(groups)
        # every group's taxels back to back, for one reduction per tick (the largest reading per group)
        sizes = [len(g[1]) for groups in self._groups for g in groups]
        self._group_taxels = np.concatenate([g[1] for groups in self._groups for g in groups]) if sizes \
            else np.zeros(0, dtype=int)
        self._group_starts = np.cumsum([0] + sizes[:-1])
        self._group_finger = [i for i, groups in enumerate(self._groups) for _ in groups]

    def linearise(self, q: np.ndarray, tactile: np.ndarray, contact_stiffness: float) -> ForceLinearisation:
        """The linearisation at measured joint angles ``q`` (16) and skin reading ``tactile`` (3N).

        Only the bodies whose taxels read a force take part (their largest readings come from one
        reduction over every body's taxels); each such body costs one Jacobian."""
        tactile = np.asarray(tactile, dtype=float)
        if tactile.shape != (3 * self.num_taxels,):
            raise ValueError(f"tactile: expected {3 * self.num_taxels} values, got {tactile.shape}")
        normal = tactile[2::3]
        normal = np.where(normal > self.taxel_threshold, normal, 0.0)
        force = np.zeros(4)
        gain = np.zeros((4, 4))
        share = _ONES.copy()
        peak = np.zeros(4)
        k_servo = _INFS.copy()
        k_eff = np.zeros(4)
        in_contact = np.zeros(4, dtype=bool)
        if len(self._group_starts):
            # readings are >= 0 (or NaN -> 0): a body reads a force where its largest reading is > 0
            tops = np.maximum.reduceat(normal[self._group_taxels], self._group_starts).tolist()
            touched = [i for i, t in zip(self._group_finger, tops) if t > 0.0]
        else:
            tops, touched = [], []
        if touched:
            self.kinematics.set_positions(q)
        g = 0
        for i, groups in enumerate(self._groups):
            if i not in touched:
                g += len(groups)
                continue
            a = np.zeros(NUM_JOINTS)
            total = 0.0
            top = 0.0
            for body, idx, r_cross_n_B, n_B in groups:
                t, g = tops[g], g + 1
                if not t > 0.0:
                    continue
                f = normal[idx]
                J, R = self.kinematics.body_jacobian(body)
                # sum_k f_k (J_v^T n_k + J_w^T (r_k x n_k)), with r x n rotated as a vector
                n_sum = R @ (f @ n_B)
                m_sum = R @ (f @ r_cross_n_B)
                a += J[3:].T @ n_sum + J[:3].T @ m_sum
                total += float(_sum(f))
                top = max(top, t)
            a = a[4 * i:4 * i + 4] / total
            compliance = float(_sum(a * a / self.kp[4 * i:4 * i + 4]))
            k_servo[i] = 1.0 / compliance if compliance > 0 else np.inf
            k_eff[i] = 1.0 / (1.0 / contact_stiffness + compliance)
            gain[i] = k_eff[i] * a
            force[i] = total
            share[i] = top / total
            peak[i] = top
            in_contact[i] = True
        palm = float(_sum(normal[self._palm]))
        return ForceLinearisation(force, palm, gain, share, peak, k_servo, k_eff, in_contact)
