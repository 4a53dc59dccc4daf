"""``PolicySystem`` (also named ``GcnPolicy``): the learned prior as a Drake LeafSystem, for any
registered policy model (:mod:`learned_prior.registry`).

Input ports (vector-valued):

- ``hand.state`` (32): measured q then v, joint_0 .. joint_15 (only q is used);
- ``hand.tactile`` (3 N): taxel k at ``[3k:3k+3]`` = (shear t1, shear t2, normal), newtons;
- ``labels`` (6): ``[light, heavy, hard, soft, non_slippery, slippery]``, 0/1 (ignored by a
  model trained without labels).

Output ports (both read the discrete state, so neither depends directly on an input):

- ``proposal`` (16): the proposed joint targets, rad;
- ``status`` (3): 0 ``held`` (1 if the last tick held the proposal), 1 ``holds`` (count),
  2 ``updates`` (ticks that ran the network).

A periodic discrete update every ``control_period`` (10 ms, the rate the demonstrations were
recorded and resampled at) runs one batch-1 forward pass under ``torch.inference_mode()``. A
model of the GCN family (:meth:`learned_prior.inference.InferencePlan.supports`:
TactileJointModel with ``GCNConv`` layers, or the MLP) runs through an
:class:`~learned_prior.inference.InferencePlan` built once in ``__init__`` (compiled from the
model's own ``forward_steps``, with the normalisation folded into the weights, equal to its
forward to float32 rounding), on a CPU in float32 by a
:class:`~learned_prior.numpy_inference.NumpyPlan` (the same plan with numpy: at batch 1
torch's per-call dispatch is a large part of a pass); the plan is a snapshot: changing
``policy.model`` afterwards does not change the predictions; build a new PolicySystem instead.
Any other model runs its own ``forward`` on (1, N, 3), (1, 16), (1, 6). The network predicts
the joint vector 10 steps (0.1 s) ahead (the paper's training target); the policy outputs
that prediction *directly* as the joint target, as the paper drove the hand
with it: with the hand's PD gains the measured joints lag the target, which is what a target
0.1 s ahead compensates. ``blend`` < 1 low-passes the proposals instead,
``proposal <- proposal + blend (prediction - proposal)``. The safety filter downstream
clips and rate-limits whatever comes out.

Any non-finite input (q, tactile or labels) or output holds the last proposal (``held``).
At initialisation the proposal is the prediction for the initial inputs, or the measured q
when those are not finite, or zeros. The network and its inference state are not in the
Context: one PolicySystem serves one simulation at a time.

:func:`policy_system` builds one from a scenario's :class:`~learned_prior.config.PolicyConfig`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional, Union

import numpy as np
import torch
from pydrake.systems.framework import BasicVector, LeafSystem

from learned_prior.checkpoint import load_checkpoint
from learned_prior.config import DEFAULT_CHECKPOINT, PolicyConfig, policy_checkpoint  # noqa: F401 (DEFAULT_CHECKPOINT: re-exported)
from learned_prior.inference import InferencePlan
from learned_prior.numpy_inference import NumpyPlan, set_blas_threads
from learned_prior.registry import load_plugins

NJ = 16
_sum = np.add.reduce  # ndarray.sum's ufunc without its Python-level wrapper (the tick's path)
STATUS_HELD, STATUS_HOLDS, STATUS_UPDATES = 0, 1, 2
STATUS_SIZE = 3


class PolicySystem(LeafSystem):
    """Proposes joint targets from touch, joint angles and property labels with any registered
    policy model (see the module docstring); ``model_or_checkpoint``: a model or a checkpoint
    file (its model rebuilt through :mod:`learned_prior.registry`: import plugins first; read
    with ``cached=True``, so the read a scenario's validation made serves here, and
    ``self.checkpoint`` is that shared dict: read it, do not change it)."""

    def __init__(self, model_or_checkpoint: Union[str, Path, torch.nn.Module], layout, control_period: float = 0.01,
                 blend: float = 1.0, device: str = "cpu", model_name: Optional[str] = None):
        super().__init__()
        if isinstance(model_or_checkpoint, torch.nn.Module):
            model = model_or_checkpoint
            if model.config.num_taxels != layout.num_taxels:
                raise ValueError(f"model {model.config.name} has {model.config.num_taxels} nodes, layout "
                                 f"{layout.name} has {layout.num_taxels} taxels")
            self.checkpoint = None
        else:
            # the dict read by the scenario's validation, while the file is unchanged (shared: read only)
            model, self.checkpoint = load_checkpoint(model_or_checkpoint, layout, model_name, device, cached=True)
        if not 0.0 < blend <= 1.0:
            raise ValueError(f"blend must be in (0, 1], got {blend}")
        self.model = model.to(device).eval()
        self.device = torch.device(device)
        self._dtype = next((t.dtype for t in self.model.state_dict().values() if t.is_floating_point()),
                           torch.float32)
        # the GCN family: a snapshot with the normalisation folded in (the model must not change after this)
        self._plan = InferencePlan(self.model) if InferencePlan.supports(self.model) else None
        cpu32 = self.device.type == "cpu" and self._dtype == torch.float32
        self._numpy_plan = NumpyPlan(self._plan) if self._plan is not None and cpu32 else None  # batch 1 on a CPU
        self._forward = self._plan if self._plan is not None else self.model
        # what runs a tick: "numpy-plan", "plan" (the torch InferencePlan) or "model" (its forward)
        self.backend = "numpy-plan" if self._numpy_plan is not None else "plan" if self._plan is not None else "model"
        self.layout = layout
        self.control_period = float(control_period)
        self.blend = float(blend)
        n = layout.num_taxels
        self._n = n
        self._inputs32 = (np.empty((n, 3), np.float32), np.empty(NJ, np.float32), np.empty(6, np.float32))
        self._state = self.DeclareVectorInputPort("hand.state", 2 * NJ)
        self._tactile = self.DeclareVectorInputPort("hand.tactile", 3 * n)
        self._labels = self.DeclareVectorInputPort("labels", 6)
        self._proposal_index = self.DeclareDiscreteState(BasicVector(np.zeros(NJ)))
        self._status_index = self.DeclareDiscreteState(BasicVector(np.zeros(STATUS_SIZE)))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.control_period, 0.0, self._update)
        self.DeclareStateOutputPort("proposal", self._proposal_index)
        self.DeclareStateOutputPort("status", self._status_index)

    def predict(self, q: np.ndarray, tactile: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """One forward pass: q (16,), tactile (3N,) or (N, 3), labels (6,) -> (16,) rad."""
        if self._numpy_plan is not None:
            t, j, l = self._inputs32  # float32 buffers written in place (the rounding of astype)
            np.copyto(t, np.reshape(tactile, (self._n, 3)), casting="unsafe")
            np.copyto(j, np.reshape(q, NJ), casting="unsafe")
            np.copyto(l, np.reshape(labels, 6), casting="unsafe")
            return self._numpy_plan(t, j, l).astype(float)
        with torch.inference_mode():
            t = torch.as_tensor(np.asarray(tactile, np.float32).reshape(1, self._n, 3), device=self.device)
            j = torch.as_tensor(np.asarray(q, np.float32).reshape(1, NJ), device=self.device)
            l = torch.as_tensor(np.asarray(labels, np.float32).reshape(1, 6), device=self.device)
            return self._forward(t.to(self._dtype), j.to(self._dtype), l.to(self._dtype))[0].double().cpu().numpy()

    def _inputs(self, context):
        return (self._state.Eval(context)[:NJ], self._tactile.Eval(context), self._labels.Eval(context))

    def _initialize(self, context, discrete_state):
        proposal = np.zeros(NJ)
        if self._state.HasValue(context):
            q = self._state.Eval(context)[:NJ]
            if np.all(np.isfinite(q)):
                proposal = np.array(q, float)
            if self._tactile.HasValue(context) and self._labels.HasValue(context):
                q, tactile, labels = self._inputs(context)
                if all(np.all(np.isfinite(x)) for x in (q, tactile, labels)):
                    pred = self.predict(q, tactile, labels)
                    if np.all(np.isfinite(pred)):
                        proposal = pred
        discrete_state.get_mutable_vector(self._proposal_index).SetFromVector(proposal)

    def _update(self, context, discrete_state):
        last = context.get_discrete_state(self._proposal_index).get_value()
        status = np.array(context.get_discrete_state(self._status_index).get_value())
        q, tactile, labels = self._inputs(context)
        proposal, held = last, True
        # one finite sum vouches for every input (a NaN or inf makes it NaN or inf; an overflow is rechecked)
        if math.isfinite(float(_sum(q)) + float(_sum(tactile)) + float(_sum(labels))) \
                or all(np.isfinite(x).all() for x in (q, tactile, labels)):
            pred = self.predict(q, tactile, labels)
            status[STATUS_UPDATES] += 1
            if math.isfinite(_sum(pred)) or np.isfinite(pred).all():
                proposal, held = last + self.blend * (pred - last), False
        status[STATUS_HELD] = float(held)
        status[STATUS_HOLDS] += float(held)
        discrete_state.get_mutable_vector(self._proposal_index).SetFromVector(proposal)
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(status)


GcnPolicy = PolicySystem  # the name the GCN-only policy had


def policy_system(config: PolicyConfig, layout, control_period: float = 0.01) -> PolicySystem:
    """The policy a scenario's ``policy:`` describes: its plugins imported, torch's and numpy's
    BLAS threads set (``threads`` > 0), its checkpoint (or the shipped one) loaded. After
    :func:`learned_prior.config.validate_policy` of the same config the plugins are loaded
    already and the checkpoint's dict is the one validation read (one read, one CRC check)."""
    load_plugins(config.plugins)
    if config.threads > 0:
        torch.set_num_threads(int(config.threads))
        set_blas_threads(int(config.threads))
    return PolicySystem(str(policy_checkpoint(config)), layout, control_period, blend=config.blend)
