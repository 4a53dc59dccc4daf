r"""A smooth random disturbance of the joint command, for demonstrations with noise injection.

Behaviour cloning learns the expert's command only on the states the expert visits; a policy
that drifts off them has never seen the way back. Noise injection (DART: Laskey et al., "DART:
Noise Injection for Robust Imitation Learning", CoRL 2017) disturbs the demonstrator's command
on its way to the hand and records the undisturbed command as the demonstration: the states
spread around the expert's path and the labels show how the expert pulls back onto it.

Per joint the disturbance is a stationary Gauss-Markov process sampled at the control period
:math:`\Delta t`:

.. math::

    n_{k+1} = a\, n_k + \sqrt{1 - a^2}\, \sigma\, \xi_k, \qquad a = e^{-\Delta t / \tau},
    \quad \xi_k \sim \mathcal N(0, 1), \quad n_0 \sim \mathcal N(0, \sigma^2)

(standard deviation :math:`\sigma` rad, correlation time :math:`\tau` s), drawn in advance from
``seed`` for ``duration`` seconds, so a run is reproducible and the Context holds no RNG.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def gauss_markov(steps: int, size: int, sigma: float, tau: float, period: float, seed: int) -> np.ndarray:
    """(steps, size) samples of the process above."""
    rng = np.random.default_rng(seed)
    a = float(np.exp(-period / tau)) if tau > 0 else 0.0
    out = np.empty((steps, size))
    n = rng.normal(0.0, sigma, size)
    for k in range(steps):
        out[k] = n
        n = a * n + np.sqrt(1.0 - a * a) * sigma * rng.normal(0.0, 1.0, size)
    return out


class CommandDisturbance(LeafSystem):
    """``disturbed = command + n_k`` with :math:`n_k` held over control period k.

    Input ``command`` (16), output ``disturbed`` (16); the current sample is discrete state,
    updated every ``period``; after ``duration`` the last sample is held."""

    def __init__(self, sigma: float, tau: float, period: float, duration: float, seed: int, size: int = 16):
        super().__init__()
        if not sigma >= 0 or not tau >= 0 or not period > 0:
            raise ValueError(f"expected sigma >= 0, tau >= 0, period > 0; got {sigma}, {tau}, {period}")
        steps = int(np.ceil(duration / period)) + 2
        self._samples = gauss_markov(steps, size, float(sigma), float(tau), float(period), int(seed))
        self._period = float(period)
        self._command = self.DeclareVectorInputPort("command", size)
        self._noise = self.DeclareDiscreteState(BasicVector(self._samples[0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("disturbed", size, self._output)

    def _update(self, context, state):
        k = min(int(round(context.get_time() / self._period)), len(self._samples) - 1)
        state.get_mutable_vector().SetFromVector(self._samples[k])

    def _output(self, context, output):
        output.SetFromVector(self._command.Eval(context) + context.get_discrete_state_vector().value())
