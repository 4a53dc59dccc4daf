"""The scripted demonstrator answering from the state the hand is in: the DAgger expert.

The demonstrator (:mod:`hybrid_ctrl.scripted`) plans keyframes from the object's initial pose
and plays them by the clock. A policy does not know the clock, and behind the filter it runs
ahead of the demonstrator's schedule in some phases and behind it in others, so an expert that
answers by the clock would contradict it: fingers already closed on the object at 1 s would be
told to open, because the schedule pinches at 3 s. :class:`ReplanningDemonstrator` answers from
the state instead, in two ways:

- **where the object is**: it reads ``object.state`` every control period and re-plans from the
  object's current position and yaw on the desk, ``(x, y, half_height)`` and yaw, whenever they
  differ from its plan's by more than ``replan_distance`` or ``replan_angle``. Heights stay the
  plan's (the lift is to a height below the palm).
- **how far the grasp has come** (the phase): the measured joints ``q`` are matched to the plan
  ``c(s)`` (``s`` the plan's own time), searching forward from the phase of the last tick:
  ``s* = the last s of the run around argmin_{s >= s_prev} |q - c(s)| where the distance stays
  within `phase_tolerance` of its minimum`` (so a hold or a hand that has not moved does not
  stall the phase). The command is the plan ``lookahead`` ahead of that phase, ``c(s* + L)``:
  the point the demonstrator's own command leads its joints by. A fingertip stopped on the
  object's surface sits short of the plan's pinch by the squeeze, so the command keeps the
  squeeze while the fingers are blocked and moves on with the lift once they move with it.

It is privileged (it reads the object's pose), the policy is not.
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
LOOKAHEAD = 0.05  # s of plan time the command leads the phase the joints have reached


def desk_pose(object_state: np.ndarray) -> Tuple[float, float, float]:
    """(x, y, yaw deg) of an object state ``[qw qx qy qz x y z, ...]``."""
    q = np.asarray(object_state[:4], float)
    yaw = RollPitchYaw(Quaternion(q / np.linalg.norm(q))).yaw_angle()
    return float(object_state[4]), float(object_state[5]), float(np.degrees(yaw))


class ReplanningDemonstrator(LeafSystem):
    """Inputs ``object.state`` (13) and ``hand.state`` (32, measured q then v); outputs
    ``joint_targets`` (16, rad: the demonstrator's command for this object pose and grasp
    phase), ``phase`` (1, s: the plan time the hand has reached) and ``replans`` (1: plans made).

    ``spec``: the object as the demonstrator is told about it (its labels pick the squeeze);
    ``replan_distance`` (m) and ``replan_angle`` (deg): how far the object may move from its
    plan's pose before the next tick re-plans; ``lookahead`` (s of plan time) and
    ``phase_tolerance`` (rad, the joint-space distance): see the module docstring."""

    def __init__(self, spec: ObjectSpec, hand_height: float, config: ScriptedGraspConfig, period: float,
                 replan_distance: float = 0.003, replan_angle: float = 3.0, lookahead: float = LOOKAHEAD,
                 phase_tolerance: float = 0.01):
        super().__init__()
        self._spec, self._hand_height, self._config = spec, hand_height, config
        self._distance, self._angle = replan_distance, replan_angle
        self._period, self._lookahead, self._tolerance = float(period), float(lookahead), float(phase_tolerance)
        self._object = self.DeclareVectorInputPort("object.state", OBJECT_STATE_SIZE)
        self._hand = self.DeclareVectorInputPort("hand.state", 2 * NUM_JOINTS)
        self._command = self.DeclareDiscreteState(np.zeros(NUM_JOINTS))
        self._phase = self.DeclareDiscreteState(np.zeros(1))
        self._plans = self.DeclareDiscreteState(np.zeros(1))
        self._plan = self.DeclareAbstractState(AbstractValue.Make((None, None, None)))  # (pose, trajectory, samples)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        for name, index, size in (("joint_targets", self._command, NUM_JOINTS), ("phase", self._phase, 1),
                                  ("replans", self._plans, 1)):
            self.DeclareVectorOutputPort(name, BasicVector(size),
                                         lambda c, o, i=index: o.SetFromVector(c.get_discrete_state(i).value()),
                                         {self.xd_ticket()})

    def plan(self, pose: Tuple[float, float, float]) -> PiecewisePolynomial:
        """The demonstrator's keyframe trajectory for the object resting at ``pose`` (x, y, yaw deg)."""
        x, y, yaw = pose
        times, knots, _ = scripted_keyframes(self._spec, np.array([x, y, self._spec.half_height]),
                                             self._hand_height, yaw, self._config)
        return PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots))

    def phase_of(self, q: np.ndarray, samples: np.ndarray, start: int) -> int:
        """The index (on the plan's grid of control periods) of the phase joints ``q`` have
        reached, searching forward from index ``start`` (module docstring)."""
        distance = np.linalg.norm(samples[start:] - q, axis=1)
        best = int(np.argmin(distance))
        near = distance <= distance[best] + self._tolerance
        end = best
        while end + 1 < len(near) and near[end + 1]:
            end += 1
        return start + end

    def _moved(self, old, new) -> bool:
        if old is None:
            return True
        turn = abs((new[2] - old[2] + 180.0) % 360.0 - 180.0)
        return float(np.hypot(new[0] - old[0], new[1] - old[1])) > self._distance or turn > self._angle

    def _update(self, context, state):
        pose = desk_pose(self._object.Eval(context))
        old_pose, trajectory, samples = context.get_abstract_state(self._plan).get_value()
        plans = state.get_mutable_discrete_state(self._plans)
        if self._moved(old_pose, pose):
            trajectory = self.plan(pose)
            grid = np.arange(0.0, trajectory.end_time() + 0.5 * self._period, self._period)
            samples = trajectory.vector_values(grid).T  # (K, 16): the plan at every control period
            state.get_mutable_abstract_state(self._plan).set_value((pose, trajectory, samples))
            plans.SetAtIndex(0, plans.GetAtIndex(0) + 1)
        q = self._hand.Eval(context)[:NUM_JOINTS]
        start = int(round(context.get_discrete_state(self._phase).GetAtIndex(0) / self._period))
        k = self.phase_of(q, samples, min(start, len(samples) - 1)) if np.all(np.isfinite(q)) else start
        state.get_mutable_discrete_state(self._phase).SetAtIndex(0, k * self._period)
        t = min(k * self._period + self._lookahead, trajectory.end_time())
        state.get_mutable_discrete_state(self._command).SetFromVector(trajectory.value(t).ravel())
