"""The QP's fast path (OSQP's compiled solver called directly, rho reset only after it adapted)
gives the same commands as the public osqp.OSQP methods with a reset every tick."""
import dataclasses

import numpy as np

from safety_qp.qp import ForceBounds, QpSettings, SafetyQp


def _instances(rng, lower, upper, ticks):
    q_prev = rng.uniform(lower, upper)
    for _ in range(ticks):
        contact = rng.random(4) < 0.7
        fmax = rng.uniform(1.0, 4.0, 4)
        force = ForceBounds(rng.normal(0, 20, (4, 4)) * contact[:, None], rng.uniform(0, 1.3, 4) * fmax * contact,
                            rng.uniform(0, 1), fmax, rng.uniform(3, 10), float(rng.choice([0.0, 2.0])))
        yield q_prev + rng.normal(0, 0.1, 16), q_prev, force
        q_prev = np.clip(q_prev + rng.normal(0, 0.01, 16), lower, upper)


def test_fast_path_matches_the_public_interface(joint_limits):
    lower, upper = joint_limits
    for horizon in (1, 4):
        settings = QpSettings(horizon=horizon)
        fast = SafetyQp(lower, upper, settings)
        assert fast._ext is not None  # the installed osqp exposes its compiled solver
        slow = SafetyQp(lower, upper, dataclasses.replace(settings))
        slow._ext = None  # public methods
        rng = np.random.default_rng(horizon)
        for proposal, q_prev, force in _instances(rng, lower, upper, 150):
            slow._rho_dirty = True  # reset rho every tick, as before
            a, b = fast.solve(proposal, q_prev, force), slow.solve(proposal, q_prev, force)
            assert a.ok == b.ok and a.status == b.status
            np.testing.assert_allclose(a.command, b.command, atol=1e-9)
            assert a.iterations == b.iterations


def test_staged_tolerances_give_the_tight_solution(joint_limits):
    """ADMM to 1e-3 and 1e-4 with polishing first (the default) ends where a single tight
    solve does: a polished solution is only kept when its residuals show it exact."""
    lower, upper = joint_limits
    for horizon in (1, 4):
        staged = SafetyQp(lower, upper, QpSettings(horizon=horizon))
        assert len(staged._stages) == 3
        tight = SafetyQp(lower, upper, QpSettings(horizon=horizon, polish_eps=(), eps_abs=1e-8, eps_rel=1e-8,
                                                  max_iter=100_000))
        assert len(tight._stages) == 1
        rng = np.random.default_rng(10 + horizon)
        worst = 0.0
        for proposal, q_prev, force in _instances(rng, lower, upper, 150):
            a, b = staged.solve(proposal, q_prev, force), tight.solve(proposal, q_prev, force)
            assert a.ok and b.ok, (a.status, b.status)
            worst = max(worst, float(np.max(np.abs(a.trajectory - b.trajectory))))
        assert worst < 1e-6, worst
