"""Step 4b (force rise limit) and step 5b (free fingers slowed while the hand presses) of
safety_qp.filter, with the real force model and the real OSQP solve."""
import numpy as np
import pytest

from safety_qp.filter import SafetyCore

from conftest import press, taxels_on
from plant.allegro_figures import REVOLUTE_JOINTS

LIGHT_SOFT = np.array([1.0, 0, 0, 1, 1, 0])  # finger limit 2 N, total 4 N
PERIOD = 0.01


def _pinch_state(layout, per_taxel=0.1):
    """The index tip pressing 5 x ``per_taxel`` N at rest, its command at the servo equilibrium."""
    q = np.clip(np.zeros(16), [j.lower for j in REVOLUTE_JOINTS], [j.upper for j in REVOLUTE_JOINTS])
    q[1:4] = (0.6, 0.5, 0.4)
    return q, np.concatenate([q, np.zeros(16)]), press(layout, {k: per_taxel for k in taxels_on(layout, "link_3_tip", 5)})


def _closing(core, q, tactile, amount=0.3):
    """A proposal that closes the index hard along its force gain."""
    g = core.force_model.linearise(q, tactile, 1200.0).gain[0]
    proposal = q.copy()
    proposal[0:4] += amount * np.sign(g)
    return proposal


@pytest.mark.parametrize("rise_time", [0.2, 0.5])
def test_a_pressing_finger_gains_at_most_its_limit_times_period_over_rise_time_a_tick(layout, limits, kinematics,
                                                                                     rise_time):
    core = SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=rise_time)
    free = SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=0.0)
    q, state, tactile = _pinch_state(layout)
    proposal = _closing(core, q, tactile)
    ramped, unlimited = core.step(proposal, state, tactile, LIGHT_SOFT, q), free.step(proposal, state, tactile, LIGHT_SOFT, q)
    now = ramped.forces.force[0] + core.servo_lag_force(ramped.forces, q, q)[0]
    step = 2.0 * PERIOD / rise_time  # the light-soft row: finger_max 2 N
    assert not ramped.fallback and ramped.clamped
    assert ramped.qp.finger_force[0] <= now + step + 1e-6
    assert ramped.qp.finger_force[0] == pytest.approx(now + step, abs=2e-3)  # the ramp, not less
    assert unlimited.qp.finger_force[0] > now + 2 * step  # without it the finger jumps further
    assert np.all(ramped.command >= core.lower) and np.all(ramped.command <= core.upper)


def test_the_rise_limit_never_blocks_opening_or_holding(layout, limits, kinematics):
    core = SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=0.2)
    q, state, tactile = _pinch_state(layout)
    hold = core.step(q, state, tactile, LIGHT_SOFT, q)
    np.testing.assert_allclose(hold.command, q, atol=1e-6)
    opening = 2 * q - _closing(core, q, tactile, 0.01)  # 10 mrad out of the object
    tick = core.step(opening, state, tactile, LIGHT_SOFT, q)
    free = SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=0.0)
    np.testing.assert_allclose(tick.command, free.step(opening, state, tactile, LIGHT_SOFT, q).command, atol=1e-6)
    assert not tick.clamped
    assert tick.qp.finger_force[0] < tick.forces.force[0]


def test_over_the_limit_the_force_still_falls(layout, limits, kinematics):
    core = SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=0.2)
    q, state, tactile = _pinch_state(layout, per_taxel=0.6)  # 3 N on the index, limit 2 N
    tick = core.step(_closing(core, q, tactile), state, tactile, LIGHT_SOFT, q)
    assert not tick.fallback and tick.qp.finger_force[0] < tick.forces.force[0]


def test_rise_bounds_follow_the_formula(layout, limits, kinematics):
    core = SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=0.1)
    finger, total = core.rise_bounds(np.array([2.0, 2.0, 2.0, 2.0]), 4.0, np.array([0.5, 1.95, 0.0, 0.0]), 0.3)
    np.testing.assert_allclose(finger, [0.7, 2.0, 0.2, 0.2])  # +10 % of the limit per tick, capped
    assert total == pytest.approx(min(4.0, 0.3 + 2.45 + 0.4))
    with pytest.raises(ValueError, match="force_rise_time"):
        SafetyCore(layout, limits, kinematics=kinematics, force_rise_time=-1.0)


def test_free_fingers_are_slowed_only_while_the_hand_presses(layout, plain_limits, kinematics):
    core = SafetyCore(layout, plain_limits, kinematics=kinematics, free_finger_speed=0.5, free_finger_engage=0.5)
    rate = core.qp.settings.rate_limit
    q, state, light = _pinch_state(layout, per_taxel=0.1)  # 0.5 N: under half the 4 N total
    _, _, firm = _pinch_state(layout, per_taxel=0.44)  # 2.2 N: over half
    proposal = q.copy()
    proposal[12:16] += 0.5  # the thumb (read by no taxel) asked to move far
    loose = core.step(proposal, state, light, LIGHT_SOFT, q)
    np.testing.assert_allclose(loose.command[12:16] - q[12:16], rate, atol=1e-6)  # full rate
    pressing = core.step(proposal, state, firm, LIGHT_SOFT, q)
    np.testing.assert_allclose(pressing.command[12:16] - q[12:16], 0.5 * PERIOD, atol=1e-6)  # 0.5 rad/s
    assert pressing.clamped and not pressing.fallback
    with pytest.raises(ValueError, match="free_finger_speed"):
        SafetyCore(layout, plain_limits, kinematics=kinematics, free_finger_speed=0.0)


@pytest.mark.parametrize("horizon", [1, 3])
def test_per_joint_rates_bound_the_applied_step(joint_limits, horizon):
    from safety_qp.qp import ForceBounds, QpSettings, SafetyQp

    lower, upper = joint_limits
    qp = SafetyQp(lower, upper, QpSettings(horizon=horizon, rate_limit=0.07))
    q = (lower + upper) / 2
    rates = np.full(16, 0.07)
    rates[4:8] = 0.02
    qp.set_joint_rates(rates)
    result = qp.solve(np.full(16, 1e6), q, ForceBounds(gain=np.zeros((4, 4)), hold=np.zeros(4)))
    assert result.ok
    step = result.command - q
    np.testing.assert_allclose(step[4:8], 0.02, atol=1e-6)  # the slowed finger
    assert np.all(step <= rates + 1e-9) and step[0:4].max() > 0.05  # the others up to 0.07
    qp.set_joint_rates(None)
    again = qp.solve(np.full(16, 1e6), q, ForceBounds(gain=np.zeros((4, 4)), hold=np.zeros(4)))
    assert (again.command - q)[4:8].min() > 0.05
    with pytest.raises(ValueError, match="joint rates"):
        qp.set_joint_rates(np.full(16, 0.1))  # above rate_limit


def test_a_finger_in_contact_moves_at_the_contact_speed(layout, plain_limits, kinematics):
    core = SafetyCore(layout, plain_limits, kinematics=kinematics, max_joint_speed=7.0, contact_finger_speed=2.0)
    q, state, tactile = _pinch_state(layout, per_taxel=0.35)  # the index presses 1.75 N
    opening = q.copy()
    opening[1:4] -= 0.5  # open the index far (no force limit in the way) ...
    opening[5:8] += 0.5  # ... and close the free middle finger
    tick = core.step(opening, state, tactile, LIGHT_SOFT, q)
    assert not tick.fallback
    np.testing.assert_allclose(tick.command[1:4] - q[1:4], -0.02, atol=1e-6)  # 2 rad/s x 10 ms
    np.testing.assert_allclose(tick.command[5:8] - q[5:8], 0.07, atol=1e-6)  # 7 rad/s x 10 ms
    with pytest.raises(ValueError, match="contact_finger_speed"):
        SafetyCore(layout, plain_limits, kinematics=kinematics, contact_finger_speed=0.0)


def test_the_free_finger_rate_ramps_down_between_ramp_and_engage(layout, limits, plain_limits, kinematics):
    core = SafetyCore(layout, plain_limits, kinematics=kinematics, free_finger_speed=1.0, free_finger_engage=0.5,
                      free_finger_ramp=0.25)
    row = plain_limits.for_labels(LIGHT_SOFT)  # total 4 N: full rate to 1 N, 1 rad/s from 2 N
    r, slow = core.qp.settings.rate_limit, 1.0 * PERIOD
    assert core.free_finger_step_at(0.0, row) == r and core.free_finger_step_at(0.99, row) == r
    assert core.free_finger_step_at(1.5, row) == pytest.approx((r + slow) / 2)  # linear in between
    assert core.free_finger_step_at(2.0, row) == pytest.approx(slow)
    assert core.free_finger_step_at(3.9, row) == pytest.approx(slow)
    cliff = SafetyCore(layout, plain_limits, kinematics=kinematics, free_finger_speed=1.0, free_finger_engage=0.5)
    assert cliff.free_finger_step_at(1.99, row) == r  # no ramp: engage is a step
    soft = limits.for_labels(LIGHT_SOFT)  # the shipped soft rows: their own rules
    assert (soft.free_finger_speed, soft.free_finger_ramp) == (0.05, 0.35)
    assert core.free_finger_step_at(2.0, soft) == pytest.approx(0.05 * PERIOD)
    assert core.free_finger_step_at(1.4, soft) == r  # below 0.35 x 4 N
    with pytest.raises(ValueError, match="free_finger_ramp"):
        SafetyCore(layout, plain_limits, kinematics=kinematics, free_finger_engage=0.5, free_finger_ramp=0.6)


def test_a_soft_row_slows_a_free_finger_to_its_own_speed(layout, limits, kinematics):
    core = SafetyCore(layout, limits, kinematics=kinematics)  # the filter's 1 rad/s; the row's 0.05
    q, state, firm = _pinch_state(layout, per_taxel=0.44)  # 2.2 N: over half the 4 N total
    proposal = q.copy()
    proposal[12:16] += 0.5  # the thumb (read by no taxel) asked to move far
    tick = core.step(proposal, state, firm, LIGHT_SOFT, q)
    np.testing.assert_allclose(tick.command[12:16] - q[12:16], 0.05 * PERIOD, atol=1e-9)
    hard = core.step(proposal, state, firm, np.array([1.0, 0, 1, 0, 1, 0]), q)  # light-hard: 10 N, 2.2 N < 5 N
    np.testing.assert_allclose(hard.command[12:16] - q[12:16], core.qp.settings.rate_limit, atol=1e-6)
