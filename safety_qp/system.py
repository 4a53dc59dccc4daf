"""``SafetyFilter``: the Drake LeafSystem between the policy and the station.

Input ports (vector-valued):

- ``proposal`` (16): joint targets proposed by the policy, joint_0 .. joint_15;
- ``hand.state`` (32): measured q then v, same joint order (only q is used);
- ``hand.tactile`` (3 N): taxel k is ``[3k:3k+3]`` = (shear t1, shear t2, normal), newtons;
- ``labels`` (6): ``[light, heavy, hard, soft, non_slippery, slippery]``: 0/1 labels (a
  constant source: the object's), or per-label probabilities in [0, 1] (an estimator's), read
  every tick; which row they put in force is :mod:`safety_qp.row_in_force`;
- ``hold`` (1, optional): while > 0.5 (e.g. the hardware station's ``hardware.fault[0]``) the
  filter does not move (solver status ``STATUS_HELD``): it keeps its last command, so a grasp
  keeps its squeeze (on a grasp the gap between command and measured angle *is* the squeeze),
  and when the hold ends the next tick starts from that command under the joint rate limit.
  Until the filter has run one live tick (the hand never commanded by it) a hold re-seeds the
  command from the measured q instead, so the first live command starts where the hand is.

Output ports (both read the discrete state, so neither depends directly on an input):

- ``position_command`` (16): the safe joint targets, always finite and within the joint limits;
- ``status`` (8), indices ``STATUS_*`` below:
  0 ``solver status``: OSQP's ``status_val`` (1 solved, 2 solved inaccurate, 3 primal
  infeasible, 7 iteration limit, ...), -1 a NaN/inf input (QP not run), -2 OSQP's answer failed
  the post-check, 0 before the first tick;
  1 ``fallback``: 1 if this tick held the last command; 2 ``fallbacks``: count so far;
  3 ``clamped``: 1 if a force limit (finger, taxel, total) or the minimum grip shaped the command;
  4 ``predicted total``: N, total normal force predicted at the command (NaN where unknown);
  5 ``limit``: N, the total-force limit of the row in force;
  6 ``class``: which row is in force: its index in ``safety_qp.limits.ALL_KEYS`` (0-7 the label
  classes, 8 ``default``) for a class's row (0/1 labels, or probabilities sure of every pair),
  -1 invalid 0/1 labels (the default row is used), -2 the cautious row over the plausible
  classes of uncertain labels (``CLASS_CAUTIOUS``; entry 7 says which);
  7 ``plausible``: the bitmask of the classes whose rows made the row in force, bit i for
  ``plant.labels.CLASS_KEYS[i]`` (``plant.labels.mask_classes`` decodes it): one bit (= 1 << class)
  for a class's row, two or more for a cautious row (255: every class, e.g. labels with a NaN),
  0 for the ``default`` row and before the first tick.

A periodic discrete update at ``control_period`` runs one :class:`safety_qp.filter.SafetyCore`
tick. The last command, the status, the fallback count and the contact memory (step 3c of
:mod:`safety_qp.filter`: per finger its last force, gain and command, for ``contact_memory``
seconds after the skin stops reading it) live in the Context; the persistent
OSQP problem (and its warm start) and the kinematics context are caches inside the system, so
one SafetyFilter serves one simulation at a time. At initialisation the command is the
measured q clipped to the joint limits (``initial_command`` if the state is not finite).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from safety_qp.config import SafetyConfig
from safety_qp.filter import MEMORY_WIDTH, SafetyCore, empty_memory
from safety_qp.limits import LimitsTable, load_limits
from safety_qp.qp import STATUS_NOT_RUN
from safety_qp.row_in_force import CLASS_CAUTIOUS, CLASS_INVALID  # noqa: F401 (the status's class codes)

NJ = 16
STATUS_SOLVER, STATUS_FALLBACK, STATUS_FALLBACKS, STATUS_CLAMPED = 0, 1, 2, 3
STATUS_PREDICTED_TOTAL, STATUS_LIMIT, STATUS_CLASS, STATUS_PLAUSIBLE = 4, 5, 6, 7
STATUS_SIZE = 8
STATUS_HELD = -3  # solver status while the ``hold`` input is set


class SafetyFilter(LeafSystem):
    """Projects the policy's proposal onto joint, rate and per-label contact-force limits."""

    def __init__(self, layout, limits: Optional[LimitsTable] = None, object_name: Optional[str] = None,
                 control_period: float = 0.01, initial_command: Optional[np.ndarray] = None,
                 config: Optional[SafetyConfig] = None, **core_options):
        """``limits``: None: the table ``config.limits`` names (the shipped one where that is
        empty); ``config``: :class:`safety_qp.config.SafetyConfig` (None: its defaults);
        ``core_options``: :class:`safety_qp.filter.SafetyCore`'s keyword arguments (kp,
        qp_settings, kinematics, and fields of the config to replace)."""
        super().__init__()
        if limits is None:
            limits = load_limits((config.limits if config is not None else "") or None)
        self.core = SafetyCore(layout, limits, object_name, control_period=control_period, config=config,
                               **core_options)
        n = self.core.num_taxels
        self.control_period = float(control_period)
        init = self.core.clip(np.zeros(NJ) if initial_command is None else initial_command)
        self._initial = init
        self._proposal = self.DeclareVectorInputPort("proposal", NJ)
        self._state = self.DeclareVectorInputPort("hand.state", 2 * NJ)
        self._tactile = self.DeclareVectorInputPort("hand.tactile", 3 * n)
        self._labels = self.DeclareVectorInputPort("labels", 6)
        self._hold = self.DeclareVectorInputPort("hold", 1)
        self._command_index = self.DeclareDiscreteState(BasicVector(init))
        status0 = np.zeros(STATUS_SIZE)
        status0[STATUS_SOLVER] = STATUS_NOT_RUN
        status0[STATUS_PREDICTED_TOTAL] = np.nan
        status0[STATUS_LIMIT] = np.nan
        status0[STATUS_CLASS] = -1
        self._status_index = self.DeclareDiscreteState(BasicVector(status0))
        self._memory_index = self.DeclareDiscreteState(BasicVector(empty_memory().ravel()))
        self._live_index = self.DeclareDiscreteState(BasicVector(np.zeros(1)))  # 1 once a live tick ran
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.control_period, 0.0, self._update)
        self.DeclareStateOutputPort("position_command", self._command_index)
        self.DeclareStateOutputPort("status", self._status_index)

    @classmethod
    def from_config(cls, config: SafetyConfig, layout, object_name: Optional[str] = None, *, kp: float = 3.0,
                    control_period: float = 0.01, initial_command: Optional[np.ndarray] = None,
                    limits: Optional[LimitsTable] = None, **core_options) -> "SafetyFilter":
        """The filter ``config`` describes (its limits table loaded from ``config.limits`` unless
        ``limits`` is given), for the object ``object_name`` (its per-object limit overrides;
        None: none), a station with joint PD gain ``kp`` (N*m/rad) and a controller at
        ``control_period`` (s), starting from ``initial_command`` where the state is not finite."""
        return cls(layout, limits, object_name, control_period, initial_command, config=config, kp=kp,
                   **core_options)

    def _initialize(self, context, discrete_state):
        command = self._initial
        if self._state.HasValue(context):
            q = self._state.Eval(context)[:NJ]
            if np.all(np.isfinite(q)):
                command = self.core.clip(q)
        discrete_state.get_mutable_vector(self._command_index).SetFromVector(command)

    def _update(self, context, discrete_state):
        last = context.get_discrete_state(self._command_index).get_value()
        status = context.get_discrete_state(self._status_index).get_value()
        if self._hold.HasValue(context) and self._hold.Eval(context)[0] > 0.5:
            q = self._state.Eval(context)[:NJ]
            out = status.copy()
            out[STATUS_SOLVER], out[STATUS_FALLBACK], out[STATUS_CLAMPED] = STATUS_HELD, 0.0, 0.0
            live = context.get_discrete_state(self._live_index).get_value()[0] > 0.5
            if not live and np.all(np.isfinite(q)):  # never commanded the hand: start where it is
                discrete_state.get_mutable_vector(self._command_index).SetFromVector(self.core.clip(q))
            discrete_state.get_mutable_vector(self._status_index).SetFromVector(out)
            # the hand was not live: what it touched before is no guide to what it touches now
            discrete_state.get_mutable_vector(self._memory_index).SetFromVector(empty_memory().ravel())
            return
        memory = context.get_discrete_state(self._memory_index).get_value().reshape(4, MEMORY_WIDTH)
        tick = self.core.step(self._proposal.Eval(context), self._state.Eval(context),
                              self._tactile.Eval(context), self._labels.Eval(context), last, memory)
        out = np.empty(STATUS_SIZE)
        out[STATUS_SOLVER] = tick.status
        out[STATUS_FALLBACK] = float(tick.fallback)
        out[STATUS_FALLBACKS] = status[STATUS_FALLBACKS] + float(tick.fallback)
        out[STATUS_CLAMPED] = float(tick.clamped)
        out[STATUS_PREDICTED_TOTAL] = tick.predicted_total
        out[STATUS_LIMIT] = tick.total_limit
        out[STATUS_CLASS] = tick.class_index
        out[STATUS_PLAUSIBLE] = tick.plausible
        discrete_state.get_mutable_vector(self._command_index).SetFromVector(self.core.clip(tick.command))
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(out)
        discrete_state.get_mutable_vector(self._live_index).SetAtIndex(0, 1.0)
        if tick.memory is not None:
            discrete_state.get_mutable_vector(self._memory_index).SetFromVector(tick.memory.ravel())
