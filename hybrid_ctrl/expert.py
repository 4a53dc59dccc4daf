"""The scripted demonstrator answering from the state the hand is in: the DAgger expert.

The demonstrator (:mod:`hybrid_ctrl.scripted`) plans keyframes from the object's pose and
plays them by the clock. :class:`ReplanningDemonstrator` keeps that schedule (the clock is
the grasp phase: open, thumb waypoint, pre-pinch, pinch, lift, press into the palm) but plans
for the object where it is: it reads ``object.state`` every control period and re-plans from
the object's current position and yaw on the desk, ``(x, y, half_height)`` and yaw, whenever
they differ from its plan's by more than ``replan_distance`` or ``replan_angle``. Heights
stay the plan's (the lift is to a height below the palm), so an object lifted in the hand is
not planned for as if it rested higher. Its output is the command the demonstrator would
send now from this state; it is privileged (it reads the object's pose), the policy is not.
"""

from typing import Tuple

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from hybrid_ctrl.scripted import ScriptedGraspConfig, scripted_keyframes
from plant.allegro_figures import NUM_JOINTS
from plant.objects import ObjectSpec

OBJECT_STATE_SIZE = 13  # [qw qx qy qz x y z, w, v]


def desk_pose(object_state: np.ndarray) -> Tuple[float, float, float]:
    """(x, y, yaw deg) of an object state ``[qw qx qy qz x y z, ...]``."""
    q = np.asarray(object_state[:4], float)
    yaw = RollPitchYaw(Quaternion(q / np.linalg.norm(q))).yaw_angle()
    return float(object_state[4]), float(object_state[5]), float(np.degrees(yaw))


class ReplanningDemonstrator(LeafSystem):
    """Input ``object.state`` (13); outputs ``joint_targets`` (16, rad: the demonstrator's
    command for the object's current pose at the current time) and ``replans`` (1: plans made).

    ``spec``: the object as the demonstrator is told about it (its labels pick the squeeze);
    ``replan_distance`` (m) and ``replan_angle`` (deg): how far the object may move from its
    plan's pose before the next tick re-plans."""

    def __init__(self, spec: ObjectSpec, hand_height: float, config: ScriptedGraspConfig, period: float,
                 replan_distance: float = 0.003, replan_angle: float = 3.0):
        super().__init__()
        self._spec, self._hand_height, self._config = spec, hand_height, config
        self._distance, self._angle = replan_distance, replan_angle
        self._object = self.DeclareVectorInputPort("object.state", OBJECT_STATE_SIZE)
        self._command = self.DeclareDiscreteState(np.zeros(NUM_JOINTS))
        self._plans = self.DeclareDiscreteState(np.zeros(1))
        self._plan = self.DeclareAbstractState(AbstractValue.Make((None, None)))  # (pose, trajectory)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("joint_targets", BasicVector(NUM_JOINTS), self._output,
                                     {self.xd_ticket()})
        self.DeclareVectorOutputPort("replans", BasicVector(1),
                                     lambda c, o: o.SetFromVector(c.get_discrete_state(self._plans).value()),
                                     {self.xd_ticket()})

    def plan(self, pose: Tuple[float, float, float]) -> PiecewisePolynomial:
        """The demonstrator's keyframe trajectory for the object resting at ``pose`` (x, y, yaw deg)."""
        x, y, yaw = pose
        times, knots, _ = scripted_keyframes(self._spec, np.array([x, y, self._spec.half_height]),
                                             self._hand_height, yaw, self._config)
        return PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots))

    def _moved(self, old, new) -> bool:
        if old is None:
            return True
        turn = abs((new[2] - old[2] + 180.0) % 360.0 - 180.0)
        return float(np.hypot(new[0] - old[0], new[1] - old[1])) > self._distance or turn > self._angle

    def _update(self, context, state):
        pose = desk_pose(self._object.Eval(context))
        old_pose, trajectory = context.get_abstract_state(self._plan).get_value()
        plans = state.get_mutable_discrete_state(self._plans)
        if self._moved(old_pose, pose):
            trajectory = self.plan(pose)
            state.get_mutable_abstract_state(self._plan).set_value((pose, trajectory))
            plans.SetAtIndex(0, plans.GetAtIndex(0) + 1)
        t = min(context.get_time(), trajectory.end_time())
        state.get_mutable_discrete_state(self._command).SetFromVector(trajectory.value(t).ravel())

    def _output(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._command).value())
