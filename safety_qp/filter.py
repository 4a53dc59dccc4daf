"""One tick of the safety filter on plain arrays: labels -> limits, skin -> force model -> QP.

:class:`SafetyCore` is what :class:`safety_qp.system.SafetyFilter` runs at every control tick,
usable without Drake's systems framework (tests, benchmarks, the real hand's loop):

1. any NaN or inf input (proposal, joint angles, tactile, labels) -> fallback, the QP is not run;
2. labels -> class key -> limits row (with the object's overrides); a finite but invalid label
   vector (both of a pair, not 0/1) uses the ``default`` row and reports class index -1;
3. force model at the measured joint angles, around the last command (the command in force
   when the skin was read); 3b. (``servo_lag``) the predicted force of holding that command adds
   the part of the servo error that has not yet become force (:meth:`SafetyCore.servo_lag_force`):
   without it a finger still closing in on a clamped command kept pressing harder after the
   clamp (measured: 1.9x the total limit on the sponge);
4. the per-finger bound is ``min(finger_max, taxel_max / largest taxel share)``; the minimum
   grip engages only once the hand already presses with ``min_grip_engage * min_grip`` (an
   object is held), so an approaching finger is not pushed into a first touch;
5. the QP; a failed solve holds the last command (never a force increase: the predicted force
   of holding is the force now) and is reported as a fallback.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from safety_qp.force_model import ForceLinearisation, ForceModel
from safety_qp.limits import ALL_KEYS, DEFAULT_KEY, LimitsTable, class_key
from safety_qp.qp import STATUS_NONFINITE, ForceBounds, QpResult, QpSettings, SafetyQp

NJ = 16


@dataclass
class TickResult:
    command: np.ndarray  # (16,) within the joint limits, always finite
    status: int  # OSQP status_val, or qp.STATUS_NONFINITE / STATUS_REJECTED
    fallback: bool  # the last command was held
    clamped: bool  # a force limit shaped the command
    predicted_total: float  # N at the command (NaN where unknown)
    total_limit: float  # N, the row's total_max
    class_index: int  # ALL_KEYS index of the limits row, -1: invalid labels (default used)
    qp: Optional[QpResult] = None
    forces: Optional[ForceLinearisation] = None


class SafetyCore:
    """The filter's state-free logic plus its caches (kinematics, one persistent QP).

    ``layout``: skin layout; ``limits``: :class:`LimitsTable`; ``object_name``: key of the
    per-object overrides (None: none); ``horizon``: H; ``kp``: joint PD gain (N*m/rad);
    ``control_period`` (s) and ``max_joint_speed`` (rad/s) give the per-tick rate limit.
    """

    def __init__(self, layout, limits: LimitsTable, object_name: Optional[str] = None, horizon: int = 1,
                 kp: float = 3.0, control_period: float = 0.01, max_joint_speed: float = 2.0,
                 min_grip_engage: float = 0.5, qp_settings: Optional[QpSettings] = None, kinematics=None,
                 servo_lag: bool = True):
        self.layout = layout
        self.limits = limits
        self.object_name = object_name
        self.num_taxels = len(layout.bodies)
        self.force_model = ForceModel(layout, kinematics=kinematics, kp=kp)
        kin = self.force_model.kinematics
        self.lower, self.upper = kin.lower.copy(), kin.upper.copy()
        settings = dataclasses.replace(qp_settings or QpSettings(), horizon=int(horizon),
                                       rate_limit=float(max_joint_speed) * float(control_period))
        self.qp = SafetyQp(self.lower, self.upper, settings)
        self.min_grip_engage = float(min_grip_engage)
        self.servo_lag = bool(servo_lag)
        self._rows = {}

    def row_for(self, labels: np.ndarray):
        """``(ClassLimits, class index)`` for a label vector (invalid: default row, index -1)."""
        cache_key = tuple(float(x) for x in labels)
        hit = self._rows.get(cache_key)
        if hit is None:
            try:
                key = class_key(labels)
                index = ALL_KEYS.index(key)
            except ValueError:
                key, index = DEFAULT_KEY, -1
            hit = (self.limits.row(key, self.object_name), index)
            if len(self._rows) < 64:
                self._rows[cache_key] = hit
        return hit

    def servo_lag_force(self, forces: ForceLinearisation, q: np.ndarray, last: np.ndarray) -> np.ndarray:
        r"""(4,) N the finger forces still have to rise by if ``last`` is held (step 3b).

        At rest under its PD servo a touching finger satisfies :math:`K_p (q_{cmd} - q) = a_i F_i`
        (:mod:`safety_qp.force_model`), so with the hand still moving toward the command the
        part :math:`\ell_i = (q_{cmd} - q) - K_p^{-1} a_i F_i` of the servo error has not yet
        turned into force; it will add :math:`g_i^T \ell_i` once the finger settles. Only a rise
        counts (a finger still closing in); a negative lag, or the links' own weight in the
        servo error, never lowers the prediction below the force measured now."""
        kp = self.force_model.kp
        lag = np.zeros(4)
        for i in np.flatnonzero(forces.in_contact):
            j = slice(4 * i, 4 * i + 4)
            a = forces.gain[i] / forces.k_eff[i]
            lag[i] = forces.gain[i] @ ((last[j] - q[j]) - a * forces.force[i] / kp[j])
        return np.maximum(lag, 0.0)

    def clip(self, q: np.ndarray) -> np.ndarray:
        q = np.nan_to_num(np.asarray(q, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
        return np.clip(q, self.lower, self.upper)

    def step(self, proposal, state, tactile, labels, last_command) -> TickResult:
        last = self.clip(last_command)
        proposal = np.asarray(proposal, dtype=float).reshape(-1)
        q = np.asarray(state, dtype=float).reshape(-1)[:NJ]
        tactile = np.asarray(tactile, dtype=float).reshape(-1)
        labels = np.asarray(labels, dtype=float).reshape(-1)
        labels_ok = labels.shape == (6,) and bool(np.isfinite(labels).all())
        row, index = self.row_for(labels) if labels_ok else (self.limits.row(DEFAULT_KEY, self.object_name), -1)
        if not (labels_ok and np.isfinite(proposal).all() and np.isfinite(q).all()
                and np.isfinite(tactile).all()):
            return TickResult(last, STATUS_NONFINITE, True, False, math.nan, row.total_max, index)
        forces = self.force_model.linearise(q, tactile, row.contact_stiffness)
        with np.errstate(divide="ignore"):
            taxel_bound = np.where(forces.in_contact, self.limits.taxel_max / forces.share, np.inf)
        grip = row.min_grip if (row.min_grip > 0 and forces.total >= self.min_grip_engage * row.min_grip) else 0.0
        hold = forces.force + self.servo_lag_force(forces, q, last) if self.servo_lag else forces.force
        bounds = ForceBounds(gain=forces.gain, hold=hold, palm=forces.palm,
                             finger_max=np.minimum(row.finger_max, taxel_bound), total_max=row.total_max,
                             min_grip=grip)
        result = self.qp.solve(proposal, last, bounds)
        return TickResult(result.command, result.status, not result.ok, result.clamped, result.total_force,
                          row.total_max, index, result, forces)
