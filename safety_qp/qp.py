r"""The model-predictive safety QP, solved by one persistent OSQP object.

Decision variables over a horizon of H control steps, per step h = 0..H-1: :math:`x_h` (16
joint targets) and :math:`s_h` (slack of the minimum grip, N). With :math:`x_{-1} = q_{prev}`
(the last command), :math:`\bar p` the proposal clipped to the joint limits and
:math:`p_h = q_{prev} + \frac{h+1}{H}(\bar p - q_{prev})` (``interpolate``; else :math:`p_h = \bar p`):

.. math::

    \min \sum_h \|x_h - p_h\|^2_{W} + w_d \|x_h - x_{h-1}\|^2 + \rho_2 s_h^2 + \rho_1 s_h

The force model (:mod:`safety_qp.force_model`) predicts finger i's normal force
:math:`\hat F_{i,h} = c_i + g_i^T (x_h - q_{prev})`, with :math:`c_i \ge 0` the force if the last
command is held and :math:`g_i` its gain over the joints ``FORCE_JOINTS[i]`` (finger i's own).
Constraints, every step h:

- joint limits :math:`lo \le x_h \le hi`; rate limit :math:`|x_h - x_{h-1}| \le r` (elementwise);
- per finger :math:`0 \le \hat F_{i,h} \le U_{i,h}` (the per-finger and per-taxel limits). The
  lower bound keeps the linear prediction inside its range of validity (a finger is not
  commanded past its predicted release within one tick; it is free once the skin reads no
  contact) and makes the clip :math:`\max(0, \hat F)` exact, so the sum below is the true total;
- total :math:`F_{palm} + \sum_i \hat F_{i,h} \le T_h`;
- minimum grip (for heavy objects, once grasped) :math:`F_{palm} + \sum_i \hat F_{i,h} + s_h \ge
  G_h`, :math:`s_h \ge 0`, weighted by :math:`\rho_1, \rho_2` (soft). Soft:
  :math:`G_h = \min(F_{min}, \bar G_h - \kappa)` with :math:`\bar G_h` the most total force that
  the finger bounds, the total bound and the joints allow at step h and :math:`\kappa` =
  ``grip_margin``: a grip the limits forbid is asked only up to what they allow (the slack then
  stays 0 and ADMM does not fight two opposed bounds). Hard (``min_grip_soft=False``, to test
  the fallback): :math:`s_h = 0` and :math:`G_h = F_{min}`, which can be infeasible.

The total and the minimum grip share one row, :math:`G_h \le F_{palm} + \sum_i \hat F_{i,h} + s_h
\le T_h`: the optimum has :math:`s_h = \max(0, G_h - F_{palm} - \sum_i \hat F_{i,h})`, so the
shared row holds exactly when both rows do, given :math:`G_h \le T_h` (soft: ensured by
``grip_margin >= force_margin``; hard: :math:`G_h > T_h` is reported infeasible without a
solve). Where the finger rows already imply the total's upper bound (the contact fingers'
bounds sum to at most it; with a single contact finger its row takes the smaller of the two)
the bound is lifted. Both leave the solution as it is and remove rows parallel to others, on
which ADMM needs more iterations. The grip row is left out (every step) where no reachable
command falls short of :math:`G_h` at any step.

Bounds that cannot be met. With :math:`m^+_{i,h} = \max(0, m_{i,h})`, :math:`m_{i,h}` the
smallest :math:`\hat F_{i,h}` the joint and rate limits allow after h+1 steps (separable per
joint, so every finger reaches its own at once) and :math:`\alpha` = ``relax_rate``:
:math:`U_{i,h} = \max(U^{lim}_i,\ c_i - \alpha (c_i - m^+_{i,h}) + \delta)` and
:math:`T_h = \max(T^{lim},\ F_{palm} + \sum_i [c_i - \alpha (c_i - m^+_{i,h})] + \delta)`: a force
already over its limit must fall at least at the fraction :math:`\alpha` of the fastest rate the
joints allow until it meets the limit (never increase), and the QP (with a soft grip) is always
feasible, with room to spare (a feasible set squeezed to one point makes ADMM crawl). Inside
the QP the bounds are tightened by ``force_margin``, so OSQP's tolerance cannot push a force
over them. Forces so far over every limit that their size no longer matters are capped (at
:math:`\max(U^{lim}_i, T^{lim}) + |g_i|_1 H r + 1` N; limits, palm and grip at 1e6 N) so that
OSQP's data stay O(limits).

Scaling. The variables are the changes :math:`\delta x_h = x_h - q_{prev}`, so every row is
O(limits) and OSQP's relative tolerance stays small in absolute terms. OSQP's slack variable is
:math:`s_h /` ``slack_scale`` (0.1 N per unit): OSQP's relative tolerances scale with
:math:`\|q\|_\infty`, which a slack cost of :math:`\rho_1` = 10 per N would set where the
tracking terms are O(0.1); a stage "at 1e-3" then stops with dual residuals near 1e-2 and its
polishing guesses the wrong active set. ``rho`` starts at ``QpSettings.rho`` and is reset to it
before a tick whenever the last solve adapted it (a rho adapted to one tick's problem slows the
next; a reset refactors the KKT matrix, so it is skipped when rho is unchanged). The solve runs
in stages (:mod:`safety_qp.qp_solver`).

One tick (:meth:`SafetyQp.solve`), the same code for every horizon: read the inputs (one finite
number vouches for all of them), the box rows (the reachable box of every step), the relaxed
bounds and the force rows of every step, the cost, the gains (A's data, only when they
changed), the warm start (H > 1: the last solution shifted a step), OSQP, and the post-check.
The sparsity is fixed (:mod:`safety_qp.qp_problem`): each tick is one update of ``q``, ``l``,
``u`` (and of A's data) and a warm-started solve. Numpy works over the joints of every step,
(H, 16), into preallocated buffers and the rows of ``l``/``u`` in place; the arithmetic over the
4 fingers is scalar Python, step by step (a numpy call on a 4-vector costs more than its
arithmetic). At H = 1 the gain entries of A are two strided slices of its data (``_fast1``);
the result's ``trajectory``, ``finger_force``, ``finger_bound`` and ``total_bound`` are made on
first read. What was measured and tried for this is in ``docs/performance.md`` ("Safety QP").

Another force model. Everything that depends on the shape of the force Jacobian is
:class:`safety_qp.qp_rows.ForceRows` (the entries of the finger and total rows, their values,
the range of each finger's force over the reachable box, the force change of a step), built
from ``safety_qp.force_model.FORCE_JOINTS``. Coupling between fingers (each finger's force on
all 16 joints) is ``FORCE_JOINTS`` (4, 16) and a ``gain`` (4, 16) from the force model; the
rows, the bounds and the post-check follow. (The relaxation above then rests on each finger's
least force being reachable at once, which shared joints do not promise: a tick where it is
not is infeasible and holds the last command.)

A result is accepted only if OSQP reports it solved, it is finite and, after clipping to the
joint and rate box, its predicted forces are within the (unmargined) bounds; otherwise the
last command is held (``ok`` False) and OSQP restarts from that hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import osqp

from safety_qp.force_model import FORCE_JOINTS
from safety_qp.qp_problem import INF, NF, NJ, NV, QpProblem
from safety_qp.qp_rows import ForceRows
from safety_qp.qp_solver import ACCEPTED, STATUS_SOLVED, STATUS_SOLVED_INACCURATE, StagedOsqp

STATUS_NONFINITE = -1  # an input was NaN or inf: QP not run
STATUS_REJECTED = -2  # OSQP's answer failed the post-check
STATUS_NOT_RUN = 0
STATUS_PRIMAL_INFEASIBLE = int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE)
__all__ = ["ForceBounds", "QpResult", "QpSettings", "SafetyQp", "STATUS_NONFINITE", "STATUS_NOT_RUN",
           "STATUS_PRIMAL_INFEASIBLE", "STATUS_REJECTED", "STATUS_SOLVED", "STATUS_SOLVED_INACCURATE"]
_BIG = 1e6  # N; limits above this count as none


@dataclass
class QpSettings:
    horizon: int = 1  # H control steps; the first is applied
    rate_limit: float = 0.02  # rad per control step, every joint
    track_weight: float = 1.0  # W (scalar or 16), rad^-2
    smooth_weight: float = 0.1  # w_d, change from the previous step's command
    slack_weight: float = 1.0  # rho_2 (N^-2)
    slack_linear_weight: float = 10.0  # rho_1 (N^-1): 1 N short costs as much as 3 rad off
    interpolate: bool = True  # p_h ramps from q_prev to the proposal over the horizon
    min_grip_soft: bool = True  # False: s_h = 0 (a hard minimum grip)
    force_margin: float = 1e-3  # N, bounds tightened inside the QP
    relax_margin: float = 2e-3  # N, delta above an unavoidable force (> force_margin)
    relax_rate: float = 0.5  # alpha: over a limit, fall at least this fraction of the fastest
    grip_margin: float = 0.1  # N, the minimum grip stays this far inside what the limits allow
    eps_abs: float = 1e-6  # final ADMM tolerance; with force_margin and the post-check, limits hold
    eps_rel: float = 1e-6
    max_iter: int = 4000
    polish: bool = True
    polish_eps: tuple = (1e-3, 1e-4)  # ADMM to these tolerances first, each time polishing (() : off)
    polish_accept: float = 1e-7  # a polished solution with residuals below this is kept
    polish_max_iter: int = 500  # iteration limit of those stages
    scaling: int = 3  # OSQP's Ruiz iterations, redone at every gain update
    slack_scale: float = 0.1  # N per unit of OSQP's slack variable (module docstring)
    rho: float = 0.1  # initial ADMM step (module docstring)
    adaptive_rho_interval: int = 25  # iterations between OSQP's rho adaptations
    stage_rho: float = 0.0  # > 1: between stages, rho to OSQP's estimate when off by this factor
    check_termination: int = 5  # iterations between convergence checks
    shift_warm_start: bool = True  # H > 1: warm start from the last solution shifted a step
    clamp_tolerance: float = 1e-6  # dual above this on an upper force bound: "clamped"
    reset_rho: bool = True  # start every tick from the initial rho (module docstring)
    osqp_options: dict = field(default_factory=dict)  # more OSQP settings (rho, sigma, ...)


@dataclass
class ForceBounds:
    """What one tick needs from the force model and the limits table (finger order)."""

    gain: np.ndarray  # (4, k) N/rad, dF_i/dq over the joints FORCE_JOINTS[i] (finger i's 4i..4i+3)
    hold: np.ndarray  # (4,) N, c_i >= 0: predicted finger forces if q_prev is held
    palm: float = 0.0  # N, palm force (independent of the command)
    finger_max: np.ndarray = field(default_factory=lambda: np.full(NF, np.inf))  # (4,) U_lim
    total_max: float = np.inf  # T_lim, whole hand, palm included
    min_grip: float = 0.0  # F_min, 0 = none


@dataclass
class QpResult:
    command: np.ndarray  # (16,) the applied (first) step
    trajectory: np.ndarray  # (H, 16)
    status: int  # OSQP status_val, or STATUS_NONFINITE / STATUS_REJECTED
    ok: bool  # False: the last command is held
    finger_force: np.ndarray  # (4,) predicted finger forces at ``command`` (clipped at 0)
    total_force: float  # predicted, palm included
    finger_bound: np.ndarray  # (H, 4) U_{i,h} (after relaxation, before the margin)
    total_bound: np.ndarray  # (H,) T_h
    relaxed: bool  # a bound was raised because the limit could not be met
    clamped: bool  # an upper force bound or the minimum grip shaped the command
    slack: float  # s_0, N of minimum grip not met
    iterations: int
    solve_time: float  # s, OSQP's own


def _lazy_array(name: str, make):
    """A ``QpResult`` field made by ``make(parts)`` on first read (:class:`_SolvedResult`)."""

    def get(self):
        d = self.__dict__
        value = d.get(name)
        if value is None:
            value = d[name] = make(d["_parts"])
        return value

    def put(self, value):
        self.__dict__[name] = value

    return property(get, put)


def _trajectory(cmd: np.ndarray, x: np.ndarray, q: Optional[np.ndarray]) -> np.ndarray:
    """(H, 16): the command, then q_prev + dx_h of the later steps (``q`` None: H = 1)."""
    if q is None:
        return cmd[None].copy()
    trajectory = x.reshape(-1, NV)[:, :NJ] + q
    trajectory[0] = cmd
    return trajectory


class _SolvedResult(QpResult):
    """The ``QpResult`` of a solved tick: ``trajectory`` (H, 16), ``finger_force`` (4,),
    ``finger_bound`` (H, 4) and ``total_bound`` (H,) are made when first read (the filter never
    reads them) from the tick's ``_parts`` = (finger forces, U per step, T per step, command,
    OSQP's solution, q_prev or None at H = 1). Fresh arrays, as ``QpResult``'s; the
    constructor is ``QpResult``'s (``dataclasses.replace``, copies)."""

    trajectory = _lazy_array("trajectory", lambda p: _trajectory(*p[3:]))
    finger_force = _lazy_array("finger_force", lambda p: np.array(p[0]))
    finger_bound = _lazy_array("finger_bound", lambda p: np.array(p[1]))
    total_bound = _lazy_array("total_bound", lambda p: np.array(p[2]))


_new_result = object.__new__


class SafetyQp(StagedOsqp):
    """One persistent OSQP problem for joint limits ``lower``/``upper`` (16) and ``settings``."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, settings: Optional[QpSettings] = None,
                 force_joints: Optional[np.ndarray] = None):
        """``force_joints``: the force Jacobian's pattern (4, k) (None: ``FORCE_JOINTS``); the
        gains of every tick's :class:`ForceBounds` are (4, k) in its order."""
        self.settings = s = settings or QpSettings()
        _check_settings(s)
        self.lower = np.asarray(lower, dtype=float).copy()
        self.upper = np.asarray(upper, dtype=float).copy()
        if self.lower.shape != (NJ,) or self.upper.shape != (NJ,) or np.any(self.lower > self.upper):
            raise ValueError("lower/upper: expected 16 joint limits with lower <= upper")
        self.H = H = s.horizon
        self.n = NV * H
        self.W = np.broadcast_to(np.asarray(s.track_weight, float), (NJ,)).copy()
        self._rows = rows = ForceRows(FORCE_JOINTS if force_joints is None else force_joints)
        problem = QpProblem(s, self.W, rows)
        self.m = problem.m
        self._l, self._u, self._q, self._Ax = problem.l, problem.u, problem.q, problem.Ax
        self._step_shape = (NJ,) if H == 1 else (H, NJ)  # per-step arrays; 1-D at H = 1 (no broadcasting)
        self._q_x, self._track = problem.q_x.reshape(self._step_shape), problem.track.reshape(self._step_shape)
        self._box_l, self._box_u = problem.box_l, problem.box_u
        self._box_l0, self._box_u0 = self._box_l[0], self._box_u[0]  # the applied step's box
        self._force_rows, self._force_l, self._force_u = problem.force_rows, problem.force_l, problem.force_u
        self._gain_pos, self._gain_src, self._gain_slices = problem.gain_pos, problem.gain_src, problem.gain_slices
        self._fast1 = self._gain_slices is not None  # H = 1: the gains as two strided slices of A's data
        self._setup_solver(problem.P, self._q, problem.A, self._l, self._u, self._Ax, s)
        self._last_x: Optional[np.ndarray] = None
        self._last_gain: list = [math.nan]
        self._span = H * s.rate_limit  # the most any joint moves over the horizon
        self._no_grip = [-INF] * H
        self._relax = (s.relax_rate, s.relax_margin, s.force_margin, s.grip_margin, s.min_grip_soft)
        # work buffers: clipped q_prev, proposal target, step; joint limits - q_prev; reachable box
        self._qc, self._pc, self._dx = np.empty(NJ), np.empty(NJ), np.empty(NJ)
        self._lo, self._hi = np.empty(NJ), np.empty(NJ)
        if H == 1:  # the reachable box is the box rows themselves
            self._down, self._up = self._box_l0, self._box_u0
        else:
            self._down, self._up = np.empty((H, NJ)), np.empty((H, NJ))
        entries = (rows.size,) if H == 1 else (H, rows.size)  # per step, one per finger entry
        self._ab = np.empty((2,) + entries)  # g * down, g * up
        self._mm = np.empty((2,) + entries)  # their min, max
        self._work = (self._ab[0], self._ab[1], self._mm[0], self._mm[1])
        self._shift = np.minimum(np.arange(1, H + 1), H - 1)  # warm start shifted a step (H > 1)
        self.set_joint_rates(None)

    # ------------------------------------------------------------------ one tick
    def set_joint_rates(self, rate: Optional[np.ndarray]) -> None:
        r"""Per-joint rate limits (16, rad per step, each in (0, ``rate_limit``]) for the next
        solves; None: ``rate_limit`` for every joint. They bound the first step's box (the
        applied command) and the reachable box of every step, :math:`|x_h - q_{prev}| \le
        (h+1) r_j`; the step-to-step rate rows of H > 1 keep ``rate_limit``."""
        r = np.full(NJ, self.settings.rate_limit) if rate is None else np.asarray(rate, float)
        if r.shape != (NJ,) or not (np.all(r > 0) and np.all(r <= self.settings.rate_limit)):
            raise ValueError(f"joint rates: expected 16 values in (0, {self.settings.rate_limit}], got {r}")
        self._reach = (np.arange(1, self.H + 1)[:, None] * r).reshape(self._step_shape)
        self._neg_reach = -self._reach

    def solve(self, proposal: np.ndarray, q_prev: np.ndarray, force: ForceBounds) -> QpResult:
        """Project ``proposal`` (16) given the last command ``q_prev`` (16, within limits).

        One tick: the inputs and the joint rows (:meth:`_load`), the force rows
        (:meth:`_step_bounds`), the gains, OSQP, then the post-check: the command (x_0 clipped
        to the joint and rate box) is held back where a predicted force is over its
        unmargined bound. ``clamped``: an upper finger bound or the total/grip row active
        (its dual above ``clamp_tolerance``)."""
        tick = self._load(proposal, q_prev, force)
        if tick is None:
            return self.hold(q_prev, STATUS_NONFINITE, force)
        q, down, up, g, hold, c, finger_max, palm, total_max, min_grip, contact = tick
        s, H = self.settings, self.H
        lows, highs = self._rows.ranges(g, down, up, self._work, min_grip > 0 and s.min_grip_soft)
        bounds = self._step_bounds(lows, highs, c, finger_max, palm, total_max, min_grip, contact, True)
        if bounds is None:
            self._restart()  # a hard minimum grip above the total: no command meets both
            return self.hold(q, STATUS_PRIMAL_INFEASIBLE, force)
        U, T, _, relaxed = bounds
        gl = g.tolist()  # the gain entries of A's data, where they changed (else the factorisation is kept)
        new_gain = gl != self._last_gain
        if new_gain:
            if self._fast1:
                for where in self._gain_slices:
                    self._Ax[where] = g
            else:
                self._Ax[self._gain_pos] = self._rows.values(g)[self._gain_src]
            self._last_gain = gl
        status, x, y, iterations, solve_time = self._solve_staged(
            new_gain, self._rho_dirty and s.reset_rho, self._warm_start() if H > 1 else None)
        if status not in ACCEPTED or x is None or not (math.isfinite(x.dot(x)) or np.isfinite(x).all()):
            self._restart()
            return self.hold(q, status if status not in ACCEPTED else STATUS_REJECTED, force)
        dx = np.maximum(x[:NJ], self._box_l0, out=self._dx)
        np.minimum(dx, self._box_u0, out=dx)
        cmd = np.add(q, dx)
        np.maximum(cmd, self.lower, out=cmd)
        np.minimum(cmd, self.upper, out=cmd)
        d0, d1, d2, d3 = self._rows.change(g, np.subtract(cmd, q, out=dx))
        c0, c1, c2, c3 = c
        l0, l1, l2, l3 = c0 + d0, c1 + d1, c2 + d2, c3 + d3
        u0, u1, u2, u3 = U[0]
        if l0 > u0 or l1 > u1 or l2 > u2 or l3 > u3 or l0 + l1 + l2 + l3 + palm > T[0]:
            self._restart()
            return self.hold(q, STATUS_REJECTED, force)
        self._last_x = x
        h0, h1, h2, h3 = hold
        finger = [h0 + d0 if h0 + d0 > 0.0 else 0.0, h1 + d1 if h1 + d1 > 0.0 else 0.0,
                  h2 + d2 if h2 + d2 > 0.0 else 0.0, h3 + d3 if h3 + d3 > 0.0 else 0.0]
        duals = y[self._force_rows].tolist()
        fingers, tol = NF * H, s.clamp_tolerance
        slack = x.item(NJ) * s.slack_scale
        result = _new_result(_SolvedResult)
        result.__dict__ = {"command": cmd, "status": status, "ok": True, "total_force": float(sum(finger) + force.palm),
                           "relaxed": relaxed, "slack": slack if slack > 0.0 else 0.0, "iterations": iterations,
                           "clamped": max(duals[:fingers]) > tol or max(map(abs, duals[fingers:])) > tol,
                           "solve_time": solve_time, "_parts": (finger, U, T, cmd, x, None if H == 1 else q.copy())}
        return result

    def _load(self, proposal, q_prev, force: ForceBounds):
        """Read the tick's inputs and write the rows and cost that depend on the joints alone.

        Returns None when an input is not finite, else ``(q_prev clipped to the joint limits,
        the reachable box down, up (H, 16; (16,) at H = 1), the gains (the finger entries, flat), hold
        (4, >= 0), c (4, capped), finger_max (4, capped), palm, total_max, min_grip (capped),
        contact (4 bools))``, per finger as lists. One finite number says every input is finite
        (a NaN or inf anywhere makes the dot product or a sum NaN or inf); where it is not, the
        inputs are checked element-wise. The box rows: the joint limits and what the per-joint
        rates allow after h+1 steps (those of steps 1.. the joint limits alone: the rate rows
        bound their change). The cost over dx_h: W ||dx_h - (p_h - q_prev)||^2 (the smoothing
        is in P)."""
        proposal = np.asarray(proposal, dtype=float)
        q_prev = np.asarray(q_prev, dtype=float)
        gain = np.asarray(force.gain, dtype=float)
        hold, finger_max = _floats(force.hold), _floats(force.finger_max)
        palm, min_grip, total_max = float(force.palm), float(force.min_grip), float(force.total_max)
        a0, a1, a2, a3 = [sum(row) for row in np.abs(gain).tolist()]  # per finger |g_i|_1; 0: no contact
        check = float(proposal.dot(q_prev)) + sum(hold) + (a0 + a1 + a2 + a3) + palm + min_grip
        limit = sum(finger_max) + total_max
        if (not math.isfinite(check) or limit != limit) and not _finite(proposal, q_prev, gain, force):
            return None
        lower, upper = self.lower, self.upper
        q = np.maximum(q_prev, lower, out=self._qc)
        np.minimum(q, upper, out=q)
        lo = np.subtract(lower, q, out=self._lo)
        hi = np.subtract(upper, q, out=self._hi)
        down = np.maximum(lo, self._neg_reach, out=self._down)
        up = np.minimum(hi, self._reach, out=self._up)
        if self.H > 1:
            self._box_l0[:], self._box_u0[:] = down[0], up[0]
            self._box_l[1:], self._box_u[1:] = lo, hi
        pc = np.maximum(proposal, lower, out=self._pc)
        np.minimum(pc, upper, out=pc)
        np.subtract(pc, q, out=pc)
        np.multiply(self._track, pc, out=self._q_x)
        total_max = total_max if total_max < _BIG else _BIG
        h0, h1, h2, h3 = hold = [h if h > 0.0 else 0.0 for h in hold]
        f0, f1, f2, f3 = finger_max = [f if f < _BIG else _BIG for f in finger_max]
        span = self._span
        c = [min(h0, (f0 if f0 > total_max else total_max) + a0 * span + 1.0),
             min(h1, (f1 if f1 > total_max else total_max) + a1 * span + 1.0),
             min(h2, (f2 if f2 > total_max else total_max) + a2 * span + 1.0),
             min(h3, (f3 if f3 > total_max else total_max) + a3 * span + 1.0)]
        return (q, down, up, gain.reshape(self._rows.size), hold, c, finger_max, palm if palm < _BIG else _BIG,
                total_max, min_grip if min_grip < _BIG else _BIG, (a0 > 0.0, a1 > 0.0, a2 > 0.0, a3 > 0.0))

    def _step_bounds(self, lows, highs, c, finger_max, palm, total_max, min_grip, contact, write: bool):
        """Every step's relaxed bounds (module docstring) from each finger's least (``lows``) and
        most (``highs``; None: no soft grip) force change per step: ``(U (per step, 4 floats), T
        (per step), the grip need (per step, a bound on sum_i g_i^T dx_h + s_h; None where no
        reachable command falls short of the grip at any step), relaxed (a bound raised over its
        limit))``. With ``write``, the finger and total rows' bounds of every step go into
        ``l``/``u`` (the margin, the lifted total, the shared grip row), or None is returned
        where a hard minimum grip lies above the total. The 4 fingers unrolled, scalar Python."""
        alpha, delta, margin, grip_margin, soft = self._relax
        c0, c1, c2, c3 = c
        f0, f1, f2, f3 = finger_max
        k0, k1, k2, k3 = contact
        n_contact = k0 + k1 + k2 + k3
        held, held_row = palm + c0 + c1 + c2 + c3, margin + palm + (c0 + c1 + c2 + c3)
        U, T, need, rows_u, total_u = [], [], [], [], []
        short = relaxed = False
        for (m0, m1, m2, m3), (x0, x1, x2, x3) in zip(lows, highs or lows):
            t0 = c0 - alpha * (c0 - (c0 + m0 if c0 + m0 > 0.0 else 0.0))  # the target c - alpha (c - m+)
            t1 = c1 - alpha * (c1 - (c1 + m1 if c1 + m1 > 0.0 else 0.0))
            t2 = c2 - alpha * (c2 - (c2 + m2 if c2 + m2 > 0.0 else 0.0))
            t3 = c3 - alpha * (c3 - (c3 + m3 if c3 + m3 > 0.0 else 0.0))
            u0 = t0 + delta if t0 + delta > f0 else f0
            u1 = t1 + delta if t1 + delta > f1 else f1
            u2 = t2 + delta if t2 + delta > f2 else f2
            u3 = t3 + delta if t3 + delta > f3 else f3
            Th = t0 + t1 + t2 + t3 + (palm + delta)
            relaxed = relaxed or Th > total_max or u0 > f0 or u1 > f1 or u2 > f2 or u3 > f3
            Th = Th if Th > total_max else total_max
            U.append((u0, u1, u2, u3))
            T.append(Th)
            fin = [u0 - margin - c0, u1 - margin - c1, u2 - margin - c2, u3 - margin - c3]
            t_u = Th - held_row
            # The finger rows imply the total's upper bound where the contact fingers' bounds
            # sum to at most it: then it is lifted (the solution is the same).
            if n_contact <= 1:
                if n_contact:
                    first = contact.index(True)
                    fin[first] = min(fin[first], t_u)
                t_u = INF
            elif (fin[0] if k0 else 0.0) + (fin[1] if k1 else 0.0) + (fin[2] if k2 else 0.0) \
                    + (fin[3] if k3 else 0.0) <= t_u:
                t_u = INF
            rows_u += fin
            total_u.append(t_u)
            if min_grip > 0:
                if soft:  # the most the finger, total and joint limits allow, less a margin
                    most = palm + min(u0 - margin, c0 + x0) + min(u1 - margin, c1 + x1) \
                        + min(u2 - margin, c2 + x2) + min(u3 - margin, c3 + x3)
                    grip = min(min(most, Th - margin) - grip_margin, min_grip)
                else:  # hard: exactly F_min, whether the limits allow it or not
                    grip = min_grip
                need.append(grip - held)
                short = short or grip - held > m0 + m1 + m2 + m3
        if write:
            total_l = self._no_grip
            if short:
                total_l = [v + margin for v in need]
                for h, t_u in enumerate(total_u):
                    if total_l[h] > t_u:
                        if not soft:
                            return None
                        total_l[h] = t_u  # soft: G_h <= T_h - margin - grip_margin, so only rounding gets here
            rows_u += total_u
            self._force_u[:] = rows_u
            self._force_l[:] = [-c0 if k0 else -INF, -c1 if k1 else -INF, -c2 if k2 else -INF,
                                -c3 if k3 else -INF] * self.H + total_l
        return U, T, (need if short else None), relaxed

    def _warm_start(self) -> Optional[np.ndarray]:
        """H > 1: the last solution shifted a step, relative to the new q_prev (None: OSQP's
        last iterate)."""
        if not self.settings.shift_warm_start or self._last_x is None:
            return None
        last = self._last_x.reshape(self.H, NV)
        shifted = last[self._shift]  # steps 1..H-1, H-1
        shifted[:, :NJ] -= last[0, :NJ]  # relative to the new q_prev (the last command)
        return shifted.ravel()

    # ------------------------------------------------------------------ outside the tick
    def hold(self, q_prev: np.ndarray, status: int, force: Optional[ForceBounds] = None) -> QpResult:
        """The fallback result: hold ``q_prev`` (clipped to the joint limits)."""
        cmd = np.clip(np.nan_to_num(np.asarray(q_prev, float), nan=0.0, posinf=0.0, neginf=0.0),
                      self.lower, self.upper)
        finger = np.full(NF, np.nan)
        total = np.nan
        if force is not None:
            with np.errstate(invalid="ignore"):
                finger = np.maximum(0.0, np.asarray(force.hold, float))
                total = float(finger.sum() + force.palm)
        return QpResult(cmd, np.tile(cmd, (self.H, 1)), int(status), False, finger, total,
                        np.full((self.H, NF), np.nan), np.full(self.H, np.nan), False, False, 0.0, 0, 0.0)

    def bounds(self, q_prev: np.ndarray, force: ForceBounds):
        """Relaxed bounds ``(U (H, 4), T (H,), grip need (H,) or None)`` for ``force`` (not capped).

        ``U``/``T`` are the limits, raised where they cannot be met (module docstring);
        ``need`` is the minimum grip as a bound on ``sum_i g_i^T (x_h - q_prev) + s_h``, None
        where no reachable command falls short of it.
        """
        q_prev = np.asarray(q_prev, float)
        g = np.asarray(force.gain, float).reshape(self._rows.size)
        down = np.maximum(self.lower - q_prev, self._neg_reach)
        up = np.minimum(self.upper - q_prev, self._reach)
        lows, highs = self._rows.ranges(g, down, up, np.empty((4,) + down.shape[:-1] + (self._rows.size,)), True)
        c = np.maximum(np.asarray(force.hold, float), 0.0).tolist()
        contact = [bool(np.any(row)) for row in np.asarray(force.gain, float)]
        U, T, need, _ = self._step_bounds(lows, highs, c, np.asarray(force.finger_max, float).tolist(),
                                          float(force.palm), float(force.total_max), float(force.min_grip), contact,
                                          False)
        return np.array(U), np.array(T), (None if need is None else np.array(need))


def _check_settings(s: QpSettings) -> None:
    if s.horizon < 1:
        raise ValueError(f"horizon: expected at least 1, got {s.horizon}")
    if not s.rate_limit > 0:
        raise ValueError(f"rate_limit: expected a positive number, got {s.rate_limit}")
    if not s.relax_margin > s.force_margin >= 0:
        raise ValueError("expected relax_margin > force_margin >= 0")
    if not s.slack_scale > 0:
        raise ValueError("expected slack_scale > 0")
    if s.min_grip_soft and not s.grip_margin >= s.force_margin:
        raise ValueError("expected grip_margin >= force_margin (the grip row shares the total's row)")


def _floats(values) -> list:
    """``values`` (4) as a list of numbers: a list as it is (the filter passes Python floats), an
    array as its ``tolist``."""
    return values if type(values) is list else np.asarray(values, dtype=float).tolist()


def _finite(proposal, q_prev, gain, force) -> bool:
    """All inputs finite (limits: not NaN), checked element by element."""
    hold = np.asarray(force.hold, float)
    return bool(np.isfinite(np.concatenate((proposal, q_prev, hold, gain.ravel(), (force.palm, force.min_grip)))).all()
                and not np.isnan(np.asarray(force.finger_max, float)).any()
                and not np.isnan(force.total_max))
