"""The OSQP filter against Clarabel on 1,000 random instances (an independent assembly of the
same QP, in absolute joint targets), and the relaxed bounds against their definition."""

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from safety_qp.qp import ForceBounds, QpSettings, SafetyQp

TOL = 1e-4


def expected_bounds(settings, lower, upper, q_prev, f):
    """U (H,4), T (H,), grip G (H,) straight from the definitions in safety_qp.qp's docstring."""
    H, r, a, d = settings.horizon, settings.rate_limit, settings.relax_rate, settings.relax_margin
    U = np.zeros((H, 4))
    T = np.zeros(H)
    G = np.zeros(H)
    for h in range(H):
        reach = (h + 1) * r
        targets, most = [], f.palm
        for i in range(4):
            m = M = f.hold[i]
            for k in range(4):
                j = 4 * i + k
                lo, hi = max(lower[j] - q_prev[j], -reach), min(upper[j] - q_prev[j], reach)
                m += min(f.gain[i, k] * lo, f.gain[i, k] * hi)
                M += max(f.gain[i, k] * lo, f.gain[i, k] * hi)
            target = f.hold[i] - a * (f.hold[i] - max(0.0, m))
            U[h, i] = max(f.finger_max[i], target + d)
            targets.append(target)
            most += min(U[h, i] - settings.force_margin, M)
        T[h] = max(f.total_max, f.palm + sum(targets) + d)
        G[h] = min(f.min_grip, min(most, T[h] - settings.force_margin) - settings.grip_margin)
    return U, T, G


def reference(settings, lower, upper, proposal, q_prev, f, U, T, G):
    """Solve the QP with Clarabel, variables z = [x_0 .. x_{H-1}, s_0 .. s_{H-1}]."""
    H, n = settings.horizon, 17 * settings.horizon
    X = lambda h: slice(16 * h, 16 * h + 16)  # noqa: E731
    S = lambda h: 16 * H + h  # noqa: E731
    target = np.clip(proposal, lower, upper)
    P = np.zeros((n, n))
    q = np.zeros(n)
    w, wd = settings.track_weight, settings.smooth_weight
    for h in range(H):
        p = q_prev + (h + 1) / H * (target - q_prev) if settings.interpolate else target
        # w ||x_h - p||^2
        P[X(h), X(h)] += 2 * w * np.eye(16)
        q[X(h)] += -2 * w * p
        # wd ||x_h - x_{h-1}||^2
        P[X(h), X(h)] += 2 * wd * np.eye(16)
        if h == 0:
            q[X(h)] += -2 * wd * q_prev
        else:
            P[X(h - 1), X(h - 1)] += 2 * wd * np.eye(16)
            P[X(h), X(h - 1)] += -2 * wd * np.eye(16)
            P[X(h - 1), X(h)] += -2 * wd * np.eye(16)
        P[S(h), S(h)] = 2 * settings.slack_weight
        q[S(h)] = settings.slack_linear_weight
    rows, rhs = [], []  # G z <= b

    def leq(coef, bound):
        rows.append(coef)
        rhs.append(bound)

    m = settings.force_margin
    for h in range(H):
        for j in range(16):
            e = np.zeros(n)
            e[X(h).start + j] = 1
            leq(e, upper[j])
            leq(-e, -lower[j])
            d = e.copy()
            if h > 0:
                d[X(h - 1).start + j] = -1
                leq(d, settings.rate_limit)
                leq(-d, settings.rate_limit)
            else:
                leq(e, q_prev[j] + settings.rate_limit)
                leq(-e, -(q_prev[j] - settings.rate_limit))
        total = np.zeros(n)
        const = f.palm
        for i in range(4):
            g = np.zeros(n)
            g[X(h).start + 4 * i:X(h).start + 4 * i + 4] = f.gain[i]
            c = f.hold[i] - f.gain[i] @ q_prev[4 * i:4 * i + 4]  # F_i = c + g x
            leq(g, U[h, i] - m - c)
            if np.any(f.gain[i] != 0):
                leq(-g, c)  # F_i >= 0
            total += g
            const += c
        leq(total, T[h] - m - const)
        if f.min_grip > 0:
            grip = -total.copy()
            grip[S(h)] = -1
            leq(grip, -(G[h] + m - const))  # F_palm + sum F_i + s >= G_h (+ margin)
        e = np.zeros(n)
        e[S(h)] = -1
        leq(e, 0.0)
        if not settings.min_grip_soft:
            leq(-e, 0.0)
    A = sp.csc_matrix(np.array(rows))
    opts = clarabel.DefaultSettings()
    opts.verbose = False
    opts.tol_gap_abs = opts.tol_gap_rel = opts.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(P)).tocsc(), q, A, np.array(rhs),
                                    [clarabel.NonnegativeConeT(len(rhs))], opts)
    solution = solver.solve()
    assert str(solution.status) == "Solved", solution.status
    z = np.array(solution.x)
    return z[:16 * H].reshape(H, 16)


def random_instance(rng, lower, upper, q_prev):
    contact = rng.random(4) < 0.7
    gain = rng.normal(0.0, 20.0, (4, 4)) * contact[:, None]
    finger_max = rng.uniform(1.0, 4.0, 4)
    total_max = rng.uniform(3.0, 10.0)
    hold = rng.uniform(0.0, 1.3, 4) * finger_max * contact  # some over the finger limit
    palm = rng.choice([0.0, rng.uniform(0.0, 2.0)])
    min_grip = rng.choice([0.0, rng.uniform(0.5, 1.2) * total_max])  # sometimes above the max
    f = ForceBounds(gain, hold, palm, finger_max, total_max, min_grip)
    kind = rng.integers(3)
    if kind == 0:
        proposal = q_prev + rng.normal(0.0, 0.02, 16)  # small step: rate limit inactive
    elif kind == 1:
        proposal = q_prev + rng.normal(0.0, 0.2, 16)
    else:
        proposal = rng.uniform(lower - 0.5, upper + 0.5)  # outside the joint limits too
    return proposal, f


@pytest.mark.parametrize("horizon, count, seed", [(1, 500, 0), (4, 250, 1), (10, 250, 2)])
def test_matches_clarabel(joint_limits, horizon, count, seed):
    lower, upper = joint_limits
    settings = QpSettings(horizon=horizon, rate_limit=0.03)
    qp = SafetyQp(lower, upper, settings)  # one persistent, warm-started problem
    rng = np.random.default_rng(seed)
    q_prev = rng.uniform(lower, upper)
    worst, solved, relaxed = 0.0, 0, 0
    for _ in range(count):
        if rng.random() < 0.2:
            q_prev = rng.uniform(lower, upper)  # jump: a cold problem for the warm start
        proposal, f = random_instance(rng, lower, upper, q_prev)
        result = qp.solve(proposal, q_prev, f)
        assert result.ok, result.status
        solved += 1
        U, T, G = expected_bounds(settings, lower, upper, q_prev, f)
        np.testing.assert_allclose(result.finger_bound, U, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(result.total_bound, T, rtol=1e-12, atol=1e-12)
        relaxed += result.relaxed
        x = reference(settings, lower, upper, proposal, q_prev, f, U, T, G)
        worst = max(worst, float(np.max(np.abs(result.trajectory - x))))
        assert np.max(np.abs(result.trajectory - x)) < TOL
        q_prev = result.command
    assert solved == count and relaxed > 0
    print(f"H={horizon}: worst |x_osqp - x_clarabel| = {worst:.2e} over {count} instances, {relaxed} relaxed")
