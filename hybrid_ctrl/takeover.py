"""The takeover switch: one controller drives until a time, another after.

``command(t) = before(t)`` for ``t < takeover``, ``after(t)`` from then on; ``driver(t)`` is 0
before and 1 after; ``handover(t) = before(t)``. Used to test an expert from a learner's
states: the learner drives the hand to a state, the expert (watching until then; ``driver``
feeds its ``driving`` input, ``handover`` its ``handover`` input) takes its phase from that
state and the learner's last command when it starts to drive, and finishes the task from there.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from plant.allegro_figures import NUM_JOINTS


class TakeoverSwitch(LeafSystem):
    """Inputs ``before`` and ``after`` (16, rad); outputs ``command`` (16), ``driver`` (1) and
    ``handover`` (16: ``before``, the first controller's command, which the second takes the hand
    over from)."""

    def __init__(self, takeover: float):
        super().__init__()
        self._t = float(takeover)
        self._before = self.DeclareVectorInputPort("before", NUM_JOINTS)
        self._after = self.DeclareVectorInputPort("after", NUM_JOINTS)
        self.DeclareVectorOutputPort("command", BasicVector(NUM_JOINTS), self._command,
                                     {self.time_ticket(), self.all_input_ports_ticket()})
        self.DeclareVectorOutputPort("handover", BasicVector(NUM_JOINTS),
                                     lambda c, o: o.SetFromVector(np.asarray(self._before.Eval(c))),
                                     {self._before.ticket()})
        self.DeclareVectorOutputPort("driver", BasicVector(1),
                                     lambda c, o: o.SetAtIndex(0, float(self.after(c.get_time()))),
                                     {self.time_ticket()})

    @property
    def takeover(self) -> float:
        return self._t

    def after(self, t: float) -> bool:
        """Whether the second controller drives at time ``t`` (s)."""
        return t >= self._t - 1e-9

    def _command(self, context, output):
        port = self._after if self.after(context.get_time()) else self._before
        output.SetFromVector(np.asarray(port.Eval(context)))
