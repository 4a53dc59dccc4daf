r"""``LabelEstimatorSystem``: the object's property labels estimated from touch, as a LeafSystem.

It takes the constant labels source's place when a scenario says ``labels: estimated``, on the
sim and the hardware station alike (it reads only the exported hand ports).

Input ports: ``hand.state`` (32; q is the first 16), ``hand.tactile`` (3 N).

Output ports (all read the discrete state):

- ``labels`` (6, :data:`plant.labels.LABEL_NAMES` order), what the safety filter reads: a
  latched pair as 0/1 of its side, an unsure pair as the estimator's current probabilities
  :math:`(1 - p, p)` (0.5, 0.5 before the first contact), so the filter's row in force
  (:mod:`safety_qp.row_in_force`) is the class row once every pair has latched and the cautious
  row over the plausible classes before;
- ``policy_labels`` (6), what the policy reads: a latched pair as 0/1, an unsure pair as the
  ``unsure`` values (:class:`~learned_prior.config.LabelEstimatorConfig`: one name of each
  pair, by default heavy, hard, non-slippery; or the current probabilities);
- ``confidence`` (3): per pair :math:`\max(p, 1 - p)`, 1 once latched;
- ``hold`` (1): 1 from the first contact while hardness or slipperiness is unsure, for at most
  ``hold`` s (0: never), the filter's ``hold`` input with ``label_estimator.hold``;
- ``status`` (8): 0 first-contact time (s, -1 before), 1-3 the latch times of heavy, soft,
  slippery (s after first contact, -1 while unsure), 4 ``held`` (ticks whose input was not
  finite), 5 network passes, 6-7 unused (0).

**Each tick** (a periodic discrete update every ``control_period``, which must equal the period
the estimator was trained at, 10 ms): the skin frame and q enter a ring of the last
:math:`(F - 1) s + 1` frames; from first contact on, while a pair is unsure, one forward pass
of the network (:mod:`learned_prior.label_estimator`) gives :math:`p`; a pair latches after
``confirm_ticks`` consecutive ticks sure at :math:`\tau` (``threshold``, the filter's
``safety.label_confidence``) on one side (:func:`learned_prior.train_labels.latch`, the same
rule the accuracy figures use) and keeps that side for the rest of the episode. A latched label
is never revised: a wrong latch is wrong for the episode, which the accuracy figures count.

**Bad input.** A frame or q with a NaN or an inf is not used: the ring repeats the last finite
frame, the estimate holds, ``held`` counts the tick; latched pairs stay latched.

The ring and the network live in the system, not the Context (as the policy's network): one
system serves one simulation at a time; an initialisation event empties the ring.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch
from pydrake.systems.framework import BasicVector, LeafSystem

from learned_prior.config import CONFIRM_TICKS, TRAINED_PERIOD, LabelEstimatorConfig, estimator_checkpoint
from learned_prior.label_data import window_ticks
from learned_prior.label_estimator import NUM_JOINTS, global_features, load_estimator

# discrete state layout
_P, _POL, _CONF = slice(0, 6), slice(6, 12), slice(12, 15)
_CONTACT, _LATCH_T, _CHOICE, _RUN, _SIDE = 15, slice(16, 19), slice(19, 22), slice(22, 25), slice(25, 28)
_HELD, _PASSES, _TICK = 28, 29, 30
STATE_SIZE = 31
STATUS_SIZE = 8


class LabelEstimatorSystem(LeafSystem):
    """The module docstring's system. ``unsure_values``: (6,) the policy's values for unsure
    pairs, or None for the probabilities."""

    def __init__(self, checkpoint, layout, control_period: float = 0.01, threshold: float = 0.9,
                 confirm_ticks: int = CONFIRM_TICKS, unsure_values: Optional[np.ndarray] = None,
                 hold: float = 0.0):
        super().__init__()
        if abs(control_period - TRAINED_PERIOD) > 1e-9:
            raise ValueError(f"the label estimator runs at the {TRAINED_PERIOD} s it was trained at, "
                             f"got control_period {control_period}")
        if not 0.5 < threshold <= 1.0:
            raise ValueError(f"threshold: expected a probability in (0.5, 1], got {threshold!r}")
        self.net, self.checkpoint = load_estimator(checkpoint, layout, cached=True)
        self.cfg = self.net.config
        self.n = layout.num_taxels
        self.threshold, self.confirm = float(threshold), int(confirm_ticks)
        self.period = float(control_period)
        self.hold_ticks = int(round(hold / control_period))
        self.unsure = None if unsure_values is None else np.asarray(unsure_values, float).reshape(6)
        self.ring_size = self.cfg.span + 1
        self._tactile = np.zeros((self.ring_size, self.n, 3), np.float32)
        self._q = np.zeros((self.ring_size, NUM_JOINTS))
        self._filled = False  # whether the ring holds a first frame
        self.DeclareVectorInputPort("hand.state", BasicVector(2 * NUM_JOINTS))
        self.DeclareVectorInputPort("hand.tactile", BasicVector(3 * self.n))
        self._state = self.DeclareDiscreteState(self._initial_state())
        self.DeclarePeriodicDiscreteUpdateEvent(control_period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        for name, part in (("labels", _P), ("policy_labels", _POL), ("confidence", _CONF)):
            self.DeclareVectorOutputPort(name, part.stop - part.start, self._copier(part),
                                         {self.discrete_state_ticket(self._state)})
        self.DeclareVectorOutputPort("status", STATUS_SIZE, self._status, {self.discrete_state_ticket(self._state)})
        self.DeclareVectorOutputPort("hold", 1, self._hold, {self.discrete_state_ticket(self._state)})

    def _initial_state(self) -> np.ndarray:
        x = np.zeros(STATE_SIZE)
        x[_P] = 0.5
        x[_POL] = 0.5 if self.unsure is None else self.unsure
        x[_CONF] = 0.5
        x[_CONTACT] = -1
        x[_LATCH_T] = -1
        x[_CHOICE] = -1
        x[_SIDE] = -1
        return x

    def _copier(self, part: slice):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[part])
        return calc

    def _status(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        out = np.zeros(STATUS_SIZE)
        out[0] = x[_CONTACT] * self.period if x[_CONTACT] >= 0 else -1.0
        out[1:4] = np.where(x[_LATCH_T] >= 0, x[_LATCH_T] * self.period, -1.0)
        out[4], out[5] = x[_HELD], x[_PASSES]
        output.SetFromVector(out)

    def _hold(self, context, output):
        """1 from first contact while hardness or slipperiness is unsure, for at most ``hold``."""
        x = context.get_discrete_state(self._state).get_value()
        waiting = x[_CONTACT] >= 0 and np.any(x[_CHOICE][1:] < 0) and x[_TICK] - x[_CONTACT] <= self.hold_ticks
        output.SetAtIndex(0, 1.0 if self.hold_ticks > 0 and waiting else 0.0)

    def _initialize(self, context, discrete_state):
        self._tactile[:] = 0.0
        self._q[:] = 0.0
        self._filled = False
        discrete_state.get_mutable_vector(self._state).SetFromVector(self._initial_state())

    def _push(self, tick: int, frame: np.ndarray, q: np.ndarray) -> None:
        slot = tick % self.ring_size
        if not self._filled:  # the first frame stands for every earlier one
            self._tactile[:] = frame
            self._q[:] = q
            self._filled = True
        self._tactile[slot], self._q[slot] = frame, q

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        tick = int(x[_TICK])
        tactile = self.get_input_port(1).Eval(context)
        q = self.get_input_port(0).Eval(context)[:NUM_JOINTS]
        if not (np.all(np.isfinite(tactile)) and np.all(np.isfinite(q))):
            x[_HELD] += 1
            last = (tick - 1) % self.ring_size
            self._push(tick, self._tactile[last].copy(), self._q[last].copy())
        else:
            frame = np.asarray(tactile, np.float32).reshape(self.n, 3)
            self._push(tick, frame, q)
            if x[_CONTACT] < 0 and float(np.clip(frame[:, 2], 0.0, None).sum()) >= self.cfg.contact_force:
                x[_CONTACT] = tick
            if x[_CONTACT] >= 0 and np.any(x[_CHOICE] < 0):
                self._estimate(x, tick)
        x[_TICK] = tick + 1
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _estimate(self, x: np.ndarray, tick: int) -> None:
        ticks = window_ticks(tick, self.cfg) % self.ring_size
        window = torch.from_numpy(self._tactile[ticks][None])
        elapsed = (tick - x[_CONTACT]) * self.period
        g = global_features(self._q[ticks][None], np.array([elapsed]), self.cfg)
        with torch.inference_mode():
            p = torch.sigmoid(self.net(window, torch.from_numpy(g.astype(np.float32)))).numpy()[0].astype(float)
        x[_PASSES] += 1
        for j in range(3):
            if x[_CHOICE][j] >= 0:
                continue
            side = 1 if p[j] >= self.threshold else (0 if p[j] <= 1.0 - self.threshold else -1)
            if side >= 0 and side == x[_SIDE][j]:
                x[_RUN.start + j] += 1
            else:
                x[_RUN.start + j], x[_SIDE.start + j] = (1, side) if side >= 0 else (0, -1)
            if x[_RUN.start + j] >= self.confirm:
                x[_CHOICE.start + j], x[_LATCH_T.start + j] = side, tick - x[_CONTACT]
            pair = slice(2 * j, 2 * j + 2)
            if x[_CHOICE.start + j] >= 0:
                chosen = np.array([1.0 - side, float(side)])
                x[_P][pair] = chosen
                x[_POL][pair] = chosen
                x[_CONF.start + j] = 1.0
            else:
                x[_P][pair] = (1.0 - p[j], p[j])
                x[_POL][pair] = (1.0 - p[j], p[j]) if self.unsure is None else self.unsure[pair]
                x[_CONF.start + j] = max(p[j], 1.0 - p[j])


def label_estimator_system(config: LabelEstimatorConfig, layout, control_period: float, threshold: float):
    """The system of a scenario's ``label_estimator`` (``unsure`` names -> 0/1 values)."""
    from plant.labels import labels_from_names

    unsure = np.array(labels_from_names(config.unsure, "<scenario>", "label_estimator.unsure")) if config.unsure else None
    return LabelEstimatorSystem(estimator_checkpoint(config), layout, control_period, threshold,
                                config.confirm_ticks, unsure, config.hold)
