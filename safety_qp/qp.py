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
tick; the public methods are the fallback). Tolerances: ``eps_abs = eps_rel = 1e-5`` with ``force_margin`` (1 mN)
and the post-check below, so limits hold exactly while ADMM stops early; ``rho`` is reset to
its initial 0.02 before a tick whenever the last solve adapted it (rho adapted to one tick's
problem doubled the next one's iterations; a reset refactors the KKT matrix, so it is skipped
when rho is unchanged), checks every 5 iterations, polishing on. A result is accepted only
if OSQP reports it solved, it is finite and, after clipping to the joint and rate box, its
predicted forces are within the (unmargined) bounds; otherwise the last command is held
(``ok`` False) and OSQP restarts from that hold.
"""

from __future__ import annotations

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
    eps_abs: float = 1e-5  # with force_margin and the post-check, limits hold exactly
    eps_rel: float = 1e-5
    max_iter: int = 4000
    polish: bool = True
    rho: float = 0.02  # initial ADMM step; 0.02 took ~4x fewer iterations than 0.1 here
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
                       polishing=s.polish, warm_starting=True, rho=s.rho,
                       check_termination=s.check_termination)
        options.update(s.osqp_options)
        self._solver.setup(self._P, self._q, self._A, self._l, self._u, **options)
        self._rho0 = float(options["rho"])
        self._rho_dirty = False  # the last solve adapted rho away from rho0
        ext = getattr(self._solver, "_solver", None)  # the compiled solver behind osqp.OSQP
        needed = ("update_data_vec", "update_data_mat", "update_rho", "solve", "warm_start")
        self._ext = ext if ext is not None and all(hasattr(ext, a) for a in needed) else None
        self._last_x: Optional[np.ndarray] = None

    # ------------------------------------------------------------------ structure
    def _build(self) -> None:
        """P, A (fixed sparsity) and the constant parts of q, l, u.

        Variables z = [dx_0, s_0, dx_1, s_1, ...] (17 per step). Rows are grouped by kind, each
        group contiguous so that a tick writes slices: box (16 H), rate (16 (H-1)), finger
        (4 H), total (H), grip (H), slack (H).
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
        count = {"box": NJ * H, "rate": NJ * (H - 1), "finger": NF * H, "total": H, "grip": H, "slack": H}
        start, offset = {}, 0
        for kind, size in count.items():
            start[kind] = offset
            offset += size
        self.m = m = offset
        self._slices = {k: slice(start[k], start[k] + count[k]) for k in count}
        for h in range(H):
            x = x_of(h)
            for j in range(NJ):
                entries.append((start["box"] + NJ * h + j, x[j], 1.0, -1))
                if h > 0:
                    row = start["rate"] + NJ * (h - 1) + j
                    entries += [(row, x[j], 1.0, -1), (row, x_of(h - 1)[j], -1.0, -1)]
                entries.append((start["finger"] + NF * h + j // 4, x[j], 1.0, j))
                entries.append((start["total"] + h, x[j], 1.0, j))
                entries.append((start["grip"] + h, x[j], 1.0, j))
            entries.append((start["grip"] + h, s_of(h), 1.0, -1))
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
        self._last_gain = np.full(NJ, np.nan)
        # constant parts
        self._l = np.full(m, -_INF)
        self._u = np.full(m, _INF)
        self._l[self._slices["rate"]] = -s.rate_limit
        self._u[self._slices["rate"]] = s.rate_limit
        self._l[self._slices["slack"]] = 0.0
        self._u[self._slices["slack"]] = _INF if s.min_grip_soft else 0.0
        self._q = np.zeros(n)
        self._q.reshape(H, NV)[:, NJ] = s.slack_linear_weight
        self._reach = np.arange(1, H + 1)[:, None] * s.rate_limit  # (H, 1)
        self._frac = (np.arange(1, H + 1) / H)[:, None] if s.interpolate else np.ones((H, 1))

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
        s, H = self.settings, self.H
        gj = np.asarray(force.gain, float).reshape(NJ)  # gain of joint j on its finger
        down = gj * np.maximum(self.lower - q_prev, -self._reach)  # (H, 16)
        up = gj * np.minimum(self.upper - q_prev, self._reach)
        lowest = np.minimum(down, up).reshape(H, NF, 4).sum(axis=2)  # (H, 4) <= 0
        hold = np.asarray(force.hold, float)
        m = np.maximum(0.0, hold + lowest)  # smallest reachable clipped force
        target = hold - s.relax_rate * (hold - m)  # at least this much lower when over a limit
        U = np.maximum(force.finger_max, target + s.relax_margin)
        T = np.maximum(force.total_max, force.palm + target.sum(axis=1) + s.relax_margin)
        need = None
        if force.min_grip > 0:
            if s.min_grip_soft:  # the most the finger, total and joint limits allow, less a margin
                highest = np.maximum(down, up).reshape(H, NF, 4).sum(axis=2)
                most = force.palm + np.minimum(U - s.force_margin, hold + highest).sum(axis=1)
                grip = np.minimum(force.min_grip, np.minimum(most, T - s.force_margin) - s.grip_margin)
            else:  # hard: exactly F_min, whether the limits allow it or not
                grip = np.full(H, float(force.min_grip))
            value = grip - force.palm - float(hold.sum())  # on sum_i g_i^T dx_h + s_h
            if np.any(value > lowest.sum(axis=1)):  # some reachable command falls short
                need = value
        return U, T, need

    # ------------------------------------------------------------------ one tick
    def solve(self, proposal: np.ndarray, q_prev: np.ndarray, force: ForceBounds) -> QpResult:
        """Project ``proposal`` (16) given the last command ``q_prev`` (16, within limits)."""
        s, H = self.settings, self.H
        proposal = np.asarray(proposal, dtype=float)
        q_prev = np.asarray(q_prev, dtype=float)
        hold = np.asarray(force.hold, dtype=float)
        gain = np.asarray(force.gain, dtype=float)
        finger_max = np.asarray(force.finger_max, dtype=float)
        scalars = (force.palm, force.min_grip)
        if not (np.isfinite(np.concatenate((proposal, q_prev, hold, gain.ravel(), scalars))).all()
                and not np.isnan(finger_max).any() and not np.isnan(force.total_max)):
            return self.hold(q_prev, STATUS_NONFINITE, force)
        q_prev = np.minimum(np.maximum(q_prev, self.lower), self.upper)
        hold = np.maximum(hold, 0.0)
        # Cap forces so far over every limit that their exact size no longer matters (the
        # bounds then follow the reachable minimum either way): keeps OSQP's data O(limits).
        finger_max = np.minimum(finger_max, _BIG)
        total_max = min(force.total_max, _BIG)
        ceiling = np.maximum(finger_max, total_max) + np.abs(gain).sum(axis=1) * H * s.rate_limit + 1.0
        capped = ForceBounds(gain, np.minimum(hold, ceiling), min(force.palm, _BIG), finger_max, total_max,
                             min(force.min_grip, _BIG))
        U, T, need = self.bounds(q_prev, capped)
        relaxed = bool((U > finger_max).any() or (T > total_max).any())
        c = capped.hold

        # cost over dx_h = x_h - q_prev: W ||dx_h - (p_h - q_prev)||^2 (+ smoothing in P)
        step = np.minimum(np.maximum(proposal, self.lower), self.upper) - q_prev
        self._q.reshape(H, NV)[:, :NJ] = (-2.0 * self.W) * (self._frac * step)
        # bounds (slices of contiguous row groups)
        l, u, sl = self._l, self._u, self._slices
        lo, hi = self.lower - q_prev, self.upper - q_prev
        box_l, box_u = l[sl["box"]].reshape(H, NJ), u[sl["box"]].reshape(H, NJ)
        box_l[:], box_u[:] = lo, hi
        box_l[0] = np.maximum(lo, -s.rate_limit)
        box_u[0] = np.minimum(hi, s.rate_limit)
        contact = (gain != 0.0).any(axis=1)
        l[sl["finger"]] = np.tile(np.where(contact, -c, -_INF), H)
        u[sl["finger"]] = (U - s.force_margin - c).ravel()
        u[sl["total"]] = T - (s.force_margin + capped.palm + c.sum())
        l[sl["grip"]] = -_INF if need is None else need + s.force_margin
        gj = gain.reshape(NJ)
        new_gain = not (gj == self._last_gain).all()  # same gains (e.g. no contact): keep the factorisation
        if new_gain:
            self._Ax[self._gain_pos] = gj[self._gain_joint]
            self._last_gain = gj.copy()
        warm = None
        if s.shift_warm_start and H > 1 and self._last_x is not None:
            last = self._last_x.reshape(H, NV)
            shifted = np.concatenate((last[1:], last[-1:]))
            shifted[:, :NJ] -= last[0, :NJ]  # relative to the new q_prev (the last command)
            warm = shifted.ravel()
        # rho adapted to an earlier tick's problem slows this one down: back to rho0 (a KKT
        # refactorisation, so only when the last solve changed it)
        reset = s.reset_rho and self._rho_dirty
        ext = self._ext
        if ext is not None:
            ext.update_data_vec(q=self._q, l=l, u=u)
            if new_gain:
                ext.update_data_mat(P_x=None, P_i=None, A_x=self._Ax, A_i=None)
            if reset:
                ext.update_rho(self._rho0)
            if warm is not None:
                ext.warm_start(warm, None)
            ext.solve()
            info, solution = ext.info, ext.solution
            x, y = solution.x, solution.y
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
            result = solver.solve(raise_error=False)
            info, x, y = result.info, result.x, result.y
        self._rho_dirty = int(getattr(info, "rho_updates", 1)) > 0
        status = int(info.status_val)
        if status not in _ACCEPTED or x is None or not np.isfinite(x).all():
            self._restart()
            return self.hold(q_prev, status if status not in _ACCEPTED else STATUS_REJECTED, force)
        z = x.reshape(H, NV)
        dx = z[:, :NJ]
        cmd = np.minimum(np.maximum(q_prev + np.minimum(np.maximum(dx[0], box_l[0]), box_u[0]), self.lower), self.upper)
        dq = (cmd - q_prev).reshape(NF, 4)
        change = np.einsum("ij,ij->i", gain, dq)
        lin = c + change
        if (lin > U[0]).any() or lin.sum() + capped.palm > T[0]:
            self._restart()
            return self.hold(q_prev, STATUS_REJECTED, force)
        self._last_x = x.copy()
        tol = s.clamp_tolerance
        clamped = bool((y[sl["finger"]] > tol).any() or (y[sl["total"]] > tol).any()
                       or (y[sl["grip"]] < -tol).any())
        finger = np.maximum(0.0, hold + change)
        traj = q_prev + dx
        traj[0] = cmd
        return QpResult(cmd, traj, status, True, finger, float(finger.sum() + force.palm), U, T, relaxed,
                        clamped, float(max(0.0, z[0, NJ])), int(info.iter), float(info.solve_time))
