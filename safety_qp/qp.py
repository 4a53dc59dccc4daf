r"""The model-predictive safety QP, solved by one persistent OSQP object.

Decision variables over a horizon of H control steps, per step h = 0..H-1: :math:`x_h` (16
joint targets) and :math:`s_h` (slack of the minimum grip, N). With :math:`x_{-1} = q_{prev}`
(the last command), :math:`\bar p` the proposal clipped to the joint limits and
:math:`p_h = q_{prev} + \frac{h+1}{H}(\bar p - q_{prev})` (``interpolate``; else :math:`p_h = \bar p`):

.. math::

    \min \sum_h \|x_h - p_h\|^2_{W} + w_d \|x_h - x_{h-1}\|^2 + \rho_2 s_h^2 + \rho_1 s_h

The force model (:mod:`safety_qp.force_model`) predicts finger i's normal force
:math:`\hat F_{i,h} = c_i + g_i^T (x_h - q_{prev})`, with :math:`c_i \ge 0` the force if the last
command is held and :math:`g_i` its gain over finger i's joints. Constraints, every step h:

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
the bound is lifted. Both leave the solution as it is and remove rows parallel to others:
ADMM's iterations on the benchmark's realistic ticks at H = 1 went from p50 30 / p99 245 to
p50 20 / p99 175.

Bounds that cannot be met. With :math:`m^+_{i,h} = \max(0, m_{i,h})`, :math:`m_{i,h}` the
smallest :math:`\hat F_{i,h}` the joint and rate limits allow after h+1 steps (separable per
joint, so every finger reaches its own at once) and :math:`\alpha` = ``relax_rate``:
:math:`U_{i,h} = \max(U^{lim}_i,\ c_i - \alpha (c_i - m^+_{i,h}) + \delta)` and
:math:`T_h = \max(T^{lim},\ F_{palm} + \sum_i [c_i - \alpha (c_i - m^+_{i,h})] + \delta)`: a force
already over its limit must fall at least at the fraction :math:`\alpha` of the fastest rate the
joints allow until it meets the limit (never increase), and the QP (with a soft grip) is always
feasible, with room to spare (a feasible set squeezed to one point makes ADMM crawl). Inside
the QP the bounds are tightened by ``force_margin``, so OSQP's tolerance cannot push a force
over them.

The variables are the changes :math:`\delta x_h = x_h - q_{prev}`, so every row is O(limits)
and OSQP's relative tolerance stays small in absolute terms.

Sparsity is fixed: the gains enter ``A`` at precomputed positions of its CSC data array, and
each tick is one ``update(q, l, u, Ax)`` (``Ax`` only when the gains changed) and a
warm-started ``solve``, made on OSQP's compiled solver object directly where the installed
``osqp`` exposes it (its Python wrapper's per-call checks and result namespace cost ~30 us a
tick; the public methods are the fallback). At H = 1 the per-finger arithmetic is scalar
Python (a numpy call on a 4-vector costs more than its arithmetic); at H > 1 it is numpy over
the (H, 4) steps and fingers (the Python loop over the steps cost ~60 us at H = 10).

Solving, in stages (``_run``): ADMM to ``polish_eps = (1e-3, 1e-4)`` in turn, each time
followed by polishing (the equality QP of the active set the iterate points to); the first
polished solution whose residuals are below ``polish_accept = 1e-7`` is the exact optimum
(OSQP projects the polished duals onto the normal cone, so a wrong active set shows in the
residuals) and is kept. Otherwise ADMM goes on from where it stopped, finally to
``eps_abs = eps_rel = 1e-6`` (after a failed stage from a cold start with rho reset: a warm
start whose adapted rho collapsed otherwise stalled to ``max_iter``). With ``force_margin``
(1 mN) and the post-check below the limits hold exactly either way. ``rho`` starts at 0.1
(the fewest iterations at p99 with the stages; 0.02 before them) and is reset to it before a
tick whenever the last solve adapted it (a rho adapted to one tick's problem slowed the next
one; a reset refactors the KKT matrix, so it is skipped when rho is unchanged). Termination
is checked every 5 iterations.

OSQP's slack variable is :math:`s_h /` ``slack_scale`` (0.1 N per unit): OSQP's relative
tolerances scale with :math:`\|q\|_\infty`, and a slack cost of :math:`\rho_1 = 10` per N
made that 10 where the tracking terms are O(0.1), so a stage "at 1e-3" stopped with dual
residuals near 1e-2 and its polishing guessed the wrong active set. In 0.1 N units (the same
QP) the polished solution is kept far more often: ticks needing more than the first stage,
realistic H = 1 3.7 % -> 2.1 %, H = 10 8.4 % -> 3.4 %, and the result is the exact optimum on
every realistic tick (largest difference to a 1e-9 solve 5e-5 -> 1e-15). ``adaptive_rho_interval``
25 (OSQP's 50 before): the slow ticks are the ones whose rho should be 10-100 times the
initial one (a force row clamped, usually with rate limits active), and they get there sooner.
OSQP redoes its Ruiz scaling at every ``Ax`` update (gains change almost every tick in
contact): 3 iterations instead of 6 make that update cheaper (H = 10 52 -> 35 us, H = 1 4.5 ->
3.2 us, same quiet machine; 10 iterations cost 74 us) for ADMM iterations at p99 of 110 -> 105
at H = 1 and 135 -> 150 at H = 10 (both with the slack in 0.1 N). The final tolerance went from
1e-5 to 1e-6 with the slack in 0.1 N (one H = 10 instance of the reference test otherwise
ended 1.4e-4 from Clarabel); it is reached by ~1 % of the ticks. ADMM iterations per tick
(all stages, p50 / p99) on the benchmark's realistic ticks (replayed, the same inputs): H = 1
10 / 130 -> 10 / 105, H = 10 15 / 170 -> 10 / 150 (before the shared row and the stages:
H = 1 30 / 245, H = 10 45 / 365).

Tried and not kept (same replayed ticks): own row scaling of the force rows to a fixed norm
with OSQP's scaling off (``force_row_norm``; saves the ~40-60 us Ruiz pass of an ``Ax``
update at H = 10 but p99 iterations 150 -> 175-190 at H = 10, 105 -> 130 at H = 1; left as an
option); moving rho to OSQP's estimate between stages (``stage_rho``; H = 1 p99 105 -> 85 but
H = 10 150 -> 165, off); ``alpha`` 1.4 / 1.8, ``sigma`` 1e-4, ``check_dualgap`` off, rho 0.03
or 0.3, adaptive rho every 10 or 15 iterations, stage tolerances with a smaller relative part
or more stages (1e-3, 3e-4, 1e-4, 3e-5), shifting the duals with the warm start at H > 1, no
shift: none cut the p99 iterations further. Where the time goes (replayed ticks, H = 10, p50):
OSQP's ADMM is ~4-7 us per iteration at H = 10 (0.2-0.4 us at H = 1; the range is the
machine's load) whatever the rows (a diagonal-only problem of the same size costs 3.5 of 5.8
us: vector passes, not the factorisation), a polish ~45-70 us, a KKT refactorisation (rho
change) ~15 us; the Python around it ~100 us at
H = 10 and ~45-60 us at H = 1 (the per-step bounds are numpy over the horizon at H > 1, scalar
Python at H = 1). (Before the H = 1 fast path below.)

The H = 1 fast path (``_solve1``; taken at H = 1 on the compiled solver without
``force_row_norm``, else the general path). Of ``qp_us - osqp_solve_us`` only part is Python:
``solve_time`` is OSQP's ADMM alone, while its polish (~4-6 us) and the ``update_data_vec`` /
``update_data_mat`` (Ruiz scaling and KKT update, ~3-5 us, on ~90 % of the ticks) are compiled
time outside it; OSQP's whole time per tick is ``info.run_time`` (~11 us at p50). The fast path
does the general path's arithmetic in the same order, so the QP's data, solution, iterations and
every result field are the same bit for bit (``tests/safety_qp/test_sqp_qp_fast_path.py``;
``test_sqp_hot_path`` against the public-interface path): numpy only over the 16 joints, each
ufunc into preallocated buffers or straight into the box rows of ``l``/``u``; ufunc operands
that are arrays, not Python floats (a scalar operand costs ~0.25 us more per call);
``np.dot`` / ``ndarray.dot`` for the small products (``@`` ~0.2 us more), and the per-finger
sums of a 16-vector as Python additions over its list (``_finger_sums``; a ``(16,) @ (16, 4)``
product cost 3.5-4 us a call on a slow day: H = 1 replayed p50 -5 %, same results bit for bit); the 4 fingers
unrolled in scalar Python (no per-finger list building); the force rows of ``l``/``u`` written
as one 5-slice each; the 32 gain entries of ``A`` as two strided slices (not fancy indexing);
the first stage's acceptance of ``_run`` inline; the result's ``finger_force``,
``finger_bound`` and ``total_bound`` made on first read (``_Result1``; the filter never reads
them). Replayed benchmark ticks (3000, H = 1, the same inputs, 4 runs each, same quiet
machine), p50 / p99 in us: ``qp_us`` 50.4 / 122 -> 37.7 / 101; ``qp_us - osqp_solve_us`` 45.2
/ 92 -> 32.8 / 70; Python alone (``qp_us - info.run_time``) 38.4 / 82 -> 26.0 / 63; Python with
OSQP stubbed out on a hot cache (timeit) 31.6 -> 21.2. What is left is ~35 numpy and pybind
calls at 0.3-1 us each (a 16-vector ufunc ~0.3 us hot, 0.6-1 us in the tick loop) and the
scalar finger arithmetic; fusing ufuncs over stacked (2, 16) arrays did not pay (a broadcast
(2, 16) ufunc costs as much as two 16-vector ones). At H > 1 only small changes
(``ndarray.max`` for ``np.max``, no list-to-array conversions, the warm-start shift as one
index, no copies of the fresh ``U``/``T``): Python p50 94.6 -> 86 us, ``qp_us`` p50 260 -> 252
us (same replay); the rest is ~30 numpy calls on (H, 16) arrays in ``_limits`` (~20 us) and
the bounds around it. Tried: ``polish_refine_iter`` 1 or 0 (OSQP's 3) for a cheaper polish:
H = 1 replayed ``qp_us`` p50 46.6 -> 55.9 / 85.9 (0: fewer polished solutions kept, ADMM
iterations p50 10 -> 20), not kept.

A result is accepted only if OSQP reports it solved, it is finite and, after clipping to the
joint and rate box, its predicted forces are within the (unmargined) bounds; otherwise the
last command is held (``ok`` False) and OSQP restarts from that hold.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import osqp
import scipy.sparse as sp

NJ, NF = 16, 4  # joints, fingers
NV = NJ + 1  # variables per step: x (16), s (1)

STATUS_NONFINITE = -1  # an input was NaN or inf: QP not run
STATUS_REJECTED = -2  # OSQP's answer failed the post-check
STATUS_NOT_RUN = 0
STATUS_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
STATUS_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
STATUS_PRIMAL_INFEASIBLE = int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE)
_ACCEPTED = (STATUS_SOLVED, STATUS_SOLVED_INACCURATE)
_BIG = 1e6  # N; limits above this count as none
_new_result1 = object.__new__
_INF = 1e30  # OSQP_INFTY: "no bound" in l and u (what osqp.OSQP.update clips +-inf to)


def _finger_sums(v: np.ndarray) -> list:
    """The 4 per-finger sums of a 16-vector over joints 4i..4i+3, in joint order, as floats
    (Python additions: a ``(16,) @ (16, 4)`` product cost 3.5-4 us a call)."""
    a = v.tolist()
    return [a[0] + a[1] + a[2] + a[3], a[4] + a[5] + a[6] + a[7], a[8] + a[9] + a[10] + a[11],
            a[12] + a[13] + a[14] + a[15]]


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
    force_row_norm: float = 0.0  # > 0: the QP's own row scaling of the force rows (module docstring)
    slack_scale: float = 0.1  # N per unit of OSQP's slack variable (module docstring)
    rho: float = 0.1  # initial ADMM step (module docstring)
    adaptive_rho_interval: int = 25  # iterations between OSQP's rho adaptations
    stage_rho: float = 0.0  # > 1: between stages, rho to OSQP's estimate when off by this factor
    check_termination: int = 5  # iterations between convergence checks
    shift_warm_start: bool = True  # H > 1: warm start from the last solution shifted a step
    clamp_tolerance: float = 1e-6  # dual above this on an upper force bound: "clamped"
    reset_rho: bool = True  # start every tick from the initial rho (see SafetyQp.solve)
    osqp_options: dict = field(default_factory=dict)  # more OSQP settings (rho, sigma, ...)


@dataclass
class ForceBounds:
    """What one tick needs from the force model and the limits table (finger order)."""

    gain: np.ndarray  # (4, 4) N/rad, dF_i/dq over finger i's joints 4i..4i+3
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
    """A ``QpResult`` field made by ``make(floats)`` on first read (``_Result1``)."""

    def get(self):
        d = self.__dict__
        value = d.get(name)
        if value is None:
            value = d[name] = make(d["_floats"])
        return value

    def put(self, value):
        self.__dict__[name] = value

    return property(get, put)


class _Result1(QpResult):
    """The ``QpResult`` of the H = 1 fast path: ``finger_force`` (4,), ``finger_bound`` (1, 4)
    and ``total_bound`` (1,) are made from this tick's floats when first read (the filter never
    reads them; three small arrays cost ~2 us a tick). Fresh arrays, as ``QpResult``'s; the
    constructor is ``QpResult``'s (``dataclasses.replace``, copies)."""

    finger_force = _lazy_array("finger_force", lambda f: np.array(f[0:4]))
    finger_bound = _lazy_array("finger_bound", lambda f: np.array([f[4:8]]))
    total_bound = _lazy_array("total_bound", lambda f: np.array(f[8:9]))


class SafetyQp:
    """One persistent OSQP problem for joint limits ``lower``/``upper`` (16) and ``settings``."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, settings: Optional[QpSettings] = None):
        self.settings = s = settings or QpSettings()
        if s.horizon < 1:
            raise ValueError(f"horizon: expected at least 1, got {s.horizon}")
        if not s.rate_limit > 0:
            raise ValueError(f"rate_limit: expected a positive number, got {s.rate_limit}")
        if not s.relax_margin > s.force_margin >= 0:
            raise ValueError("expected relax_margin > force_margin >= 0")
        if not s.slack_scale > 0 or not s.force_row_norm >= 0:
            raise ValueError("expected slack_scale > 0 and force_row_norm >= 0")
        if s.min_grip_soft and not s.grip_margin >= s.force_margin:
            raise ValueError("expected grip_margin >= force_margin (the grip row shares the total's row)")
        self.lower = np.asarray(lower, dtype=float).copy()
        self.upper = np.asarray(upper, dtype=float).copy()
        if self.lower.shape != (NJ,) or self.upper.shape != (NJ,) or np.any(self.lower > self.upper):
            raise ValueError("lower/upper: expected 16 joint limits with lower <= upper")
        self.H = s.horizon
        self.n = NV * self.H
        self.W = np.broadcast_to(np.asarray(s.track_weight, float), (NJ,)).copy()
        self._build()
        self._solver = osqp.OSQP()
        options = dict(verbose=False, eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                       polishing=s.polish, warm_starting=True, rho=s.rho, scaling=s.scaling,
                       check_termination=s.check_termination, adaptive_rho_interval=s.adaptive_rho_interval)
        options.update(s.osqp_options)
        self._solver.setup(self._P, self._q, self._A, self._l, self._u, **options)
        self._rho0 = float(options["rho"])
        # ADMM tolerances in turn, each followed by polishing, the last eps_abs/eps_rel (_run)
        self._final = (options["eps_abs"], options["eps_rel"], options["max_iter"])
        final = min(options["eps_abs"], options["eps_rel"])
        self._stages = ([e for e in (s.polish_eps or ()) if e > final] if options["polishing"] else []) + [None]
        self._rho_dirty = False  # the last solve adapted rho away from rho0
        ext = getattr(self._solver, "_solver", None)  # the compiled solver behind osqp.OSQP
        needed = ("update_data_vec", "update_data_mat", "update_rho", "solve", "warm_start",
                  "get_settings", "update_settings")
        self._ext = ext if ext is not None and all(hasattr(ext, a) for a in needed) else None
        self._osqp_settings = self._ext.get_settings() if self._ext is not None else None
        if len(self._stages) > 1:
            self._set_stage(0)
        self._last_x: Optional[np.ndarray] = None

    # ------------------------------------------------------------------ structure
    def _build(self) -> None:
        """P, A (fixed sparsity) and the constant parts of q, l, u.

        Variables z = [dx_0, s_0, dx_1, s_1, ...] (17 per step). Rows are grouped by kind, each
        group contiguous so that a tick writes slices: box (16 H), rate (16 (H-1)), finger
        (4 H), total (H: total and minimum grip, ``sum_i g_i^T dx_h + s_h``), slack (H).
        """
        s, H, n = self.settings, self.H, self.n
        x_of = lambda h: np.arange(NV * h, NV * h + NJ)  # noqa: E731
        s_of = lambda h: NV * h + NJ  # noqa: E731
        # P, upper triangle: 2 (W + w_d (1 + [h < H-1])) on dx_h, -2 w_d between dx_h and dx_{h+1}
        rows, cols, vals = [], [], []
        for h in range(H):
            x = x_of(h)
            rows += list(x); cols += list(x)
            vals += list(2.0 * (self.W + s.smooth_weight * (2.0 if h < H - 1 else 1.0)))
            if h + 1 < H:
                rows += list(x); cols += list(x_of(h + 1)); vals += [-2.0 * s.smooth_weight] * NJ
            rows.append(s_of(h)); cols.append(s_of(h)); vals.append(2.0 * s.slack_weight * s.slack_scale ** 2)
        self._P = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))

        entries = []  # (row, col, value, gain joint or -1)
        count = {"box": NJ * H, "rate": NJ * (H - 1), "finger": NF * H, "total": H, "slack": H}
        start, offset = {}, 0
        for kind, size in count.items():
            start[kind] = offset
            offset += size
        self.m = m = offset
        self._slices = sl = {k: slice(start[k], start[k] + count[k]) for k in count}
        for h in range(H):
            x = x_of(h)
            for j in range(NJ):
                entries.append((start["box"] + NJ * h + j, x[j], 1.0, -1))
                if h > 0:
                    row = start["rate"] + NJ * (h - 1) + j
                    entries += [(row, x[j], 1.0, -1), (row, x_of(h - 1)[j], -1.0, -1)]
                entries.append((start["finger"] + NF * h + j // 4, x[j], 1.0, j))
                entries.append((start["total"] + h, x[j], 1.0, j))
            entries.append((start["total"] + h, s_of(h), s.slack_scale, -1))
            entries.append((start["slack"] + h, s_of(h), 1.0, -1))
        r, c, v, g = (np.array(t) for t in zip(*entries))
        A = sp.csc_matrix((v.astype(float), (r, c)), shape=(m, n))
        A.sort_indices()
        if A.nnz != len(v):
            raise AssertionError("duplicate entries in the constraint matrix")
        self._A = A
        self._Ax = A.data.copy()
        # where each gain entry sits in A.data, and which joint's gain goes there
        col_of = np.repeat(np.arange(n), np.diff(A.indptr))
        position = {(int(A.indices[k]), int(col_of[k])): k for k in range(A.nnz)}
        gained = g >= 0
        self._gain_pos = np.array([position[(int(rr), int(cc))] for rr, cc in zip(r[gained], c[gained])])
        self._gain_joint = g[gained]
        # own row scaling: the scale of each gain entry (finger 0..3, total 4), the slack's entries
        self._gain_kind = np.where(r[gained] >= start["total"], NF, self._gain_joint // 4)
        self._s_tot_pos = np.array([position[(start["total"] + h, s_of(h))] for h in range(H)])
        self._row_scale = np.ones(NF + 1)  # finger rows, total row (1: none)
        self._dual_kind = [i for h in range(H) for i in range(NF)] + [NF] * H  # force rows' scale
        self._last_gain: list = [math.nan] * NJ
        # constant parts
        self._l = l = np.full(m, -_INF)
        self._u = u = np.full(m, _INF)
        l[sl["rate"]] = -s.rate_limit
        u[sl["rate"]] = s.rate_limit
        l[sl["slack"]] = 0.0
        u[sl["slack"]] = _INF if s.min_grip_soft else 0.0
        self._q = np.zeros(n)
        self._q.reshape(H, NV)[:, NJ] = s.slack_linear_weight * s.slack_scale
        # views of q, l, u written every tick
        self._q_x = self._q.reshape(H, NV)[:, :NJ]
        self._box_l, self._box_u = l[sl["box"]].reshape(H, NJ), u[sl["box"]].reshape(H, NJ)
        self._force_rows = slice(sl["finger"].start, sl["total"].stop)  # finger rows, then total rows
        self._fin_l, self._fin_u = l[sl["finger"]].reshape(H, NF), u[sl["finger"]].reshape(H, NF)
        self._tot_l, self._tot_u = l[sl["total"]], u[sl["total"]]
        frac = (np.arange(1, H + 1) / H)[:, None] if s.interpolate else np.ones((H, 1))
        self._track = (-2.0 * self.W) * frac  # (H, 16): q_h = track_h * (target - q_prev)
        self._track0, self._q_x0 = self._track[0], self._q_x[0]  # H = 1: the same, 1-D
        self._box_l0, self._box_u0 = self._box_l[0], self._box_u[0]
        self._reach = np.arange(1, H + 1)[:, None] * s.rate_limit  # (H, 1)
        self._neg_reach = -self._reach
        self._sum4 = np.kron(np.eye(NF), np.ones((4, 1)))  # (16, 4): joint -> its finger, summed
        self._ones4 = np.ones(NF)
        # H = 1 fast path (_solve1): work buffers and views of l, u (finger rows, then the total row)
        self._qc, self._pc, self._dx = np.empty(NJ), np.empty(NJ), np.empty(NJ)
        self._ab, self._mm = np.empty((2, NJ)), np.empty((2, NJ))
        self._ab0, self._ab1 = self._ab
        self._mm0, self._mm1 = self._mm
        self._lf, self._uf = l[self._force_rows], u[self._force_rows]
        self._fast1 = H == 1 and not s.force_row_norm > 0.0
        self._contact_mask = {k: np.array(k, dtype=float) for k in itertools.product((False, True), repeat=NF)}
        self._shift = np.minimum(np.arange(1, H + 1), H - 1)  # warm start shifted a step (H > 1)
        self._r16, self._neg_r16 = np.full(NJ, s.rate_limit), np.full(NJ, -s.rate_limit)  # array: cheaper ufunc
        self._steps = np.arange(1, H + 1)[:, None]
        # H = 1: the gain entries of A as two strided slices of its data (finger rows, total row)
        self._gain_slices = None
        pos, joint = self._gain_pos, self._gain_joint
        if H == 1 and len(pos) == 2 * NJ and np.array_equal(joint, np.repeat(np.arange(NJ), 2)):
            step = int(pos[2] - pos[0])
            slices = tuple(slice(int(pos[k]), int(pos[k]) + step * NJ, step) for k in (0, 1))
            probe = np.zeros(len(self._Ax))
            for where in slices:
                probe[where] = np.arange(1, NJ + 1)
            if step > 0 and np.array_equal(probe[pos], joint + 1.0) and np.count_nonzero(probe) == len(pos):
                self._gain_slices = slices

    # ------------------------------------------------------------------ helpers
    def _restart(self) -> None:
        """Forget a failed solve's iterates: restart from holding the last command, zero duals."""
        self._solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))
        self._last_x = None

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
        """Relaxed bounds ``(U (H, 4), T (H,), grip need (H,) or None)`` for ``force``.

        ``U``/``T`` are the limits, raised where they cannot be met (module docstring);
        ``need`` is the minimum grip as a bound on ``sum_i g_i^T (x_h - q_prev) + s_h``, None
        where no reachable command falls short of it.
        """
        q_prev = np.asarray(q_prev, float)
        gain = np.asarray(force.gain, float)
        down = np.maximum(self.lower - q_prev, self._neg_reach)
        up = np.minimum(self.upper - q_prev, self._reach)
        hold = np.maximum(np.asarray(force.hold, float), 0.0)
        U, T, need, _ = self._limits(down, up, gain.reshape(NJ), hold, float(force.palm),
                                     np.asarray(force.finger_max, float), float(force.total_max),
                                     float(force.min_grip))
        return U, T, need

    def _limits(self, down, up, gj, c, palm, finger_max, total_max, min_grip):
        """``bounds`` for the reachable box ``down..up`` (H, 16) of dx_h, the gains ``gj`` (16) and
        the held forces ``c`` (4, >= 0): ``U`` (H, 4), ``T`` (H,), ``need`` (H,) or None, and the
        lowest reachable change of each finger's force (H, 4), as arrays over the horizon.
        """
        s = self.settings
        alpha, delta, margin = s.relax_rate, s.relax_margin, s.force_margin
        a = gj * down  # (H, 16)
        b = gj * up
        low = np.minimum(a, b) @ self._sum4  # (H, 4) <= 0
        # smallest reachable clipped force m, and the target at least this much lower
        target = c - alpha * (c - np.maximum(c + low, 0.0))
        U = np.maximum(target + delta, finger_max)
        T = np.maximum(target @ self._ones4 + (palm + delta), total_max)
        need = None
        if min_grip > 0:
            if s.min_grip_soft:  # the most the finger, total and joint limits allow, less a margin
                high = np.maximum(a, b) @ self._sum4
                most = palm + np.minimum(U - margin, c + high) @ self._ones4
                grip = np.minimum(np.minimum(most, T - margin) - s.grip_margin, min_grip)
            else:  # hard: exactly F_min, whether the limits allow it or not
                grip = np.full(self.H, min_grip)
            need = grip - (palm + float(c @ self._ones4))  # on sum_i g_i^T dx_h + s_h
            if not float((need - low @ self._ones4).max()) > 0.0:  # no reachable command falls short
                need = None
        return U, T, need, low

    def _limits1(self, down, up, gj, c, palm, finger_max, total_max, min_grip):
        """``_limits`` at H = 1 as lists (``down``/``up`` 16, ``c``/``finger_max`` lists of 4):
        scalar Python over the 4 fingers, where a numpy call on a 4-vector costs more than the
        arithmetic. ``(U (4), T, need or None)``.
        """
        s = self.settings
        alpha, delta = s.relax_rate, s.relax_margin
        a = gj * down
        b = gj * up
        low = _finger_sums(np.minimum(a, b))
        target = [ci - alpha * (ci - (ci + li if ci + li > 0.0 else 0.0)) for ci, li in zip(c, low)]
        U = [t + delta if t + delta > f else f for t, f in zip(target, finger_max)]
        T = target[0] + target[1] + target[2] + target[3] + (palm + delta)
        T = T if T > total_max else total_max
        if not min_grip > 0:
            return U, T, None
        if s.min_grip_soft:
            margin = s.force_margin
            most = palm
            for Ui, ci, hi in zip(U, c, _finger_sums(np.maximum(a, b))):
                most += min(Ui - margin, ci + hi)
            grip = min(min(most, T - margin) - s.grip_margin, min_grip)
        else:
            grip = min_grip
        need = grip - (palm + c[0] + c[1] + c[2] + c[3])
        return U, T, (need if need > low[0] + low[1] + low[2] + low[3] else None)

    def _finite(self, proposal, q_prev, gain, force) -> bool:
        """All inputs finite (limits: not NaN), checked element by element."""
        scalars = (force.palm, force.min_grip)
        hold = np.asarray(force.hold, float)
        return bool(np.isfinite(np.concatenate((proposal, q_prev, hold, gain.ravel(), scalars))).all()
                    and not np.isnan(np.asarray(force.finger_max, float)).any()
                    and not np.isnan(force.total_max))

    def _solve_once(self):
        """One OSQP solve from the current iterates: ``(info, x, y)``."""
        ext = self._ext
        if ext is not None:
            ext.solve()
            solution = ext.solution
            return ext.info, solution.x, solution.y
        result = self._solver.solve(raise_error=False)
        return result.info, result.x, result.y

    def _set_stage(self, stage: int) -> None:
        """ADMM tolerance and iteration limit of ``stage`` (``self._stages``; the last is final)."""
        s = self.settings
        eps_abs, eps_rel, max_iter = self._final
        if stage < len(self._stages) - 1:
            eps_abs = eps_rel = self._stages[stage]
            max_iter = min(s.polish_max_iter, max_iter)
        if self._ext is not None:
            st = self._osqp_settings
            st.eps_abs, st.eps_rel, st.max_iter = eps_abs, eps_rel, max_iter
            self._ext.update_settings(st)
        else:
            self._solver.update_settings(eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter)

    def _run(self):
        """Solve: ``(info, x, y, iterations, OSQP's solve time)``.

        In stages when ``polish_eps`` is set: ADMM to each of its tolerances in turn, each
        followed by polishing; the first polished solution with residuals below
        ``polish_accept`` is the exact optimum (its active set is the optimal one) and is kept.
        Otherwise ADMM goes on from where it stopped, to the next tolerance and finally to
        ``eps_abs``/``eps_rel``; where a stage failed (e.g. rho adapted into a stall), from a
        cold start with rho reset; with ``stage_rho``, rho first goes to OSQP's estimate.
        """
        return self._stages_from(*self._solve_once())

    def _stages_from(self, info, x, y):
        """``_run`` after the first stage's solve gave ``info, x, y``."""
        dirty = info.rho_updates > 0
        iterations, solve_time = info.iter, info.solve_time
        last = len(self._stages) - 1
        if last:
            accept = self.settings.polish_accept
            stage_rho = self.settings.stage_rho
            rho = float(info.rho_estimate) if dirty else self._rho0
            stage = 0
            while stage < last:
                status = info.status_val
                if status == STATUS_SOLVED and info.status_polish == 1 and info.prim_res <= accept \
                        and info.dual_res <= accept:
                    break
                if status not in _ACCEPTED:
                    self._solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))
                    if self._ext is not None:
                        self._ext.update_rho(self._rho0)
                    else:
                        self._solver.update_settings(rho=self._rho0)
                    rho = self._rho0
                elif stage_rho > 1.0:
                    estimate = float(info.rho_estimate)
                    if estimate > rho * stage_rho or estimate * stage_rho < rho:
                        if self._ext is not None:
                            self._ext.update_rho(estimate)
                        else:
                            self._solver.update_settings(rho=estimate)
                        rho, dirty = estimate, True
                stage += 1
                self._set_stage(stage)
                info, x, y = self._solve_once()
                dirty = dirty or info.rho_updates > 0
                iterations += info.iter
                solve_time += info.solve_time
            if stage:
                self._set_stage(0)
        self._rho_dirty = dirty
        return info, x, y, iterations, solve_time

    def _read_inputs(self, proposal, q_prev, force: ForceBounds):
        """The tick's inputs as floats: ``(proposal, q_prev, gain, hold, finger_max, palm,
        min_grip, total_max, gain_abs)`` (vectors as arrays, per-finger values as lists), or
        None when one is not finite. One finite number says every input is finite (a NaN or
        inf anywhere makes the dot product or a sum NaN or inf); where it is not (or it
        overflowed), the inputs are checked element-wise."""
        proposal = np.asarray(proposal, dtype=float)
        q_prev = np.asarray(q_prev, dtype=float)
        gain = np.asarray(force.gain, dtype=float)
        hold = np.asarray(force.hold, dtype=float).tolist()
        finger_max = np.asarray(force.finger_max, dtype=float).tolist()
        palm, min_grip, total_max = float(force.palm), float(force.min_grip), float(force.total_max)
        gain_abs = [r[0] + r[1] + r[2] + r[3] for r in np.abs(gain).tolist()]  # per finger
        check = float(proposal.dot(q_prev)) + sum(hold) + sum(gain_abs) + palm + min_grip
        limit = sum(finger_max) + total_max
        if (not math.isfinite(check) or limit != limit) and not self._finite(proposal, q_prev, gain, force):
            return None
        return proposal, q_prev, gain, hold, finger_max, palm, min_grip, total_max, gain_abs

    def _solve1(self, proposal, q_prev, force: ForceBounds) -> QpResult:
        """``solve`` at H = 1 on OSQP's compiled solver without own row scaling: the same
        arithmetic in the same order as the general path (so the same data, bit for bit, which
        the hot-path test checks through the iterations) in fewer and cheaper steps: numpy only
        over the 16 joints, into preallocated buffers and the rows of ``l``/``u`` in place (a
        ufunc with an array operand, ``np.dot`` rather than ``@``), the 4 fingers unrolled in
        scalar Python, the first stage's acceptance (``_run``) inline."""
        s = self.settings
        inputs = self._read_inputs(proposal, q_prev, force)
        if inputs is None:
            return self.hold(q_prev, STATUS_NONFINITE, force)
        proposal, q_in, gain, hold_in, fmax_in, palm, min_grip, total_max, (ga0, ga1, ga2, ga3) = inputs
        lower, upper = self.lower, self.upper
        qc = np.maximum(q_in, lower, out=self._qc)
        np.minimum(qc, upper, out=qc)
        # caps as in solve
        total_max = total_max if total_max < _BIG else _BIG
        palm_c = palm if palm < _BIG else _BIG
        min_grip = min_grip if min_grip < _BIG else _BIG
        h0, h1, h2, h3 = [h if h > 0.0 else 0.0 for h in hold_in]
        f0, f1, f2, f3 = [f if f < _BIG else _BIG for f in fmax_in]
        span = s.rate_limit  # H rate_limit
        c0 = min(h0, (f0 if f0 > total_max else total_max) + ga0 * span + 1.0)
        c1 = min(h1, (f1 if f1 > total_max else total_max) + ga1 * span + 1.0)
        c2 = min(h2, (f2 if f2 > total_max else total_max) + ga2 * span + 1.0)
        c3 = min(h3, (f3 if f3 > total_max else total_max) + ga3 * span + 1.0)
        k0, k1, k2, k3 = contact = (ga0 > 0.0, ga1 > 0.0, ga2 > 0.0, ga3 > 0.0)
        # the box rows: the reachable box, in place
        down, up = self._box_l0, self._box_u0
        np.subtract(lower, qc, out=down)
        np.maximum(down, self._neg_r16, out=down)
        np.subtract(upper, qc, out=up)
        np.minimum(up, self._r16, out=up)
        # _limits1, unrolled
        gj = gain.reshape(NJ)
        ab0, ab1 = self._ab0, self._ab1
        np.multiply(gj, down, out=ab0)
        np.multiply(gj, up, out=ab1)
        m0, m1, m2, m3 = _finger_sums(np.minimum(ab0, ab1, out=self._mm0))
        alpha, delta, margin = s.relax_rate, s.relax_margin, s.force_margin
        t0 = c0 - alpha * (c0 - (c0 + m0 if c0 + m0 > 0.0 else 0.0))
        t1 = c1 - alpha * (c1 - (c1 + m1 if c1 + m1 > 0.0 else 0.0))
        t2 = c2 - alpha * (c2 - (c2 + m2 if c2 + m2 > 0.0 else 0.0))
        t3 = c3 - alpha * (c3 - (c3 + m3 if c3 + m3 > 0.0 else 0.0))
        U0 = t0 + delta if t0 + delta > f0 else f0
        U1 = t1 + delta if t1 + delta > f1 else f1
        U2 = t2 + delta if t2 + delta > f2 else f2
        U3 = t3 + delta if t3 + delta > f3 else f3
        T = t0 + t1 + t2 + t3 + (palm_c + delta)
        T = T if T > total_max else total_max
        c_sum = c0 + c1 + c2 + c3
        need = None
        if min_grip > 0:
            if s.min_grip_soft:
                x0, x1, x2, x3 = _finger_sums(np.maximum(ab0, ab1, out=self._mm1))
                most = palm_c + min(U0 - margin, c0 + x0) + min(U1 - margin, c1 + x1) \
                    + min(U2 - margin, c2 + x2) + min(U3 - margin, c3 + x3)
                grip = min(min(most, T - margin) - s.grip_margin, min_grip)
            else:
                grip = min_grip
            need = grip - (palm_c + c0 + c1 + c2 + c3)
            if not need > m0 + m1 + m2 + m3:
                need = None
        relaxed = T > total_max or U0 > f0 or U1 > f1 or U2 > f2 or U3 > f3
        fin_u = [U0 - margin - c0, U1 - margin - c1, U2 - margin - c2, U3 - margin - c3]
        t_u = T - (margin + palm_c + c_sum)
        n_contact = k0 + k1 + k2 + k3
        if n_contact <= 1:  # the finger rows imply the total's upper bound: lifted (see solve)
            if n_contact:
                first = contact.index(True)
                fin_u[first] = min(fin_u[first], t_u)
            t_u = _INF
        elif (fin_u[0] if k0 else 0.0) + (fin_u[1] if k1 else 0.0) + (fin_u[2] if k2 else 0.0) \
                + (fin_u[3] if k3 else 0.0) <= t_u:
            t_u = _INF
        if need is None:
            t_l = -_INF
        else:
            t_l = need + margin
            if t_l > t_u:
                if not s.min_grip_soft:  # a hard minimum grip above the total: infeasible
                    self._restart()
                    return self.hold(qc, STATUS_PRIMAL_INFEASIBLE, force)
                t_l = t_u
        fin_u.append(t_u)
        self._uf[:] = fin_u
        self._lf[:] = [-c0 if k0 else -_INF, -c1 if k1 else -_INF, -c2 if k2 else -_INF, -c3 if k3 else -_INF, t_l]
        # cost: W ||dx - (clip(proposal) - q_prev)||^2
        pc = np.maximum(proposal, lower, out=self._pc)
        np.minimum(pc, upper, out=pc)
        np.subtract(pc, qc, out=pc)
        np.multiply(self._track0, pc, out=self._q_x0)
        ext = self._ext
        ext.update_data_vec(self._q, self._l, self._u)
        gl = gj.tolist()
        if gl != self._last_gain:  # same gains (e.g. no contact): keep the factorisation
            Ax = self._Ax
            if self._gain_slices is None:
                Ax[self._gain_pos] = gj[self._gain_joint]
            else:
                for where in self._gain_slices:
                    Ax[where] = gj
            ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
            self._last_gain = gl
        if self._rho_dirty and s.reset_rho:
            ext.update_rho(self._rho0)
        ext.solve()
        info = ext.info
        solution = ext.solution
        x, y = solution.x, solution.y
        status = info.status_val
        accept = s.polish_accept
        if status == STATUS_SOLVED and info.status_polish == 1 and info.prim_res <= accept \
                and info.dual_res <= accept and len(self._stages) > 1:  # _run's first stage kept
            iterations, solve_time = info.iter, info.solve_time
            self._rho_dirty = info.rho_updates > 0
        else:
            info, x, y, iterations, solve_time = self._stages_from(info, x, y)
            status = info.status_val
        status = int(status)
        if status not in _ACCEPTED or x is None or not (math.isfinite(x.dot(x)) or np.isfinite(x).all()):
            self._restart()
            return self.hold(qc, status if status not in _ACCEPTED else STATUS_REJECTED, force)
        # post-check: the command clipped to the box, its predicted forces within U and T
        dx = np.maximum(x[:NJ], down, out=self._dx)
        np.minimum(dx, up, out=dx)
        cmd = np.add(qc, dx)
        np.maximum(cmd, lower, out=cmd)
        np.minimum(cmd, upper, out=cmd)
        np.subtract(cmd, qc, out=dx)
        d0, d1, d2, d3 = _finger_sums(np.multiply(gj, dx, out=dx))
        l0, l1, l2, l3 = c0 + d0, c1 + d1, c2 + d2, c3 + d3
        if l0 > U0 or l1 > U1 or l2 > U2 or l3 > U3 or l0 + l1 + l2 + l3 + palm_c > T:
            self._restart()
            return self.hold(qc, STATUS_REJECTED, force)
        self._last_x = x
        tol = s.clamp_tolerance
        y0, y1, y2, y3, y4 = y[self._force_rows].tolist()
        clamped = y0 > tol or y1 > tol or y2 > tol or y3 > tol or abs(y4) > tol
        finger = [h0 + d0 if h0 + d0 > 0.0 else 0.0, h1 + d1 if h1 + d1 > 0.0 else 0.0,
                  h2 + d2 if h2 + d2 > 0.0 else 0.0, h3 + d3 if h3 + d3 > 0.0 else 0.0]
        slack = x.item(NJ) * s.slack_scale
        result = _new_result1(_Result1)
        result.__dict__ = {"command": cmd, "trajectory": cmd[None].copy(), "status": status, "ok": True,
                           "total_force": float(sum(finger) + palm), "relaxed": relaxed, "clamped": clamped,
                           "slack": slack if slack > 0.0 else 0.0, "iterations": iterations,
                           "solve_time": solve_time, "_floats": finger + [U0, U1, U2, U3, T]}
        return result

    # ------------------------------------------------------------------ one tick
    def set_joint_rates(self, rate: Optional[np.ndarray]) -> None:
        r"""Per-joint rate limits (16, rad per step, each in (0, ``rate_limit``]) for the next
        solves; None: ``rate_limit`` for every joint. They bound the first step's box (the
        applied command) and the reachable box of every step, :math:`|x_h - q_{prev}| \le
        (h+1) r_j`; the step-to-step rate rows of H > 1 keep ``rate_limit``."""
        r = np.full(NJ, self.settings.rate_limit) if rate is None else np.asarray(rate, float)
        if r.shape != (NJ,) or not (np.all(r > 0) and np.all(r <= self.settings.rate_limit)):
            raise ValueError(f"joint rates: expected 16 values in (0, {self.settings.rate_limit}], got {r}")
        np.copyto(self._r16, r)
        np.negative(self._r16, out=self._neg_r16)
        self._reach = self._steps * self._r16  # (H, 16)
        self._neg_reach = -self._reach

    def solve(self, proposal: np.ndarray, q_prev: np.ndarray, force: ForceBounds) -> QpResult:
        """Project ``proposal`` (16) given the last command ``q_prev`` (16, within limits)."""
        if self._fast1 and self._ext is not None:
            return self._solve1(proposal, q_prev, force)
        s, H = self.settings, self.H
        inputs = self._read_inputs(proposal, q_prev, force)
        if inputs is None:
            return self.hold(q_prev, STATUS_NONFINITE, force)
        proposal, q_prev, gain, hold_in, finger_max, palm, min_grip, total_max, gain_abs = inputs
        lower, upper = self.lower, self.upper
        q_prev = np.minimum(np.maximum(q_prev, lower), upper)
        hold = [h if h > 0.0 else 0.0 for h in hold_in]
        # Cap forces so far over every limit that their exact size no longer matters (the
        # bounds then follow the reachable minimum either way): keeps OSQP's data O(limits).
        finger_max = [f if f < _BIG else _BIG for f in finger_max]
        total_max = total_max if total_max < _BIG else _BIG
        palm_c = palm if palm < _BIG else _BIG
        min_grip = min_grip if min_grip < _BIG else _BIG
        span = H * s.rate_limit
        c = [min(h, (f if f > total_max else total_max) + g * span + 1.0)
             for h, f, g in zip(hold, finger_max, gain_abs)]
        c_sum = c[0] + c[1] + c[2] + c[3]
        gj = gain.reshape(NJ)
        margin = s.force_margin
        contact = [g > 0.0 for g in gain_abs]
        n_contact = contact.count(True)
        fin_l = [-ci if k else -_INF for ci, k in zip(c, contact)]
        # own row scaling (force_row_norm): finger row i and the total row to that norm
        norm = s.force_row_norm
        gl = gj.tolist()
        new_gain = gl != self._last_gain  # same gains (e.g. no contact): keep the factorisation
        if norm > 0.0 and new_gain:
            sq = (gain * gain) @ self._ones4
            total_sq = float(sq @ self._ones4) + s.slack_scale * s.slack_scale
            self._row_scale = np.array([norm / math.sqrt(v) if v > 0.0 else 1.0 for v in sq.tolist()]
                                       + [norm / math.sqrt(total_sq)])
        d = self._row_scale.tolist() if norm > 0.0 else None
        box_l, box_u = self._box_l, self._box_u
        if H == 1:  # the box rows are the reachable box; scalar Python over the 4 fingers
            down = np.maximum(lower - q_prev, self._neg_r16, out=self._box_l0)
            up = np.minimum(upper - q_prev, self._r16, out=self._box_u0)
            U, T, need = self._limits1(down, up, gj, c, palm_c, finger_max, total_max, min_grip)
            relaxed = T > total_max or any(Ui > f for Ui, f in zip(U, finger_max))
            fin_u = [Ui - margin - ci for Ui, ci in zip(U, c)]
            t_u = T - (margin + palm_c + c_sum)
            # The finger rows imply the total's upper bound where the contact fingers' bounds
            # sum to at most it: then it is lifted (an active total parallel to its finger rows
            # doubles ADMM's iterations; the solution is the same).
            if n_contact <= 1:
                if n_contact:
                    first = contact.index(True)
                    fin_u[first] = min(fin_u[first], t_u)
                t_u = _INF
            elif sum(fu for fu, k in zip(fin_u, contact) if k) <= t_u:
                t_u = _INF
            if need is None:
                t_l = -_INF
            else:
                t_l = need + margin
                if t_l > t_u:
                    if not s.min_grip_soft:  # a hard minimum grip above the total: no command meets both
                        self._restart()
                        return self.hold(q_prev, STATUS_PRIMAL_INFEASIBLE, force)
                    t_l = t_u  # soft: G_h <= T_h - margin - grip_margin, so only rounding gets here
            if d is not None:
                fin_l = [v * di for v, di in zip(fin_l, d)]
                fin_u = [v * di for v, di in zip(fin_u, d)]
                dt = d[NF]
                t_l = t_l * dt if t_l > -_INF else t_l
                t_u = t_u * dt if t_u < _INF else t_u
            self._fin_l[0] = fin_l
            self._fin_u[0] = fin_u
            self._tot_l[0] = t_l
            self._tot_u[0] = t_u
            U0, T0 = U, T
        else:
            lo, hi = lower - q_prev, upper - q_prev
            down = np.maximum(lo, self._neg_reach)  # (H, 16): what the rate allows after h+1 steps
            up = np.minimum(hi, self._reach)
            box_l[0], box_u[0] = down[0], up[0]
            box_l[1:], box_u[1:] = lo, hi
            cv = np.array(c)
            fmv = np.array(finger_max)
            U, T, need, _ = self._limits(down, up, gj, cv, palm_c, fmv, total_max, min_grip)
            relaxed = float(T.max()) > total_max or float((U - fmv).max()) > 0.0
            fin_u = U - (cv + margin)
            t_u = T - (margin + palm_c + c_sum)
            if n_contact <= 1:
                if n_contact:
                    first = contact.index(True)
                    np.minimum(fin_u[:, first], t_u, out=fin_u[:, first])
                t_u = _INF
            else:
                t_u[fin_u @ self._contact_mask[tuple(contact)] <= t_u] = _INF
            if need is None:
                t_l = -_INF
            else:
                t_l = need + margin
                if float((t_l - t_u).max()) > 0.0:
                    if not s.min_grip_soft:
                        self._restart()
                        return self.hold(q_prev, STATUS_PRIMAL_INFEASIBLE, force)
                    t_l = np.minimum(t_l, t_u)
            if d is not None:
                dv, dt = self._row_scale[:NF], d[NF]
                fin_l = np.array(fin_l) * dv
                fin_u = fin_u * dv
                t_l = np.where(t_l > -_INF, t_l * dt, -_INF)
                t_u = np.where(t_u < _INF, t_u * dt, _INF)
            self._fin_l[:] = fin_l
            self._fin_u[:] = fin_u
            self._tot_l[:] = t_l
            self._tot_u[:] = t_u
            U0, T0 = U[0].tolist(), float(T[0])

        # cost over dx_h = x_h - q_prev: W ||dx_h - (p_h - q_prev)||^2 (+ smoothing in P)
        np.multiply(self._track0 if H == 1 else self._track, np.minimum(np.maximum(proposal, lower), upper) - q_prev,
                    out=self._q_x0 if H == 1 else self._q_x)
        if new_gain:
            if d is None:
                self._Ax[self._gain_pos] = gj[self._gain_joint]
            else:
                self._Ax[self._gain_pos] = gj[self._gain_joint] * self._row_scale[self._gain_kind]
                self._Ax[self._s_tot_pos] = s.slack_scale * d[NF]
            self._last_gain = gl
        warm = None
        if H > 1 and s.shift_warm_start and self._last_x is not None:
            last = self._last_x.reshape(H, NV)
            shifted = last[self._shift]  # steps 1..H-1, H-1
            shifted[:, :NJ] -= last[0, :NJ]  # relative to the new q_prev (the last command)
            warm = shifted.ravel()
        # rho adapted to an earlier tick's problem slows this one down: back to rho0 (a KKT
        # refactorisation, so only when the last solve changed it)
        reset = s.reset_rho and self._rho_dirty
        l, u = self._l, self._u
        ext = self._ext
        if ext is not None:
            ext.update_data_vec(self._q, l, u)
            if new_gain:
                ext.update_data_mat(P_x=None, P_i=None, A_x=self._Ax, A_i=None)
            if reset:
                ext.update_rho(self._rho0)
            if warm is not None:
                ext.warm_start(warm, None)
        else:
            solver = self._solver
            if new_gain:
                solver.update(q=self._q, l=l, u=u, Ax=self._Ax)
            else:
                solver.update(q=self._q, l=l, u=u)
            if reset:
                solver.update_settings(rho=self._rho0)
            if warm is not None:
                solver.warm_start(x=warm)
        info, x, y, iterations, solve_time = self._run()
        status = int(info.status_val)
        if status not in _ACCEPTED or x is None or not (math.isfinite(x.dot(x)) or np.isfinite(x).all()):
            self._restart()
            return self.hold(q_prev, status if status not in _ACCEPTED else STATUS_REJECTED, force)
        cmd = np.minimum(np.maximum(q_prev + np.minimum(np.maximum(x[:NJ], box_l[0]), box_u[0]), lower), upper)
        change = _finger_sums(gj * (cmd - q_prev))
        lin = [ci + dc for ci, dc in zip(c, change)]
        if any(v > Ui for v, Ui in zip(lin, U0)) or lin[0] + lin[1] + lin[2] + lin[3] + palm_c > T0:
            self._restart()
            return self.hold(q_prev, STATUS_REJECTED, force)
        self._last_x = x
        tol = s.clamp_tolerance
        duals = y[self._force_rows].tolist()  # (scaled rows: the same signs, scaled magnitudes)
        if d is not None:
            duals = [v * d[k] for v, k in zip(duals, self._dual_kind)]
        clamped = max(duals[:NF * H]) > tol or max(map(abs, duals[NF * H:])) > tol
        finger = [h + dc if h + dc > 0.0 else 0.0 for h, dc in zip(hold, change)]
        if H == 1:
            traj = cmd.reshape(1, NJ).copy()
            U, T = np.array([U]), np.array([T])
        else:  # U, T: fresh arrays of this tick's (_limits), not kept
            traj = x.reshape(H, NV)[:, :NJ] + q_prev
            traj[0] = cmd
        return QpResult(cmd, traj, status, True, np.array(finger), float(sum(finger) + force.palm),
                        U, T, relaxed, clamped, max(0.0, float(x[NJ]) * s.slack_scale),
                        int(iterations), float(solve_time))
