"""The QP's force rows follow the force Jacobian's pattern (safety_qp.qp_rows.ForceRows): the
shipped per-finger blocks written as a full (4, 16) Jacobian give the same commands, a coupled
Jacobian keeps its predicted forces within the bounds, and the per-finger ranges are the
extremes over the box."""

import itertools

import numpy as np
from test_sqp_hot_path import _instances as _ticks  # the same random ticks

from safety_qp.force_model import FORCE_JOINTS
from safety_qp.qp import ForceBounds, QpSettings, SafetyQp
from safety_qp.qp_rows import ForceRows

FULL = np.tile(np.arange(16), (4, 1))  # every finger's force on all 16 joints


def _as_full(gain):
    """A (4, 4) per-finger gain as the (4, 16) Jacobian with zeros off the finger's joints."""
    full = np.zeros((4, 16))
    for i in range(4):
        full[i, FORCE_JOINTS[i]] = gain[i]
    return full


def test_block_gains_as_a_full_jacobian_give_the_same_commands(joint_limits):
    lower, upper = joint_limits
    for horizon in (1, 3):
        settings = QpSettings(horizon=horizon)
        blocks, full = SafetyQp(lower, upper, settings), SafetyQp(lower, upper, settings, force_joints=FULL)
        assert not full._fast1  # shared joints: the gains go in by index
        for proposal, q_prev, force in _ticks(np.random.default_rng(horizon), lower, upper, 60):
            a = blocks.solve(proposal, q_prev, force)
            wide = ForceBounds(_as_full(force.gain), force.hold, force.palm, force.finger_max, force.total_max,
                               force.min_grip)
            b = full.solve(proposal, q_prev, wide)
            assert a.ok == b.ok and a.status == b.status
            np.testing.assert_allclose(b.command, a.command, atol=1e-6)
            np.testing.assert_allclose(b.finger_bound, a.finger_bound, rtol=1e-12, atol=1e-12)


def test_coupled_forces_stay_within_their_bounds(joint_limits):
    lower, upper = joint_limits
    qp = SafetyQp(lower, upper, QpSettings(), force_joints=FULL)
    rng = np.random.default_rng(5)
    solved = 0
    for proposal, q_prev, force in _ticks(rng, lower, upper, 150):
        gain = _as_full(force.gain) + rng.normal(0, 3, (4, 16)) * (force.hold > 0)[:, None]  # coupling
        coupled = ForceBounds(gain, force.hold, force.palm, force.finger_max, force.total_max, force.min_grip)
        result = qp.solve(proposal, q_prev, coupled)
        if not result.ok:
            np.testing.assert_array_equal(result.command, q_prev)
            continue
        solved += 1
        predicted = force.hold + gain @ (result.command - q_prev)
        assert np.all(predicted <= result.finger_bound[0] + 1e-9)
        assert force.palm + predicted.sum() <= result.total_bound[0] + 1e-9
        np.testing.assert_allclose(result.finger_force, np.maximum(predicted, 0.0), atol=1e-12)
    assert solved > 100


def test_ranges_are_the_extremes_over_the_box():
    rng = np.random.default_rng(2)
    joints = np.array([[0, 1, 5], [4, 5, 6], [8, 9, 10], [12, 13, 0]])  # finger 0 and 3 share joint 0
    rows = ForceRows(joints)
    g = rng.normal(0, 10, rows.size)
    down, up = -rng.uniform(0, 0.1, (2, 16)), rng.uniform(0, 0.1, (2, 16))
    low, high = rows.ranges(g, down, up, np.empty((4, 2, rows.size)), True)
    for h in range(2):
        for i in range(4):
            ends = [sum(g[3 * i + k] * (down[h] if pick[k] else up[h])[joints[i, k]] for k in range(3))
                    for pick in itertools.product((0, 1), repeat=3)]
            assert np.isclose(low[h][i], min(ends)) and np.isclose(high[h][i], max(ends))
    dx = rng.normal(0, 0.05, 16)
    np.testing.assert_allclose(rows.change(g, dx.copy()), [g[3 * i:3 * i + 3] @ dx[joints[i]] for i in range(4)])
    total = rows.values(g)[rows.size:]  # the total row's coefficients: the gains on each joint summed
    expected = np.zeros(16)
    np.add.at(expected, joints.ravel(), g)
    np.testing.assert_allclose(total, expected[rows.total_joints])
