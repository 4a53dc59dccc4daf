"""The expert's tilt feedback: the rotation it asks for turns the grasp axis back onto its target,
the joint step moves each tip by that rotation, and in the closed loop it keeps a pinched
ellipsoid upright that the plan alone lets tilt past the success bound."""
import dataclasses

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix

from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.expert_plan import make_plan
from hybrid_ctrl.expert_tilt import TIP_OF_FINGER, TiltCorrector, tilt_rotation
from hybrid_ctrl.scenario import load_scenario
from hybrid_ctrl.scripted import ScriptedGraspConfig, _kinematic_hand
from hybrid_ctrl.success import MAX_ORIENTATION_ERROR, orientation_error_deg
from hybrid_ctrl.trials import trial_scenario
from plant.objects import load_catalog

HAND_HEIGHT = 0.13


def _quaternion(roll, pitch, yaw=0.0):
    q = RotationMatrix(RollPitchYaw(roll, pitch, yaw)).ToQuaternion()
    return np.array([q.w(), q.x(), q.y(), q.z()])


def _rotate(omega):
    """The rotation matrix of the rotation vector ``omega``."""
    angle = np.linalg.norm(omega)
    k = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]]) / angle
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_the_rotation_turns_the_grasp_axis_back_onto_its_target():
    mango, tube = load_catalog().get("mango_replica"), load_catalog().get("potato_chip_cylinder")
    for spec, roll, pitch in ((mango, 0.0, 0.2), (mango, -0.15, 0.1), (tube, 0.12, 0.0)):
        q = _quaternion(roll, pitch)
        omega = tilt_rotation(spec, q)
        assert omega[2] == 0.0 and np.linalg.norm(omega) > 0.05
        R = RotationMatrix(RollPitchYaw(roll, pitch, 0.0)).matrix()
        turned = _rotate(omega) @ R
        assert orientation_error_deg(spec, turned) < 0.35 * orientation_error_deg(spec, R)
    assert not np.any(tilt_rotation(mango, _quaternion(0.0, 0.0, 0.7)))  # a turn about the vertical is no tilt
    assert not np.any(tilt_rotation(load_catalog().get("potato_chip_cylinder"), _quaternion(0.0, 0.0)))


def test_a_cylinder_turned_about_the_vertical_is_turned_back_only_when_asked():
    """A cylinder yawed 12 deg (its axis off world y: an error the metric counts): with ``turn``
    the rotation is about the vertical and takes the axis back onto y; without, none. Other
    shapes' yaw is never an error."""
    tube, mango = load_catalog().get("potato_chip_cylinder"), load_catalog().get("mango_replica")
    q = _quaternion(0.0, 0.0, np.radians(12.0))
    assert not np.any(tilt_rotation(tube, q))
    omega = tilt_rotation(tube, q, turn=True)
    assert abs(omega[2]) > 0.15 and np.allclose(omega[:2], 0.0)
    R = RotationMatrix(RollPitchYaw(0.0, 0.0, np.radians(12.0))).matrix()
    assert orientation_error_deg(tube, _rotate(omega) @ R) < 0.1 * orientation_error_deg(tube, R)
    assert not np.any(tilt_rotation(mango, q, turn=True))


def test_the_joint_step_moves_each_tip_by_the_rotation():
    """``dq`` moves every gripping tip by ``omega x r`` to first order (the damped least squares
    costs a little of it)."""
    spec = load_catalog().get("mango_replica")
    plan = make_plan(spec, (0.1, 0.0, 0.0), HAND_HEIGHT, ScriptedGraspConfig())
    state = np.concatenate([_quaternion(0.0, 0.05), [0.1, 0.0, 0.06], np.zeros(6)])
    q = plan.q_lift
    dq = TiltCorrector(HAND_HEIGHT).increment(q, spec, state, plan.gripping)
    omega = tilt_rotation(spec, state[:4])
    plant, _, indexing = _kinematic_hand(HAND_HEIGHT)
    context = plant.CreateDefaultContext()

    def tip(f, joints):
        positions = np.zeros(plant.num_positions())
        positions[indexing.q_index] = joints
        plant.SetPositions(context, positions)
        return plant.CalcPointsPositions(context, plant.GetFrameByName(TIP_OF_FINGER[f]), np.zeros(3),
                                         plant.world_frame()).ravel()

    for f in plan.gripping:
        wanted = np.cross(omega, tip(f, q) - state[4:7])
        moved = tip(f, q + dq) - tip(f, q)
        assert np.linalg.norm(moved - wanted) < 0.35 * np.linalg.norm(wanted)
    others = [f for f in range(4) if f not in plan.gripping]
    assert all(not np.any(dq[4 * f: 4 * f + 4]) for f in others)


def test_the_feedback_keeps_a_pinched_ellipsoid_upright():
    """Pose draw 2 of seed 2027: the mango tilts 22 deg as the plan's lift rolls the tips on it;
    with the tilt feedback it ends within a few degrees of upright."""
    base = trial_scenario(load_scenario("sims/scripted.yaml"), "mango_replica", 2027)
    base.controller = "expert"
    errors = {}
    for gain in (0.0, base.expert.tilt_gain):
        scenario = dataclasses.replace(base, expert=dataclasses.replace(base.expert, tilt_gain=gain))
        errors[gain] = run_episode(scenario, trial=2)["orientation_error_deg"]
    assert errors[0.0] > MAX_ORIENTATION_ERROR
    assert errors[base.expert.tilt_gain] < 5.0


def test_the_turn_feedback_brings_a_yawed_cylinder_round_to_the_hand():
    """The kitchen paper lying 10 deg off the hand's axis (pose draw 0 of seed 2027, yaw fixed):
    held by the expert without the turn it ends 14 deg off; with it, within a few degrees."""
    base = trial_scenario(load_scenario("sims/expert.yaml"), "kitchen_paper", 2027)
    base.station.object_yaw = 10.0
    base.randomization.cylinder_yaw_range = 0.0
    errors = {}
    for turn in (False, True):
        scenario = dataclasses.replace(base, expert=dataclasses.replace(base.expert, turn_yaw=turn))
        summary = run_episode(scenario, trial=0)
        assert summary["palm_distance"] < 0.02  # held at the palm either way
        errors[turn] = summary["orientation_error_deg"]
    assert errors[False] > 10.0
    assert errors[True] < 4.0
