r"""The safety QP's persistent OSQP solver and its staged solve.

One ``osqp.OSQP`` object is set up once; a tick pushes ``q``, ``l``, ``u`` (and ``A``'s data when
the gains changed), resets rho where the last solve adapted it, and solves warm-started. Where
the installed ``osqp`` exposes its compiled solver object (``osqp.OSQP._solver``) the calls go
to it directly (the Python wrapper's per-call checks and result namespace are skipped); the
public methods are the fallback (``_ext`` None).

Solving, in stages (:meth:`StagedOsqp._solve_staged`): ADMM to each tolerance of
``polish_eps`` in turn, each time followed by polishing (the equality QP of the active set the
iterate points to); the first polished solution whose residuals are below ``polish_accept`` is
the exact optimum (OSQP projects the polished duals onto the normal cone, so a wrong active set
shows in the residuals) and is kept. Otherwise ADMM goes on from where it stopped, finally to
``eps_abs``/``eps_rel``; after a failed stage from a cold start with rho reset (a warm start
whose adapted rho collapsed otherwise stalls to ``max_iter``); with ``stage_rho`` > 1, rho first
moves to OSQP's estimate where that is off by more than the factor.
"""

from __future__ import annotations

import numpy as np
import osqp

STATUS_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
STATUS_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
ACCEPTED = (STATUS_SOLVED, STATUS_SOLVED_INACCURATE)
_EXT_METHODS = ("update_data_vec", "update_data_mat", "update_rho", "solve", "warm_start", "get_settings",
                "update_settings")


class StagedOsqp:
    """The solver of one fixed-sparsity QP whose vectors ``q``, ``l``, ``u`` and A's data ``Ax``
    (arrays the caller writes in place) change every tick."""

    def _setup_solver(self, P, q, A, l, u, Ax, settings) -> None:
        s = settings
        self._vec, self._Ax = (q, l, u), Ax
        self._solver = osqp.OSQP()
        options = dict(verbose=False, eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                       polishing=s.polish, warm_starting=True, rho=s.rho, scaling=s.scaling,
                       check_termination=s.check_termination, adaptive_rho_interval=s.adaptive_rho_interval)
        options.update(s.osqp_options)
        self._solver.setup(P, q, A, l, u, **options)
        self._rho0 = float(options["rho"])
        self._final = (options["eps_abs"], options["eps_rel"], options["max_iter"])
        final = min(options["eps_abs"], options["eps_rel"])
        self._stages = ([e for e in (s.polish_eps or ()) if e > final] if options["polishing"] else []) + [None]
        self._polish_accept, self._polish_max_iter, self._stage_rho = s.polish_accept, s.polish_max_iter, s.stage_rho
        self._rho_dirty = False  # the last solve adapted rho away from rho0
        ext = getattr(self._solver, "_solver", None)  # the compiled solver behind osqp.OSQP
        self._ext = ext if ext is not None and all(hasattr(ext, a) for a in _EXT_METHODS) else None
        self._osqp_settings = self._ext.get_settings() if self._ext is not None else None
        self._zeros = (np.zeros(len(q)), np.zeros(len(l)))
        if len(self._stages) > 1:
            self._set_stage(0)

    def _restart(self) -> None:
        """Forget a failed solve's iterates: restart from dx = 0 (holding the last command), zero duals."""
        self._solver.warm_start(x=self._zeros[0], y=self._zeros[1])
        self._last_x = None

    def _solve_once(self):
        """One OSQP solve from the current iterates: ``(info, x, y)``."""
        ext = self._ext
        if ext is not None:
            ext.solve()
            solution = ext.solution
            return ext.info, solution.x, solution.y
        result = self._solver.solve(raise_error=False)
        return result.info, result.x, result.y

    def _solve_staged(self, new_gain: bool, reset_rho: bool, warm):
        """Push this tick's q, l, u (and Ax where ``new_gain``), reset rho to its initial value
        where ``reset_rho``, warm start from ``warm`` (None: OSQP's last iterate) and solve in
        stages (module docstring): ``(status, x, y, iterations, OSQP's solve time)``."""
        q, l, u = self._vec
        ext = self._ext
        if ext is not None:
            ext.update_data_vec(q, l, u)
            if new_gain:
                ext.update_data_mat(P_x=None, P_i=None, A_x=self._Ax, A_i=None)
            if reset_rho:
                ext.update_rho(self._rho0)
            if warm is not None:
                ext.warm_start(warm, None)
            ext.solve()
            info, solution = ext.info, ext.solution
            x, y = solution.x, solution.y
        else:
            self._solver.update(q=q, l=l, u=u, **({"Ax": self._Ax} if new_gain else {}))
            if reset_rho:
                self._solver.update_settings(rho=self._rho0)
            if warm is not None:
                self._solver.warm_start(x=warm)
            info, x, y = self._solve_once()
        accept = self._polish_accept
        if info.status_val == STATUS_SOLVED and info.status_polish == 1 and info.prim_res <= accept \
                and info.dual_res <= accept and len(self._stages) > 1:  # the first stage's polish kept
            self._rho_dirty = info.rho_updates > 0
            return STATUS_SOLVED, x, y, info.iter, info.solve_time
        return self._later_stages(info, x, y)

    def _later_stages(self, info, x, y):
        """:meth:`_solve_staged` after a first stage that was not kept."""
        dirty = info.rho_updates > 0
        iterations, solve_time = info.iter, info.solve_time
        last = len(self._stages) - 1
        accept = self._polish_accept
        rho = float(info.rho_estimate) if dirty else self._rho0
        stage = 0
        while stage < last:
            status = info.status_val
            if status == STATUS_SOLVED and info.status_polish == 1 and info.prim_res <= accept \
                    and info.dual_res <= accept:
                break
            if status not in ACCEPTED:
                self._solver.warm_start(x=self._zeros[0], y=self._zeros[1])
                self._set_rho(self._rho0)
                rho = self._rho0
            elif self._stage_rho > 1.0:
                estimate = float(info.rho_estimate)
                if estimate > rho * self._stage_rho or estimate * self._stage_rho < rho:
                    self._set_rho(estimate)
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
        return int(info.status_val), x, y, iterations, solve_time

    def _set_rho(self, rho: float) -> None:
        if self._ext is not None:
            self._ext.update_rho(rho)
        else:
            self._solver.update_settings(rho=rho)

    def _set_stage(self, stage: int) -> None:
        """ADMM tolerance and iteration limit of ``stage`` (``_stages``; the last is the final one)."""
        eps_abs, eps_rel, max_iter = self._final
        if stage < len(self._stages) - 1:
            eps_abs = eps_rel = self._stages[stage]
            max_iter = min(self._polish_max_iter, max_iter)
        if self._ext is not None:
            st = self._osqp_settings
            st.eps_abs, st.eps_rel, st.max_iter = eps_abs, eps_rel, max_iter
            self._ext.update_settings(st)
        else:
            self._solver.update_settings(eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter)
