"""Fallback: infeasible problems, iteration limits and non-finite inputs hold the last safe
command, are reported, and the next good tick solves again."""

import dataclasses

import numpy as np
import pytest
from conftest import press, taxels_on

from safety_qp.filter import SafetyCore
from safety_qp.limits import LimitsTable, load_limits
from safety_qp.qp import STATUS_NONFINITE, ForceBounds, QpSettings, SafetyQp

Q0 = np.array([0.1, 0.6, 0.6, 0.4] * 3 + [0.9, 0.5, 0.5, 0.5])
PRIMAL_INFEASIBLE, MAX_ITER = 3, 7


def contact_bounds(min_grip=0.0, total_max=6.0):
    gain = np.zeros((4, 4))
    gain[0] = [0.0, 25.0, 12.0, 4.0]
    gain[3] = [0.0, 5.0, 20.0, 8.0]
    return ForceBounds(gain, np.array([1.5, 0.0, 0.0, 1.5]), 0.0, np.full(4, 3.0), total_max, min_grip)


def test_hard_min_grip_above_max_total_is_infeasible_and_holds(joint_limits):
    lower, upper = joint_limits
    qp = SafetyQp(lower, upper, QpSettings(min_grip_soft=False))
    result = qp.solve(Q0 + 0.1, Q0, contact_bounds(min_grip=8.0, total_max=4.0))
    assert result.status == PRIMAL_INFEASIBLE and not result.ok
    np.testing.assert_array_equal(result.command, Q0)  # the last safe command
    np.testing.assert_allclose(result.finger_force, [1.5, 0, 0, 1.5])  # = now: no force increase
    good = qp.solve(Q0 + 0.1, Q0, contact_bounds())  # the next feasible tick solves again
    assert good.ok and good.status == 1


def test_soft_min_grip_above_max_total_solves_within_the_total(joint_limits):
    lower, upper = joint_limits
    qp = SafetyQp(lower, upper)
    result = qp.solve(Q0, Q0, contact_bounds(min_grip=8.0, total_max=4.0))
    assert result.ok and result.total_force <= 4.0 and result.total_force > 3.8


def test_iteration_limit_falls_back(joint_limits):
    lower, upper = joint_limits
    qp = SafetyQp(lower, upper, QpSettings(max_iter=5, check_termination=1, polish=False))
    result = qp.solve(Q0 + 0.3, Q0, contact_bounds(min_grip=3.5))
    assert result.status == MAX_ITER and not result.ok
    np.testing.assert_array_equal(result.command, Q0)


@pytest.mark.parametrize("field, value", [("proposal", np.nan), ("proposal", np.inf), ("q_prev", np.nan),
                                          ("hold", np.nan), ("gain", np.inf)])
def test_non_finite_inputs_hold(joint_limits, field, value):
    lower, upper = joint_limits
    qp = SafetyQp(lower, upper)
    proposal, q_prev, bounds = Q0 + 0.1, Q0.copy(), contact_bounds()
    if field == "proposal":
        proposal[3] = value
    elif field == "q_prev":
        q_prev[3] = value
    elif field == "hold":
        bounds.hold[0] = value
    else:
        bounds.gain[0, 1] = value
    result = qp.solve(proposal, q_prev, bounds)
    assert result.status == STATUS_NONFINITE and not result.ok
    assert np.all(np.isfinite(result.command))
    assert np.all(result.command >= lower) and np.all(result.command <= upper)
    if field != "q_prev":
        np.testing.assert_array_equal(result.command, Q0)


def test_core_reports_infeasible_tick_and_recovers(layout, kinematics):
    table = load_limits()
    heavy = "heavy-hard-slippery"
    bad = dataclasses.replace(table.classes[heavy], min_grip=9.0, total_max=4.0)  # not loadable: built here
    limits = LimitsTable(classes={**table.classes, heavy: bad}, taxel_max=3.0)
    core = SafetyCore(layout, limits, kinematics=kinematics,
                      qp_settings=QpSettings(min_grip_soft=False))
    pad = [k for k in taxels_on(layout, "link_3_tip") if layout.normals[k][0] > 0.8][:4]
    tactile = press(layout, {k: 1.2 for k in pad})  # 4.8 N: the min grip engages
    labels = np.array([0.0, 1.0, 1.0, 0.0, 0.0, 1.0])
    state = np.concatenate([Q0, np.zeros(16)])
    tick = core.step(Q0 + 0.2, state, tactile, labels, Q0)
    assert tick.fallback and tick.status == PRIMAL_INFEASIBLE
    np.testing.assert_array_equal(tick.command, Q0)
    light = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
    tick = core.step(Q0 + 0.2, state, tactile, light, Q0)
    assert not tick.fallback and tick.status == 1
