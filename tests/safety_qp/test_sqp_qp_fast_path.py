"""The H = 1 fast path (``SafetyQp._solve1``) gives the general path's result, field for field
and bit for bit, on the same tick sequence (soft and hard minimum grip, contact changes,
out-of-limit forces, fallbacks), and hands out arrays of its own."""

import dataclasses

import numpy as np
import pytest

from safety_qp.qp import STATUS_NONFINITE, ForceBounds, QpResult, QpSettings, SafetyQp

FIELDS = [f.name for f in dataclasses.fields(QpResult) if f.name != "solve_time"]  # solve_time: a timing


def _ticks(rng, lower, upper, count, min_grip_soft):
    q_prev = rng.uniform(lower, upper)
    gain = rng.normal(0, 20, (4, 4))
    for k in range(count):
        contact = rng.random(4) < 0.6
        if k % 3:  # gains often unchanged between ticks (the factorisation is kept then)
            gain = rng.normal(0, 20, (4, 4))
        fmax = rng.uniform(1.0, 4.0, 4)
        hold = rng.uniform(0, 1.5, 4) * fmax * contact
        if k % 17 == 0:
            hold[rng.integers(4)] = 1e9  # far over every limit
        grip = float(rng.choice([0.0, 2.0, 6.0]))
        force = ForceBounds(gain * contact[:, None], hold, rng.uniform(0, 1), fmax,
                            float(rng.choice([np.inf, rng.uniform(3, 10)])), grip)
        proposal = q_prev + rng.normal(0, 0.1, 16)
        if k % 29 == 0:
            proposal[rng.integers(16)] = np.nan
        if k % 31 == 0:
            force.finger_max[rng.integers(4)] = np.inf
        yield proposal, q_prev.copy(), force
        q_prev = np.clip(q_prev + rng.normal(0, 0.01, 16), lower - 0.01, upper + 0.01)  # at times off limits


def _same(a, b):
    for name in FIELDS:
        u, v = getattr(a, name), getattr(b, name)
        if isinstance(u, np.ndarray) or isinstance(v, np.ndarray):
            assert np.shape(u) == np.shape(v), name
            np.testing.assert_array_equal(u, v, err_msg=name)
        else:
            assert (u == v) or (u != u and v != v), (name, u, v)


@pytest.mark.parametrize("min_grip_soft", [True, False])
def test_fast_path_equals_the_general_path(joint_limits, min_grip_soft):
    lower, upper = joint_limits
    settings = QpSettings(min_grip_soft=min_grip_soft, grip_margin=0.1)
    fast, general = SafetyQp(lower, upper, settings), SafetyQp(lower, upper, dataclasses.replace(settings))
    assert fast._fast1 and fast._gain_slices is not None
    general._fast1 = False  # the general path, still on the compiled solver
    rng = np.random.default_rng(7 + min_grip_soft)
    statuses = set()
    for proposal, q_prev, force in _ticks(rng, lower, upper, 400, min_grip_soft):
        a = fast.solve(proposal, q_prev, force)
        b = general.solve(proposal, q_prev, force)
        _same(a, b)
        statuses.add(a.status)
    assert 1 in statuses and STATUS_NONFINITE in statuses
    if not min_grip_soft:
        assert 3 in statuses  # hard grip above the total: infeasible without a solve


def test_fast_path_results_own_their_arrays(joint_limits):
    lower, upper = joint_limits
    qp = SafetyQp(lower, upper)
    rng = np.random.default_rng(3)
    ticks = list(_ticks(rng, lower, upper, 40, True))
    results = [qp.solve(*t) for t in ticks]
    kept = [{n: np.array(getattr(r, n), copy=True) for n in FIELDS if isinstance(getattr(r, n), np.ndarray)}
            for r in results]
    for r, k in zip(results, kept):  # later ticks did not write into earlier results
        for n, v in k.items():
            np.testing.assert_array_equal(getattr(r, n), v)
    r = results[-1]
    buffers = [qp._l, qp._u, qp._q, qp._Ax, qp._qc, qp._pc, qp._dx, qp._ab, qp._mm]
    for n in ("command", "trajectory", "finger_force", "finger_bound", "total_bound"):
        assert not any(np.shares_memory(getattr(r, n), buf) for buf in buffers), n
    assert not np.shares_memory(r.command, r.trajectory)


def test_fast_path_result_behaves_as_a_qp_result(joint_limits):
    """The lazily made fields read, copy, pickle and replace like QpResult's own."""
    import copy
    import pickle

    lower, upper = joint_limits
    qp = SafetyQp(lower, upper)
    q0 = (lower + upper) / 2
    force = ForceBounds(np.ones((4, 4)), np.array([1.0, 0.5, 0.0, 2.5]), 0.1, np.full(4, 2.0), 5.0, 0.0)
    r = qp.solve(q0 + 0.05, q0, force)
    assert isinstance(r, QpResult) and r.ok
    assert r.finger_force.shape == (4,) and r.finger_bound.shape == (1, 4) and r.total_bound.shape == (1,)
    assert r.finger_bound[0, 3] > 2.0 and r.relaxed  # finger 3 over its limit: relaxed bound
    assert r.finger_force is r.finger_force  # made once
    for other in (copy.deepcopy(r), pickle.loads(pickle.dumps(r)), dataclasses.replace(r, ok=False)):
        for n in (n for n in FIELDS if n != "ok"):
            np.testing.assert_array_equal(getattr(other, n), getattr(r, n), err_msg=n)
    assert dataclasses.asdict(r)["total_bound"].tolist() == r.total_bound.tolist()
    r.finger_force = np.zeros(4)  # assignable, as a dataclass field
    np.testing.assert_array_equal(r.finger_force, 0.0)
