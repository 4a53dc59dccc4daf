"""A simple scripted closing motion: open, pinch the object with thumb against index and middle,
then lift it toward the palm. Privileged: it reads the object's initial pose and size.

Fingertip targets come from Drake's ``InverseKinematics`` on a kinematics-only copy of the
hand: the thumb tip on the wrist side of the object, the index and middle tips on the finger
side, at the object's mid-height, each sphere ``squeeze`` metres inside the surface (the PD
error that makes the grip force); the lift raises the same pinch until the object's top is
``palm_clearance`` below the palm. Joint
targets are interpolated linearly between the keyframes (``open -> pre-pinch -> pinch ->
lift -> hold``). This is the station's smoke-test motion; the full demonstrator (precision
to power grasp, label-aware) is a later piece of work.
"""

from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from plant import allegro_figures as fig
from plant.objects import ObjectSpec

TIP_RADIUS = fig.link("link_3_tip").size[0]
_PALM = fig.link("palm_link")
PALM_PAD_DEPTH = _PALM.origin[0] + _PALM.size[0] / 2  # palm pad surface below the hand root (m)


@dataclass
class ScriptedGraspConfig:
    squeeze: float = 0.006  # m, tip sphere inside the object's surface at the pinch
    approach: float = 0.015  # m, extra opening before the pinch
    palm_clearance: float = 0.004  # m, object top below the palm surface after the lift
    t_open: float = 0.5  # s, keyframe times
    t_pre: float = 1.5
    t_pinch: float = 3.0
    t_lift: float = 6.5


def open_posture() -> np.ndarray:
    """Fingers slightly flexed, thumb rotated under the palm, clear of the desk."""
    q = np.zeros(16)
    for f in range(3):
        q[4 * f + 1: 4 * f + 4] = (0.1, 0.1, 0.1)
    q[12:16] = (0.9, 0.2, 0.2, 0.2)
    return q


def _kinematic_hand(hand_height: float):
    from pydrake.multibody.plant import MultibodyPlant

    from plant.hand_model import HandIndexing, add_hand
    from plant.station import hand_root_pose

    plant = MultibodyPlant(0.0)
    model = add_hand(plant, hand_root_pose(hand_height))
    plant.Finalize()
    return plant, model, HandIndexing(plant, model)


def pinch_targets(spec: ObjectSpec, p_WO: np.ndarray, squeeze: float) -> Dict[str, np.ndarray]:
    """World positions of the tip sphere centres for a pinch across the object along x."""
    half = spec.half_width_across_pinch
    reach = half + TIP_RADIUS - squeeze
    x, y, z = p_WO
    return {
        "link_15_tip": np.array([x - reach, y + 0.015, z]),  # thumb, wrist side
        "link_3_tip": np.array([x + reach, y + 0.025, z]),  # index, finger side
        "link_7_tip": np.array([x + reach, y - 0.015, z]),  # middle
    }


def solve_tip_ik(plant, indexing, targets: Dict[str, np.ndarray], q_seed: np.ndarray,
                 tolerance: float = 0.002) -> Tuple[np.ndarray, bool]:
    """Joint angles placing the named tip frames at ``targets`` (within ``tolerance``)."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    ik = InverseKinematics(plant)
    q = ik.q()
    for name, p in targets.items():
        ik.AddPositionConstraint(plant.GetFrameByName(name), np.zeros(3), plant.world_frame(),
                                 p - tolerance, p + tolerance)
    seed = np.zeros(plant.num_positions())
    seed[indexing.q_index] = q_seed
    ik.prog().AddQuadraticErrorCost(np.eye(len(seed)) * 0.1, seed, q)
    ik.prog().SetInitialGuess(q, seed)
    result = Solve(ik.prog())
    solution = result.GetSolution(q)[indexing.q_index]
    return np.clip(solution, indexing.lower, indexing.upper), bool(result.is_success())


def scripted_keyframes(spec: ObjectSpec, p_WO: np.ndarray, hand_height: float,
                       config: ScriptedGraspConfig | None = None) -> Tuple[List[float], List[np.ndarray], bool]:
    """Keyframe times and joint targets of the closing motion for an object centred at p_WO."""
    c = config or ScriptedGraspConfig()
    plant, _, indexing = _kinematic_hand(hand_height)
    q_open = open_posture()
    ok = True
    q_pinch, s1 = solve_tip_ik(plant, indexing, pinch_targets(spec, p_WO, c.squeeze), q_open)
    q_pre, s2 = solve_tip_ik(plant, indexing, pinch_targets(spec, p_WO, -c.approach), q_pinch)
    palm_z = hand_height - PALM_PAD_DEPTH
    lift = max(0.0, palm_z - c.palm_clearance - spec.half_height - p_WO[2])
    lifted = np.asarray(p_WO) + np.array([0.0, 0.0, lift])
    q_lift, s3 = solve_tip_ik(plant, indexing, pinch_targets(spec, lifted, c.squeeze), q_pinch)
    ok = s1 and s2 and s3
    for q in (q_pre, q_pinch, q_lift):  # the unused ring finger stays open
        q[8:12] = q_open[8:12]
    times = [0.0, c.t_open, c.t_pre, c.t_pinch, c.t_lift]
    return times, [q_open, q_open, q_pre, q_pinch, q_lift], ok


class JointTrajectorySource(LeafSystem):
    """Joint targets from a piecewise-linear trajectory, sampled at the control period
    (discrete state, so the command is a zero-order hold like a real controller's)."""

    def __init__(self, times, knots, period: float):
        super().__init__()
        self._trajectory = PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots))
        self._state = self.DeclareDiscreteState(np.asarray(knots[0], float))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("joint_targets", BasicVector(16), self._output, {self.xd_ticket()})

    def _update(self, context, state):
        t = min(context.get_time(), self._trajectory.end_time())
        state.get_mutable_vector().SetFromVector(self._trajectory.value(t).ravel())

    def _output(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().value())
