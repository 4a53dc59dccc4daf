r"""One tick of the safety filter on plain arrays: labels -> limits, skin -> force model -> QP.

:class:`SafetyCore` is what :class:`safety_qp.system.SafetyFilter` runs at every control tick,
usable without Drake's systems framework (tests, benchmarks, the real hand's loop); its
settings are a :class:`safety_qp.config.SafetyConfig`. Why each rule is there, and what it
changed in closed loop, is in ``docs/safety.md``.

1. any NaN or inf input (proposal, joint angles, tactile) -> fallback, the QP is not run;
2. labels -> the limits row in force (:mod:`safety_qp.row_in_force`, with the object's
   overrides): 0/1 labels -> class key -> its row, an invalid 0/1 vector (both of a pair) the
   ``default`` row, reported as class index -1; probabilities -> the plausible classes at
   ``label_confidence`` -> the row of the one class when every pair is sure, else the cautious
   row over the plausible classes (each bound the most cautious), reported as class index -2
   with the classes' bitmask. Labels with a NaN, an inf or a value outside [0, 1] say nothing
   about the object: the cautious row over all 8 classes (the tick runs; it does not fall back);
3. force model at the measured joint angles, around the last command (the command in force
   when the skin was read); 3b. (``servo_lag``) the predicted force of holding that command adds
   the part of the servo error that has not yet become force (:meth:`SafetyCore.servo_lag_force`):
   a finger still closing in on a clamped command would otherwise press on after the clamp;
3c. (``contact_memory``) a finger the skin no longer reads keeps its last linearisation for
   ``contact_memory`` seconds (:meth:`SafetyCore.remember`): its force at a command x is
   predicted as :math:`\hat F_i = F^{mem}_i + g^{mem}_i{}^T (x - q^{mem})` from the force and
   gain of its last reading and the command then in force. The QP leaves it free (its force is
   not measured, so it takes no share of the total); its step :math:`\delta` is then scaled
   back toward the last command so that it may open freely but press only into what the
   limits leave: :math:`\hat F_i(q_{last} + \lambda\delta) \le \max(\hat F_i(q_{last}),
   b_i)`, :math:`b_i = \min(U_i, T - \hat F_{rest})` (scaling toward the held command keeps
   every joint, rate and other finger's bound: the finger's rows are its own). Off by default
   (``contact_memory = 0``);
4. the per-finger bound is ``min(finger_max, taxel_max / largest taxel share)``; the minimum
   grip engages only once the hand already presses with ``min_grip_engage * min_grip`` (an
   object is held), so an approaching finger is not pushed into a first touch;
4b. (``force_rise_time``, default 0.2 s) the finger and total bounds limit the force's rise per
   tick (:meth:`SafetyCore.rise_bounds`): the force model is quasi-static, and a finger stepping
   fast into its contact presses harder than it predicts;
4d. (``contact_finger_speed``, default 2 rad/s) the joints of a finger the skin reads move at
   most that fast, the others at ``max_joint_speed`` (the QP's per-joint rates);
5. the QP; a failed solve holds the last command (never a force increase: the predicted force
   of holding is the force now) and is reported as a fallback;
5b. (``free_finger_speed``, default 1 rad/s) while the hand presses with at least
   ``free_finger_engage`` of the total limit, a finger the skin does not read moves at most
   that fast (:meth:`SafetyCore._slow_free_fingers`): it may be pressing where
   the skin cannot see. With ``free_finger_ramp`` below the engage fraction the rate falls
   linearly from the joint rate limit at ``free_finger_ramp`` of the total limit to
   ``free_finger_speed`` at ``free_finger_engage`` (:meth:`SafetyCore.free_finger_step_at`);
   at the ramp's default (= engage) it is a step.

A limits row may carry its own ``free_finger_speed``, ``free_finger_ramp`` and
``contact_memory`` (``safety_qp/data/limits.yaml``); they replace the config's for that class
(the shipped soft rows: 0.05 rad/s from 0.35 to 0.5 of the total limit, a 0.2 s memory).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from safety_qp.config import SafetyConfig, validate_safety
from safety_qp.force_model import ForceLinearisation, ForceModel
from safety_qp.limits import DEFAULT_KEY, LimitsTable
from safety_qp.qp import STATUS_NONFINITE, ForceBounds, QpResult, QpSettings, SafetyQp
from safety_qp.row_in_force import CLASS_INVALID, RowInForce, row_in_force

NJ = 16


@dataclass
class TickResult:
    command: np.ndarray  # (16,) within the joint limits, always finite
    status: int  # OSQP status_val, or qp.STATUS_NONFINITE / STATUS_REJECTED
    fallback: bool  # the last command was held
    clamped: bool  # a force limit shaped the command
    predicted_total: float  # N at the command (NaN where unknown)
    total_limit: float  # N, the row's total_max
    class_index: int  # ALL_KEYS index of the limits row; -1: invalid labels (default used); -2: cautious row
    qp: Optional[QpResult] = None
    forces: Optional[ForceLinearisation] = None
    memory: Optional[np.ndarray] = None  # (4, MEMORY_WIDTH) the contact memory after this tick
    remembered: int = 0  # fingers predicted from memory this tick
    plausible: int = 0  # bitmask of the classes whose rows made the row in force (safety_qp.row_in_force)


MEMORY_WIDTH = 10  # per finger: age (s; inf: none), force (N), gain (4, N/rad), command (4, rad)


def empty_memory() -> np.ndarray:
    """A contact memory with no finger remembered."""
    memory = np.zeros((4, MEMORY_WIDTH))
    memory[:, 0] = np.inf
    return memory


_sum, _all, _any = np.add.reduce, np.logical_and.reduce, np.logical_or.reduce


def _all_finite(*arrays: np.ndarray) -> bool:
    """Every entry of every array finite. One finite sum vouches for all of them (a NaN or inf
    anywhere makes it NaN or inf); a sum that overflows is checked entry by entry. (The ufuncs
    are called directly on the tick's path, here and below: numpy's Python-level wrappers
    (``np.clip``, ``np.any``, ``ndarray.sum``) cost several times the work on a 16-vector, the
    more so with the caches cold from the physics step in between.)"""
    if math.isfinite(sum(float(_sum(a)) for a in arrays)):
        return True
    return all(bool(_all(np.isfinite(a))) for a in arrays)



class SafetyCore:
    """The filter's state-free logic plus its caches (kinematics, one persistent QP).

    ``layout``: skin layout; ``limits``: :class:`LimitsTable`; ``object_name``: key of the
    per-object overrides (None: none); ``config``: :class:`SafetyConfig` (None: its defaults),
    whose fields ``settings`` may replace (``SafetyCore(layout, limits, horizon=10)``); ``kp``:
    joint PD gain (N*m/rad); ``control_period`` (s) and the config's ``max_joint_speed``
    (rad/s) give the per-tick rate limit; ``qp_settings``: the QP's own (its horizon and rate
    limit come from the config); ``kinematics``: a shared :class:`HandKinematics` (None: one of
    its own). ``config.limits``, ``labels_override`` and ``enabled`` are the caller's to read.
    """

    def __init__(self, layout, limits: LimitsTable, object_name: Optional[str] = None, *, kp: float = 3.0,
                 control_period: float = 0.01, qp_settings: Optional[QpSettings] = None, kinematics=None,
                 config: Optional[SafetyConfig] = None, **settings):
        self.config = c = validate_safety(dataclasses.replace(config or SafetyConfig(), **settings), "SafetyCore",
                                          files=False)
        self.layout = layout
        self.limits = limits
        self.object_name = object_name
        self.num_taxels = len(layout.bodies)
        self.force_model = ForceModel(layout, kinematics=kinematics, kp=kp)
        kin = self.force_model.kinematics
        self.lower, self.upper = kin.lower.copy(), kin.upper.copy()
        self.control_period = float(control_period)
        qp_settings = dataclasses.replace(qp_settings or QpSettings(), horizon=int(c.horizon),
                                          rate_limit=float(c.max_joint_speed) * self.control_period)
        self.qp = SafetyQp(self.lower, self.upper, qp_settings)
        self.min_grip_engage = float(c.min_grip_engage)
        self.servo_lag = bool(c.servo_lag)
        self.contact_memory = float(c.contact_memory)
        self.force_rise_time = float(c.force_rise_time)
        self.free_finger_step = float(c.free_finger_speed) * self.control_period  # rad per tick
        self.free_finger_engage = float(c.free_finger_engage)
        self.free_finger_ramp = self.free_finger_engage if c.free_finger_ramp is None else float(c.free_finger_ramp)
        self.contact_finger_step = min(float(c.contact_finger_speed) * self.control_period, qp_settings.rate_limit)
        self._rates_for = None  # the contact pattern the QP's joint rates were set for
        self._free_joints = {}  # (contact pattern, remembered fingers) -> (16,) joints step 5b slows
        self.label_confidence = float(c.label_confidence)
        # what a row's unset approach rule stands for when rows are combined (a cautious row)
        self._unset = {"free_finger_speed": float(c.free_finger_speed), "free_finger_ramp": self.free_finger_ramp,
                       "contact_memory": self.contact_memory}
        self._rows = {}  # label vector -> RowInForce (the first 64 vectors seen)
        self._cautious = {}  # plausible bitmask -> RowInForce of a cautious row (at most 256)

    def row_for(self, labels: np.ndarray) -> RowInForce:
        """``(row, class index, plausible bitmask)`` in force for a 6-vector of labels (step 2,
        :func:`safety_qp.row_in_force.row_in_force` at ``label_confidence``)."""
        cache_key = tuple(np.asarray(labels, dtype=float).tolist())
        hit = self._rows.get(cache_key)
        if hit is None:
            hit = row_in_force(self.limits, labels, self.object_name, self.label_confidence, self._unset,
                               self._cautious)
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
        gain, k_eff, force = forces.gain, forces.k_eff, forces.force
        error = None  # q_cmd - q, once a finger touches
        for i, touching in enumerate(forces.in_contact.tolist()):
            if touching:
                if error is None:
                    error = np.subtract(last, q)
                j = slice(4 * i, 4 * i + 4)
                a = gain[i] / k_eff[i]
                lag[i] = gain[i] @ (error[j] - a * force[i] / kp[j])
        return np.maximum(lag, 0.0)

    def remember(self, memory: np.ndarray, forces: ForceLinearisation, hold: np.ndarray, last: np.ndarray,
                 window: Optional[float] = None):
        r"""Step 3c: ``(memory after this tick, remembered)``.

        Fingers in contact refresh their entry (age 0, the hold force, the gain, ``last``);
        the others age by a control period and, while younger than ``contact_memory``, are
        listed in ``remembered`` as ``(finger, c_i, g_i)`` with :math:`c_i = F^{mem}_i +
        g^{mem}_i{}^T (q_{last} - q^{mem})` their predicted force at the last command.
        ``window``: seconds a finger is remembered (None: ``contact_memory``)."""
        window = self.contact_memory if window is None else float(window)
        new = np.array(memory, dtype=float, copy=True)
        remembered = []
        for i in range(4):
            j = slice(4 * i, 4 * i + 4)
            if forces.in_contact[i]:
                new[i, 0], new[i, 1], new[i, 2:6], new[i, 6:10] = 0.0, hold[i], forces.gain[i], last[j]
                continue
            age = new[i, 0] + self.control_period
            if not (age <= window + 1e-9 and _all(np.isfinite(new[i, 1:]))):
                new[i, 0] = np.inf
                continue
            new[i, 0] = age
            g = new[i, 2:6].copy()
            remembered.append((i, float(new[i, 1] + g @ (last[j] - new[i, 6:10])), g))
        return new, remembered

    def rise_bounds(self, finger_max: np.ndarray, total_max: float, hold: np.ndarray, palm: float):
        r"""Step 4b: the finger and total bounds with the force rise limited to one
        ``force_rise_time`` (t_r) ramp from 0 to the limit: with :math:`\Delta t` the control
        period,

        .. math::

            U'_i = \min(U_i,\ c_i + U_i \Delta t / t_r), \qquad
            T' = \min(T,\ F_{palm} + \textstyle\sum_i c_i + T \Delta t / t_r)

        (:math:`c_i` the predicted force of holding the last command). The force model is
        quasi-static (assumption 1 of :mod:`safety_qp.force_model`): a finger in contact that
        steps fast presses harder than the model says, by its contact's damping and the
        object's motion. Holding (the last command) stays
        feasible: :math:`c_i \le U'_i`; a force over its limit still has to fall (the QP's
        relaxation raises a bound only to what the joints can reach)."""
        frac = self.control_period / self.force_rise_time
        hold = np.asarray(hold, dtype=float).tolist()
        finger = [min(u, c + u * frac) for u, c in zip(np.asarray(finger_max, dtype=float).tolist(), hold)]
        held = 0.0
        for c in hold:  # left to right, as numpy sums 4 numbers
            held += c
        return finger, min(float(total_max), float(palm + held + total_max * frac))

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` (16) within the joint limits, a NaN or inf entry taken as 0 first (a new array)."""
        q = np.asarray(q, dtype=float)
        if not math.isfinite(_sum(q)):  # one finite sum vouches for every entry
            q = np.nan_to_num(q, nan=0.0, posinf=0.0, neginf=0.0)
        return np.minimum(np.maximum(q, self.lower), self.upper)  # np.clip's numbers

    def step(self, proposal, state, tactile, labels, last_command, memory: Optional[np.ndarray] = None) -> TickResult:
        """One tick. ``memory`` (4, ``MEMORY_WIDTH``) is the contact memory the last tick
        returned (None, or ``contact_memory = 0``: step 3c off); the result carries the new one
        (None when off)."""
        last = self.clip(last_command)
        proposal = np.asarray(proposal, dtype=float).reshape(-1)
        q = np.asarray(state, dtype=float).reshape(-1)[:NJ]
        tactile = np.asarray(tactile, dtype=float).reshape(-1)
        labels = np.asarray(labels, dtype=float).reshape(-1)
        labels_ok = labels.shape == (6,)
        row, index, plausible = self.row_for(labels) if labels_ok else \
            (self.limits.row(DEFAULT_KEY, self.object_name), CLASS_INVALID, 0)
        if not (labels_ok and _all_finite(proposal, q, tactile)):
            kept = None if memory is None else np.array(memory, dtype=float, copy=True)
            return TickResult(last, STATUS_NONFINITE, True, False, math.nan, row.total_max, index, memory=kept,
                              plausible=plausible)
        forces = self.force_model.linearise(q, tactile, row.contact_stiffness)
        # the 4 fingers' numbers as Python floats from here (numpy's per-call cost is most of a
        # 4-vector operation's): the same IEEE operations, so the same numbers
        contact, force, measured = forces.in_contact.tolist(), forces.force.tolist(), forces.total
        grip = row.min_grip if (row.min_grip > 0 and measured >= self.min_grip_engage * row.min_grip) else 0.0
        if self.servo_lag:
            hold = [f + lag for f, lag in zip(force, self.servo_lag_force(forces, q, last).tolist())]
        else:
            hold = force
        remembered, new_memory = [], None
        window = self.contact_memory if row.contact_memory is None else row.contact_memory
        if memory is not None and window > 0:  # off: no per-tick work, nothing stored
            new_memory, remembered = self.remember(memory, forces, hold, last, window)
        # step 4: the taxel limit over the largest share (> 0) where the skin reads the finger
        taxel_max, row_max = self.limits.taxel_max, float(row.finger_max)
        finger_max = [min(row_max, taxel_max / share) if touching else row_max
                      for touching, share in zip(contact, forces.share.tolist())]
        finger_bound, total_bound = finger_max, row.total_max
        if self.force_rise_time > 0:
            finger_bound, total_bound = self.rise_bounds(finger_bound, total_bound, hold, forces.palm)
        bounds = ForceBounds(gain=forces.gain, hold=hold, palm=forces.palm, finger_max=finger_bound,
                             total_max=total_bound, min_grip=grip)
        self._set_joint_rates(contact)
        result = self.qp.solve(proposal, last, bounds)
        command, total, clamped = result.command, result.total_force, result.clamped
        if remembered and result.ok:
            command, total, scaled = self._scale_remembered(command, last, remembered, finger_max,
                                                            row.total_max, total)
            clamped = clamped or scaled
        free_step = self.free_finger_step_at(measured, row)
        if result.ok and free_step < self.qp.settings.rate_limit:
            skip = {i for i, _, _ in remembered}
            command, slowed = self._slow_free_fingers(command, last, contact, skip, free_step)
            clamped = clamped or slowed
        return TickResult(command, result.status, not result.ok, clamped, total, row.total_max, index, result,
                          forces, new_memory, len(remembered), plausible)

    def _set_joint_rates(self, in_contact: np.ndarray) -> None:
        """Step 4d: the joints of a finger the skin reads move at most ``contact_finger_speed``,
        the others at ``max_joint_speed`` (set on the QP only when the contact pattern changes)."""
        key = tuple(bool(k) for k in in_contact) if not isinstance(in_contact, list) else tuple(in_contact)
        if key == self._rates_for:
            return
        rates = np.full(NJ, self.qp.settings.rate_limit)
        for i in np.flatnonzero(key):
            rates[4 * i:4 * i + 4] = self.contact_finger_step
        self.qp.set_joint_rates(rates)
        self._rates_for = key

    def free_finger_step_at(self, total: float, row) -> float:
        r"""Step 5b's rate (rad per tick) for a finger the skin does not read, at the measured
        total force :math:`F` under limits ``row`` (total limit :math:`T`): the joint rate limit
        :math:`r` up to :math:`e_0 T` (``free_finger_ramp``), ``free_finger_speed`` :math:`r_f`
        from :math:`e_1 T` (``free_finger_engage``), linear between:
        :math:`r - (r - r_f) (F - e_0 T) / ((e_1 - e_0) T)`. The row's own ``free_finger_speed``
        and ``free_finger_ramp`` (where set) replace the filter's; the ramp is at most
        :math:`e_1`."""
        r = self.qp.settings.rate_limit
        r_free = self.free_finger_step if row.free_finger_speed is None else row.free_finger_speed * self.control_period
        ramp = self.free_finger_ramp if row.free_finger_ramp is None else min(row.free_finger_ramp,
                                                                              self.free_finger_engage)
        high, low = self.free_finger_engage * row.total_max, ramp * row.total_max
        if r_free >= r or total < low:
            return r
        if total >= high:
            return r_free
        return r - (r - r_free) * (total - low) / (high - low)

    def _slow_free_fingers(self, command, last, in_contact, skip, r):
        r"""Step 5b: while the hand presses with at least ``free_finger_engage`` of the total
        limit, a finger the skin does not read moves at most ``free_finger_speed`` (rad/s; off at
        or above the joint rate limit): its step toward the last command is clipped (both ends lie
        inside the joint limits, and its force rows are zero, so every bound still holds). Such a
        finger may be pressing where the skin cannot see (the thumb's unskinned link side) or
        about to touch."""
        key = (tuple(np.asarray(in_contact, dtype=bool).tolist()), frozenset(skip))
        free = self._free_joints.get(key)
        if free is None:  # the joints of the fingers neither touching nor remembered (16 patterns)
            free = self._free_joints[key] = np.repeat([not (k[1] or k[0] in skip) for k in enumerate(key[0])], 4)
        delta = command - last
        step = np.minimum(np.maximum(delta, -r), r)  # np.clip's numbers
        slowed = bool(_any((step != delta) & free))
        return np.where(free, last + step, command), slowed

    def _scale_remembered(self, command, last, remembered, finger_max, total_max, total):
        r"""Scale each remembered finger's step :math:`\delta = x_i - q_{last,i}` by
        :math:`\lambda \in [0, 1]` so that :math:`c_i + \lambda g_i^T \delta \le \max(c_i,
        b_i)`, :math:`b_i = \min(U_i, T - \hat F_{rest}) - m` (``force_margin`` m): opening is
        free, pressing takes only what the finger and total limits leave."""
        command = command.copy()
        margin = self.qp.settings.force_margin
        scaled = False
        for i, c, g in remembered:
            j = slice(4 * i, 4 * i + 4)
            step = command[j] - last[j]
            bound = min(float(finger_max[i]), total_max - total) - margin
            rise = float(g @ step)
            if rise > 0.0 and c + rise > bound:
                command[j] = last[j] + step * max(0.0, (bound - c) / rise)
                scaled = True
            total += max(0.0, c + float(g @ (command[j] - last[j])))
        return command, total, scaled
