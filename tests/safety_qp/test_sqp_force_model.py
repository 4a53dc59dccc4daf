"""Force model: the aggregated normal-motion row against finite differences, series stiffness,
signs (flexing a finger presses its pads harder), and the per-finger bookkeeping."""

import numpy as np
import pytest
from conftest import press, taxels_on

from safety_qp.force_model import ForceModel

Q_CURLED = np.array([0.1, 0.6, 0.6, 0.4] * 3 + [0.9, 0.5, 0.5, 0.5])


@pytest.fixture(scope="module")
def model(layout, kinematics):
    return ForceModel(layout, kinematics, kp=3.0)


def _normal_motion_fd(layout, kinematics, q, taxels, weights, joint, h=1e-6):
    """sum_k w_k n_k . dp_k/dq_joint by central differences of the taxel positions."""
    def positions(qq):
        kinematics.set_positions(qq)
        return np.vstack([kinematics.points_in_root(layout.bodies[k], layout.positions[k]) for k in taxels])

    kinematics.set_positions(q)
    normals = np.array([kinematics.body_jacobian(layout.bodies[k])[1] @ layout.normals[k] for k in taxels])
    dq = np.zeros(16)
    dq[joint] = h
    d = (positions(q + dq) - positions(q - dq)) / (2 * h)
    return float(np.sum(weights * np.einsum("kc,kc->k", normals, d)))


@pytest.mark.parametrize("finger, bodies", [(0, ("link_3_tip", "link_2")), (3, ("link_15_tip", "link_14")),
                                            (2, ("link_9",))])
def test_gain_matches_finite_differences_and_series_stiffness(layout, kinematics, model, finger, bodies):
    taxels = np.concatenate([taxels_on(layout, b)[[3, 5, 9]] for b in bodies])
    forces = np.linspace(0.2, 0.7, len(taxels))
    lin = model.linearise(Q_CURLED, press(layout, dict(zip(taxels, forces))), contact_stiffness=2000.0)
    w = forces / forces.sum()
    a = np.array([_normal_motion_fd(layout, kinematics, Q_CURLED, taxels, w, 4 * finger + j) for j in range(4)])
    k_servo = 3.0 / np.sum(a * a)  # 1 / (a^T Kp^-1 a)
    k_eff = 1.0 / (1.0 / 2000.0 + 1.0 / k_servo)
    np.testing.assert_allclose(lin.gain[finger], k_eff * a, rtol=1e-6, atol=1e-8)
    assert lin.k_servo[finger] == pytest.approx(k_servo, rel=1e-6)
    assert lin.k_eff[finger] == pytest.approx(k_eff, rel=1e-6)
    assert lin.force[finger] == pytest.approx(forces.sum())
    assert lin.share[finger] == pytest.approx(forces.max() / forces.sum())
    others = [i for i in range(4) if i != finger]
    assert np.all(lin.gain[others] == 0) and np.all(lin.force[others] == 0)
    assert lin.in_contact.tolist() == [i == finger for i in range(4)]


def test_flexion_presses_the_pads(layout, model):
    for finger, tip in enumerate(("link_3_tip", "link_7_tip", "link_11_tip")):
        pad = [k for k in taxels_on(layout, tip) if layout.normals[k][0] > 0.8]  # taxels facing +x
        lin = model.linearise(Q_CURLED, press(layout, {k: 0.3 for k in pad}), 1e4)
        assert np.all(lin.gain[finger, 1:] > 0), lin.gain[finger]  # flexing joints 1-3 presses harder


def test_stiffness_in_series_and_gain_scaling(layout, model):
    tactile = press(layout, {k: 0.5 for k in taxels_on(layout, "link_7_tip", 6)})
    soft = model.linearise(Q_CURLED, tactile, 100.0)
    hard = model.linearise(Q_CURLED, tactile, 1e9)
    assert soft.k_eff[1] < 100.0 < hard.k_eff[1] <= hard.k_servo[1] * (1 + 1e-6)
    assert hard.k_eff[1] == pytest.approx(hard.k_servo[1], rel=1e-5)  # rigid object: servo only
    stiff = ForceModel(layout, model.kinematics, kp=30.0).linearise(Q_CURLED, tactile, 1e9)
    assert stiff.k_servo[1] == pytest.approx(10 * hard.k_servo[1], rel=1e-9)  # k_servo ~ Kp


def test_palm_threshold_negative_and_prediction_clip(layout, model):
    palm = taxels_on(layout, "palm_link", 4)
    tip = taxels_on(layout, "link_3_tip")
    tactile = press(layout, {palm[0]: 1.0, palm[1]: 0.5, tip[8]: 0.005, tip[9]: -2.0})
    lin = model.linearise(Q_CURLED, tactile, 1e4)
    assert lin.palm == pytest.approx(1.5)
    assert not lin.in_contact.any() and np.all(lin.gain == 0)  # under threshold / negative: no contact
    assert lin.total == pytest.approx(1.5)
    lin = model.linearise(Q_CURLED, press(layout, {tip[8]: 1.0}), 1e4)
    dq = -np.sign(lin.gain.ravel()) * 1.0  # a large opening: linear prediction far below zero
    assert lin.predict(Q_CURLED + dq, Q_CURLED)[0] == 0.0
    small = 1e-3 * np.sign(lin.gain.ravel())
    assert lin.predict(Q_CURLED + small, Q_CURLED)[0] == pytest.approx(1.0 + 1e-3 * np.abs(lin.gain[0]).sum())


def test_rejects_wrong_sizes(layout, kinematics):
    with pytest.raises(ValueError, match="tactile"):
        ForceModel(layout, kinematics).linearise(Q_CURLED, np.zeros(10), 1e4)
    with pytest.raises(ValueError, match="kp"):
        ForceModel(layout, kinematics, kp=-1.0)
