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
tick; the public methods are the fallback). The per-finger arithmetic is scalar Python: a
numpy call on a 4-vector costs more than its arithmetic.

Solving, in stages (``_run``): ADMM to ``polish_eps = (1e-3, 1e-4)`` in turn, each time
followed by polishing (the equality QP of the active set the iterate points to); the first
polished solution whose residuals are below ``polish_accept = 1e-7`` is the exact optimum
(OSQP projects the polished duals onto the normal cone, so a wrong active set shows in the
residuals) and is kept. Otherwise ADMM goes on from where it stopped, finally to
``eps_abs = eps_rel = 1e-5`` (after a failed stage from a cold start with rho reset: a warm
start whose adapted rho collapsed otherwise stalled to ``max_iter``). 3 % of the realistic
ticks at H = 1 and 8 % at H = 10 need more than the first stage. With ``force_margin``
(1 mN) and the post-check below the limits hold exactly either way. ``rho`` starts at 0.1
(the fewest iterations at p99 with the stages; 0.02 before them) and is reset to it before a
tick whenever the last solve adapted it (a rho adapted to one tick's problem slowed the next
one; a reset refactors the KKT matrix, so it is skipped when rho is unchanged). OSQP redoes
its Ruiz scaling at every ``Ax`` update: 6 iterations instead of 10 cost no more ADMM
iterations (within +-10 at p99) and cut that update from 74 to 52 us at H = 10 (6 to 4 us at
H = 1). Termination is checked every 5 iterations. ADMM iterations per tick (all stages,
p50 / p99) in the benchmark, before the shared row and the stages -> now: realistic H = 1
30 / 245 -> 10 / 115, H = 10 45 / 365 -> 15 / 165; stress H = 1 70 / 345 -> 30 / 165,
H = 10 325 / 805 -> 105 / 430.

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
_INF = 1e30  # OSQP_INFTY: "no bound" in l and u (what osqp.OSQP.update clips +-inf to)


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
    eps_abs: float = 1e-5  # final ADMM tolerance; with force_margin and the post-check, limits hold
    eps_rel: float = 1e-5
    max_iter: int = 4000
    polish: bool = True
    polish_eps: tuple = (1e-3, 1e-4)  # ADMM to these tolerances first, each time polishing (() : off)
    polish_accept: float = 1e-7  # a polished solution with residuals below this is kept
    polish_max_iter: int = 500  # iteration limit of those stages
    scaling: int = 6  # OSQP's Ruiz iterations, redone at every gain update
    rho: float = 0.1  # initial ADMM step (module docstring)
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
                       check_termination=s.check_termination)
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
            rows.append(s_of(h)); cols.append(s_of(h)); vals.append(2.0 * s.slack_weight)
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
            entries.append((start["total"] + h, s_of(h), 1.0, -1))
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
        self._last_gain: list = [math.nan] * NJ
        # constant parts
        self._l = l = np.full(m, -_INF)
        self._u = u = np.full(m, _INF)
        l[sl["rate"]] = -s.rate_limit
        u[sl["rate"]] = s.rate_limit
        l[sl["slack"]] = 0.0
        u[sl["slack"]] = _INF if s.min_grip_soft else 0.0
        self._q = np.zeros(n)
        self._q.reshape(H, NV)[:, NJ] = s.slack_linear_weight
        # views of q, l, u written every tick
        self._q_x = self._q.reshape(H, NV)[:, :NJ]
        self._box_l, self._box_u = l[sl["box"]].reshape(H, NJ), u[sl["box"]].reshape(H, NJ)
        self._force_rows = slice(sl["finger"].start, sl["total"].stop)  # finger rows, then total rows
        frac = (np.arange(1, H + 1) / H)[:, None] if s.interpolate else np.ones((H, 1))
        self._track = (-2.0 * self.W) * frac  # (H, 16): q_h = track_h * (target - q_prev)
        self._track0, self._q_x0 = self._track[0], self._q_x[0]  # H = 1: the same, 1-D
        self._box_l0, self._box_u0 = self._box_l[0], self._box_u[0]
        self._reach = np.arange(1, H + 1)[:, None] * s.rate_limit  # (H, 1)
        self._neg_reach = -self._reach
        self._sum4 = np.kron(np.eye(NF), np.ones((4, 1)))  # (16, 4): joint -> its finger, summed
        self._ones4 = np.ones(NF)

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
        hold = np.maximum(np.asarray(force.hold, float), 0.0).tolist()
        U, T, need = self._limits(down, up, gain.reshape(NJ), hold, float(force.palm),
                                  np.asarray(force.finger_max, float).tolist(), float(force.total_max),
                                  float(force.min_grip))
        return np.array(U), np.array(T), (None if need is None else np.array(need))

    def _limits(self, down, up, gj, c, palm, finger_max, total_max, min_grip):
        """``bounds`` as lists (U per step and finger, T and need per step) for the reachable box
        ``down..up`` (H, 16) of dx_h, the gains ``gj`` (16) and the held forces ``c`` (4, >= 0).

        Scalar Python over the 4 fingers: a numpy call on a 4-vector costs more than the
        arithmetic (this runs every tick).
        """
        s = self.settings
        alpha, delta, margin = s.relax_rate, s.relax_margin, s.force_margin
        a = gj * down  # (H, 16)
        b = gj * up
        lowest = (np.minimum(a, b) @ self._sum4).tolist()  # (H, 4) <= 0
        soft = s.min_grip_soft
        highest = (np.maximum(a, b) @ self._sum4).tolist() if min_grip > 0 and soft else None
        c_sum = c[0] + c[1] + c[2] + c[3]
        U_all, T_all, need, short = [], [], [], False
        for h, low in enumerate(lowest):
            # smallest reachable clipped force m, and the target at least this much lower
            target = [ci - alpha * (ci - (ci + li if ci + li > 0.0 else 0.0)) for ci, li in zip(c, low)]
            U = [t + delta if t + delta > f else f for t, f in zip(target, finger_max)]
            T = target[0] + target[1] + target[2] + target[3] + (palm + delta)
            T = T if T > total_max else total_max
            U_all.append(U)
            T_all.append(T)
            if min_grip > 0:
                if soft:  # the most the finger, total and joint limits allow, less a margin
                    most = palm
                    for Ui, ci, hi in zip(U, c, highest[h]):
                        most += min(Ui - margin, ci + hi)
                    grip = min(min(most, T - margin) - s.grip_margin, min_grip)
                else:  # hard: exactly F_min, whether the limits allow it or not
                    grip = min_grip
                value = grip - (palm + c_sum)  # on sum_i g_i^T dx_h + s_h
                need.append(value)
                short = short or value > low[0] + low[1] + low[2] + low[3]  # some reachable command falls short
        return U_all, T_all, (need if short else None)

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
        cold start with rho reset.
        """
        info, x, y = self._solve_once()
        dirty = int(getattr(info, "rho_updates", 1)) > 0
        iterations, solve_time = int(info.iter), float(info.solve_time)
        last = len(self._stages) - 1
        accept = self.settings.polish_accept
        stage = 0
        while stage < last:
            status = int(info.status_val)
            if (status == STATUS_SOLVED and int(info.status_polish) == 1
                    and info.prim_res <= accept and info.dual_res <= accept):
                break
            if status not in _ACCEPTED:
                self._solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))
                if self._ext is not None:
                    self._ext.update_rho(self._rho0)
                else:
                    self._solver.update_settings(rho=self._rho0)
            stage += 1
            self._set_stage(stage)
            info, x, y = self._solve_once()
            dirty = dirty or int(getattr(info, "rho_updates", 1)) > 0
            iterations += int(info.iter)
            solve_time += float(info.solve_time)
        if stage:
            self._set_stage(0)
        self._rho_dirty = dirty
        return info, x, y, iterations, solve_time

    # ------------------------------------------------------------------ one tick
    def solve(self, proposal: np.ndarray, q_prev: np.ndarray, force: ForceBounds) -> QpResult:
        """Project ``proposal`` (16) given the last command ``q_prev`` (16, within limits)."""
        s, H = self.settings, self.H
        proposal = np.asarray(proposal, dtype=float)
        q_prev = np.asarray(q_prev, dtype=float)
        gain = np.asarray(force.gain, dtype=float)
        hold_in = np.asarray(force.hold, dtype=float).tolist()
        finger_max = np.asarray(force.finger_max, dtype=float).tolist()
        palm, min_grip, total_max = float(force.palm), float(force.min_grip), float(force.total_max)
        gain_abs = (np.abs(gain) @ self._ones4).tolist()  # per finger
        # One finite number says every input is finite (a NaN or inf anywhere makes the dot
        # product or a sum NaN or inf); where it is not (or it overflowed), check element-wise.
        check = float(proposal @ q_prev) + sum(hold_in) + sum(gain_abs) + palm + min_grip
        limit = sum(finger_max) + total_max
        if not math.isfinite(check) or limit != limit:
            if not self._finite(proposal, q_prev, gain, force):
                return self.hold(q_prev, STATUS_NONFINITE, force)
        lower, upper = self.lower, self.upper
        q_prev = np.minimum(np.maximum(q_prev, lower), upper)
        hold = [h if h > 0.0 else 0.0 for h in hold_in]
        # Cap forces so far over every limit that their exact size no longer matters (the
        # bounds then follow the reachable minimum either way): keeps OSQP's data O(limits).
        finger_max = [f if f < _BIG else _BIG for f in finger_max]
        total_max = min(total_max, _BIG)
        palm_c = min(palm, _BIG)
        min_grip = min(min_grip, _BIG)
        span = H * s.rate_limit
        c = [min(h, (f if f > total_max else total_max) + g * span + 1.0)
             for h, f, g in zip(hold, finger_max, gain_abs)]
        c_sum = c[0] + c[1] + c[2] + c[3]
        gj = gain.reshape(NJ)
        lo, hi = lower - q_prev, upper - q_prev
        box_l, box_u = self._box_l, self._box_u
        if H == 1:  # the box rows are the reachable box
            r = s.rate_limit
            np.maximum(lo, -r, out=self._box_l0)
            np.minimum(hi, r, out=self._box_u0)
            down, up = box_l, box_u
        else:
            down = np.maximum(lo, self._neg_reach)  # (H, 16): what the rate allows after h+1 steps
            up = np.minimum(hi, self._reach)
            box_l[0], box_u[0] = down[0], up[0]
            box_l[1:], box_u[1:] = lo, hi
        U, T, need = self._limits(down, up, gj, c, palm_c, finger_max, total_max, min_grip)
        relaxed = any(Ui > f for row in U for Ui, f in zip(row, finger_max)) or any(t > total_max for t in T)

        # cost over dx_h = x_h - q_prev: W ||dx_h - (p_h - q_prev)||^2 (+ smoothing in P)
        np.multiply(self._track0 if H == 1 else self._track, np.minimum(np.maximum(proposal, lower), upper) - q_prev,
                    out=self._q_x0 if H == 1 else self._q_x)
        # finger rows 0 <= c_i + g_i^T dx_h <= U - margin (no lower bound without contact), then
        # the total rows: need + margin <= g^T dx_h + s_h <= T - margin - palm - sum c
        margin = s.force_margin
        contact = [g > 0.0 for g in gain_abs]
        n_contact = sum(contact)
        first = contact.index(True) if n_contact else -1
        fin_l = [-ci if k else -_INF for ci, k in zip(c, contact)]
        rows_l, rows_u, tot_l, tot_u = [], [], [], []
        for h in range(H):
            fin_u = [Ui - margin - ci for Ui, ci in zip(U[h], c)]
            t_u = T[h] - (margin + palm_c + c_sum)
            # The finger rows imply the total's upper bound where the contact fingers' bounds
            # sum to at most it: then it is lifted (an active total parallel to its finger rows
            # doubles ADMM's iterations; the solution is the same).
            if n_contact <= 1:
                if n_contact:
                    fin_u[first] = min(fin_u[first], t_u)
                t_u = _INF
            elif sum(fu for fu, k in zip(fin_u, contact) if k) <= t_u:
                t_u = _INF
            if need is None:
                t_l = -_INF
            else:
                t_l = need[h] + margin
                if t_l > t_u:
                    if not s.min_grip_soft:  # a hard minimum grip above the total: no command meets both
                        self._restart()
                        return self.hold(q_prev, STATUS_PRIMAL_INFEASIBLE, force)
                    t_l = t_u  # soft: G_h <= T_h - margin - grip_margin, so only rounding gets here
            rows_l += fin_l
            rows_u += fin_u
            tot_l.append(t_l)
            tot_u.append(t_u)
        rows = self._force_rows
        self._l[rows] = rows_l + tot_l
        self._u[rows] = rows_u + tot_u
        gl = gj.tolist()
        new_gain = gl != self._last_gain  # same gains (e.g. no contact): keep the factorisation
        if new_gain:
            self._Ax[self._gain_pos] = gj[self._gain_joint]
            self._last_gain = gl
        warm = None
        if H > 1 and s.shift_warm_start and self._last_x is not None:
            last = self._last_x.reshape(H, NV)
            shifted = np.concatenate((last[1:], last[-1:]))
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
        if status not in _ACCEPTED or x is None or not (math.isfinite(x @ x) or np.isfinite(x).all()):
            self._restart()
            return self.hold(q_prev, status if status not in _ACCEPTED else STATUS_REJECTED, force)
        cmd = np.minimum(np.maximum(q_prev + np.minimum(np.maximum(x[:NJ], box_l[0]), box_u[0]), lower), upper)
        change = ((gj * (cmd - q_prev)) @ self._sum4).tolist()
        lin = [ci + d for ci, d in zip(c, change)]
        if any(v > Ui for v, Ui in zip(lin, U[0])) or lin[0] + lin[1] + lin[2] + lin[3] + palm_c > T[0]:
            self._restart()
            return self.hold(q_prev, STATUS_REJECTED, force)
        self._last_x = x
        tol = s.clamp_tolerance
        duals = y[self._force_rows].tolist()
        clamped = any(v > tol for v in duals[:NF * H]) or any(v > tol or v < -tol for v in duals[NF * H:])
        finger = [h + d if h + d > 0.0 else 0.0 for h, d in zip(hold, change)]
        if H == 1:
            traj = cmd.reshape(1, NJ).copy()
        else:
            traj = x.reshape(H, NV)[:, :NJ] + q_prev
            traj[0] = cmd
        return QpResult(cmd, traj, status, True, np.array(finger), float(sum(finger) + force.palm),
                        np.array(U), np.array(T), relaxed, clamped, max(0.0, float(x[NJ])), iterations, solve_time)
