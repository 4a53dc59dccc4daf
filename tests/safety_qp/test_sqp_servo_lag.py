"""The servo-lag term of the hold prediction: force still to come while a finger closes in."""
import numpy as np
import pytest

from safety_qp.filter import SafetyCore

from conftest import press, taxels_on


@pytest.fixture(scope="module")
def core(layout, limits, kinematics):
    return SafetyCore(layout, limits, kinematics=kinematics)


def _pinch(layout, per_taxel=0.4):
    return press(layout, {k: per_taxel for k in taxels_on(layout, "link_3_tip", 5)})  # 5 taxels of the index tip


def test_no_lag_at_the_servo_equilibrium_and_the_remaining_error_when_closing_in(layout, core):
    q = np.zeros(16)
    q[1:4] = (0.6, 0.5, 0.4)
    forces = core.force_model.linearise(q, _pinch(layout), 1200.0)
    assert forces.in_contact[0] and not forces.in_contact[1:].any()
    a = forces.gain[0] / forces.k_eff[0]
    rest = q.copy()
    rest[0:4] += a * forces.force[0] / core.force_model.kp[0:4]  # K_p (q_cmd - q) = a F
    np.testing.assert_allclose(core.servo_lag_force(forces, q, rest), 0.0, atol=1e-12)
    ahead = rest.copy()
    ahead[1:4] += 0.01  # commanded 10 mrad further into the object than the hand has got
    lag = core.servo_lag_force(forces, q, ahead)
    assert lag[0] == pytest.approx(forces.gain[0] @ (ahead - rest)[0:4]) and lag[0] > 0.05
    assert not lag[1:].any()
    behind = rest.copy()
    behind[1:4] -= 0.01  # the hand is past its command (opening): never predicted below now
    assert core.servo_lag_force(forces, q, behind)[0] == 0.0


def test_the_filter_holds_back_a_finger_that_would_still_press_past_its_limit(layout, limits, kinematics):
    q = np.zeros(16)
    q[1:4] = (0.6, 0.5, 0.4)
    tactile = _pinch(layout, 0.24)  # 1.2 N
    labels = np.array([1.0, 0, 0, 1, 1, 0])  # light, soft, non-slippery: finger limit 2 N, total 4 N
    with_lag = SafetyCore(layout, limits, kinematics=kinematics)
    without = SafetyCore(layout, limits, kinematics=kinematics, servo_lag=False)
    forces = with_lag.force_model.linearise(q, tactile, limits.row("light-soft-non_slippery").contact_stiffness)
    a = forces.gain[0] / forces.k_eff[0]
    last = q.copy()
    closing = np.sign(a) * 1.5 / (forces.k_eff[0] * np.abs(a).sum())  # 1.5 N of servo error still to come
    last[0:4] += a * forces.force[0] / with_lag.force_model.kp[0:4] + closing
    proposal = last.copy()
    proposal[1:4] += 0.05  # the policy asks for more
    lagged = with_lag.step(proposal, np.concatenate([q, np.zeros(16)]), tactile, labels, last)
    plain = without.step(proposal, np.concatenate([q, np.zeros(16)]), tactile, labels, last)
    assert not lagged.fallback and not plain.fallback
    # the force each command settles at, the lag counted
    lag = with_lag.servo_lag_force(forces, q, last)[0]
    settled = lambda cmd: forces.force[0] + lag + forces.gain[0] @ (cmd - last)[0:4]  # noqa: E731
    assert forces.force[0] < 2.0 < forces.force[0] + lag  # under the 2 N limit now, over it once settled
    assert settled(lagged.command) < forces.force[0] + lag - 1e-3  # it backs off (relaxed bound) ...
    assert settled(plain.command) > settled(lagged.command) + 0.05  # ... where the plain one presses on
