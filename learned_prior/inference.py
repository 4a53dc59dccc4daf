r"""``InferencePlan``: a model's forward with its normalisation folded into the weights, for the
policy's batch-1 tick, compiled from the model's own steps.

A plan is built from ``model.forward_steps()`` (:meth:`learned_prior.models.TactileJointModel.forward_steps`:
the steps the model's ``forward`` runs), not from a copy of the network: it walks the steps in
order and serves those of the form

    Standardize, GraphLayer* (DenseGCNConv), [Affine per node], Concat, Affine+, Output

with the last :class:`~learned_prior.models.Affine` without ReLU: the GCN family
(TactileJointModels whose graph layers are :class:`~learned_prior.models.DenseGCNConv`,
``conv: GCNConv``, the default) and the MLP (model-iv). :meth:`InferencePlan.supports` says
whether a model is served and :meth:`InferencePlan.refusal` why not; a model without
``forward_steps`` (a user's model), another graph convolution or another order of steps is
refused with a ValueError naming it, and runs its own forward.

A plan is a **snapshot**: it copies the steps' weights, normalisation buffers and propagation
adjacency when it is built and never reads the model again; build a new plan after the weights
change (training, ``load_state_dict``, ``set_normalization``). ``plan(tactile, joints,
labels)`` equals ``model(tactile, joints, labels)`` (radians) to float32 rounding (tested). It
is for inference: run it under ``torch.inference_mode()`` (the policy does); no gradient
reaches the model.

Exact folds (computed in float64, stored in the model's dtype), with X (N, 3) one sample's
tactile values, :math:`\hat A` the normalised adjacency and :math:`\mathbf 1` a column of ones:

- *Standardize into graph layer 0.* With :math:`X' = (X - \mathbf 1\mu^\top)
  \operatorname{diag}(1/\sigma)`,

  .. math:: \hat A X' W^\top + b = \hat A X (W \operatorname{diag}(1/\sigma))^\top
            + \big[\mathbf 1 b^\top - (\hat A\mathbf 1)(W (\mu/\sigma))^\top\big],

  a per-node bias (N, C_1), since the row sums :math:`\hat A\mathbf 1` differ between nodes.
  (With no graph layer, the same fold lands in the first FC layer's tactile columns, as for
  the joints.)
- *Concat's joint standardisation into the first FC layer.* With its joint columns
  :math:`W_j`, :math:`W_j (q - \mu_j)/\sigma_j + b = (W_j \operatorname{diag}(1/\sigma_j)) q
  + [b - W_j (\mu_j/\sigma_j)]`.
- *Output into the last FC layer.* :math:`\operatorname{diag}(s)(W x + b) + m
  = (\operatorname{diag}(s) W) x + (s \odot b + m)`, s, m the target's std and mean.

Per graph layer the product :math:`\hat A X W^\top` is taken on the narrower side: with
:math:`C_{in} \le C_{out}` (all of gcn-compact's layers) as :math:`(\hat A X) W^\top` with the
bias fused into one ``addmm``, otherwise as :math:`\hat A (X W^\top)` then ``add_`` of the
bias; ReLUs run in place where the step has one. The adjacency is the graph layers' step's,
the one the model multiplies by
(:meth:`~learned_prior.models.TactileJointModel.propagation_adjacency`: CSR with int32 indices
on a CPU, dense elsewhere). For B > 1 the graph layers hold the rows node-major, (node,
sample), so one product with :math:`\hat A` on the (N, B C) view covers every sample (the
trick of ``_propagate_sparse``); at B = 1 no reshaping is done at all. The per-node reduction
and the FC layers use ``F.linear`` with the (out, in) weights of ``nn.Linear`` (at batch 1
faster than ``addmm`` with a contiguous transposed copy).

Compiled form (what :class:`~learned_prior.numpy_inference.NumpyPlan` reads): ``layers``, per
graph layer ``(W^T (C_in, C_out), bias (C_out,) or (N, C_out), propagate_first, relu)``;
``reduce``, ``(W (out, in), b, relu)`` or None; ``head``, per FC layer ``(W, b, relu)``;
``adjacency``; ``use_labels``, ``residual``, ``name``.
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import torch
import torch.nn.functional as F

from learned_prior.models import Affine, Concat, DenseGCNConv, GraphLayer, Output, Standardize


class InferencePlan:
    """``model``'s forward (eval mode), compiled from a snapshot of its steps; see the module docstring."""

    @staticmethod
    def refusal(model: torch.nn.Module) -> Optional[str]:
        """None when a plan serves ``model``, else why not (one line naming the model and the step)."""
        try:
            _served_form(_steps_of(model), _name_of(model))
        except ValueError as error:
            return str(error)
        return None

    @staticmethod
    def supports(model: torch.nn.Module) -> bool:
        """True when a plan serves ``model``: :meth:`refusal` is None."""
        return InferencePlan.refusal(model) is None

    def __init__(self, model: torch.nn.Module):
        name = _name_of(model)
        steps = _steps_of(model)
        graph_layers, node, concat, head, output = _served_form(steps, name)
        if model.training:
            raise ValueError("build an InferencePlan from a model in eval mode")
        standardize = steps[0]
        self.name, self.residual = concat.name, output.residual
        self.use_labels = concat.labels > 0
        dtype = standardize.mean.dtype
        mu, sigma = _f64(standardize.mean), _f64(standardize.std)
        self.adjacency, self.layers, self.reduce = None, [], None
        if graph_layers:
            self.adjacency = adj = graph_layers[0].graph.clone()  # outside inference mode: a normal tensor
            for i, step in enumerate(graph_layers):
                w, b = _f64(step.conv.weight), _f64(step.conv.bias)
                if i == 0:  # Standardize folded in: a per-node bias (N, C_1)
                    dense = adj.to_dense() if adj.layout == torch.sparse_csr else adj
                    row_sums = _f64(dense).sum(1, keepdim=True)  # A_hat 1, (N, 1)
                    w, b = w / sigma, b - row_sums * (w @ (mu / sigma))
                c_out, c_in = w.shape
                self.layers.append((w.t().contiguous().to(dtype), b.to(dtype), c_in <= c_out, step.relu))
            if node is not None:  # (out, in) for F.linear: 112 -> 8 in ~half addmm's time
                self.reduce = (_f64(node.linear.weight).to(dtype), _f64(node.linear.bias).to(dtype), node.relu)
        # the first FC layer sees scale * x - shift, column by column (x: Concat's raw inputs)
        first = head[0].linear
        joint_count = concat.joints_mean.numel()
        tactile_columns = first.in_features - joint_count - concat.labels
        scale = torch.ones(first.in_features, dtype=torch.float64, device=mu.device)
        shift = torch.zeros_like(scale)
        if not graph_layers:  # Standardize folded in too; node-major: channel c of taxel k is column 3k + c
            scale[:tactile_columns] = (1 / sigma).repeat(tactile_columns // sigma.numel())
            shift[:tactile_columns] = (mu / sigma).repeat(tactile_columns // sigma.numel())
        joints = slice(tactile_columns, tactile_columns + joint_count)
        scale[joints] = 1 / _f64(concat.joints_std)
        shift[joints] = _f64(concat.joints_mean) * scale[joints]
        self.head: List[Tuple[torch.Tensor, torch.Tensor, bool]] = []
        for i, step in enumerate(head):
            linear = step.linear
            if i == 0 and len(head) > 1:  # only the normalised columns change: fold those in float64
                self.head.append(_fold_columns(linear, scale, shift, dtype) + (step.relu,))  # (model-i's FC1: 1.4 GB)
                continue
            w, b = _f64(linear.weight), _f64(linear.bias)
            if i == 0:
                w, b = w * scale, b - w @ shift
            if i == len(head) - 1:  # Output folded in
                std, mean = _f64(output.std), _f64(output.mean)
                w, b = std[:, None] * w, std * b + mean
            self.head.append((w.to(dtype), b.to(dtype), step.relu))

    def __call__(self, tactile: torch.Tensor, joints: torch.Tensor,
                 labels: Optional[torch.Tensor] = None) -> torch.Tensor:
        """tactile (B, N, 3) N, joints (B, 16) rad, labels (B, 6) 0/1 -> (B, 16) rad."""
        b, n = tactile.shape[:2]
        if self.layers:
            adj = self.adjacency
            if b == 1:
                h, propagate = tactile[0], lambda x: torch.mm(adj, x)
            else:  # rows (node, sample): A_hat multiplies every sample's columns at once
                h = tactile.transpose(0, 1).reshape(n * b, -1)
                propagate = lambda x: torch.mm(adj, x.view(n, -1)).view(n * b, -1)
            for wt, bias, propagate_first, relu in self.layers:
                if b > 1 and bias.dim() == 2:  # the per-node bias, one row per (node, sample)
                    bias = bias.repeat_interleave(b, 0)
                h = torch.addmm(bias, propagate(h), wt) if propagate_first else propagate(torch.mm(h, wt)).add_(bias)
                if relu:
                    h.relu_()
            if self.reduce is not None:
                w, bias, relu = self.reduce
                h = F.linear(h, w, bias)
                if relu:
                    h.relu_()
            h = h.view(1, -1) if b == 1 else h.view(n, b, -1).transpose(0, 1).reshape(b, -1)
        else:
            h = tactile.reshape(b, -1)
        parts = [h, joints]
        if self.use_labels:
            if labels is None:
                raise ValueError(f"{self.name} was built with labels: pass labels (B, 6)")
            parts.append(labels.to(h.dtype))
        x = torch.cat(parts, 1)
        for w, bias, relu in self.head:
            x = F.linear(x, w, bias)
            if relu:
                x.relu_()
        return x + joints if self.residual else x


def _name_of(model) -> str:
    return f"{type(model).__name__} {getattr(getattr(model, 'config', None), 'name', '')!r}"


def _steps_of(model) -> tuple:
    """``model.forward_steps()`` (each graph layer carries the adjacency the model multiplies
    by); ValueError for a model without them."""
    forward_steps = getattr(model, "forward_steps", None)
    if not callable(forward_steps):
        raise ValueError(f"no InferencePlan for {_name_of(model)}: it does not state its forward as steps "
                         f"(forward_steps, learned_prior.models); it runs its own forward")
    with torch.no_grad():
        return tuple(forward_steps())


def _served_form(steps, name: str):
    """(graph layers, per-node Affine or None, Concat, head Affines, Output) of ``steps``, or a
    ValueError naming the first step out of the served form (see the module docstring)."""
    def refuse(i, why):
        step = steps[i] if i < len(steps) else None
        what = "the end" if step is None else f"step {i} {type(step).__name__}"
        if isinstance(step, (GraphLayer, Affine)):
            what += f" ({type(step[0]).__name__})"
        raise ValueError(f"no InferencePlan for {name}: {what}: {why}; it runs its own forward")

    if not steps or not isinstance(steps[0], Standardize):
        refuse(0, "expected Standardize first")
    i = 1
    graph_layers = []
    while i < len(steps) and isinstance(steps[i], GraphLayer):
        step = steps[i]
        if type(step.conv) is not DenseGCNConv or step.conv.bias is None:
            refuse(i, "a plan serves DenseGCNConv graph layers with a bias (conv: GCNConv without options)")
        if graph_layers and step.graph is not graph_layers[0].graph:
            refuse(i, "every graph layer must propagate with the same adjacency")
        graph_layers.append(step)
        i += 1
    node = None
    if graph_layers and i < len(steps) and isinstance(steps[i], Affine):
        node = steps[i]
        i += 1
    if i >= len(steps) or not isinstance(steps[i], Concat):
        refuse(i, "expected Concat after the graph layers and at most one per-node Affine")
    concat = steps[i]
    i += 1
    head = []
    while i < len(steps) and isinstance(steps[i], Affine):
        head.append(steps[i])
        i += 1
    if not head:
        refuse(i, "expected at least one Affine after Concat")
    if i != len(steps) - 1 or not isinstance(steps[i], Output):
        refuse(i, "expected Output last, right after the FC layers")
    if head[-1].relu:
        refuse(i - 1, "the last FC layer has a ReLU, so Output cannot be folded into it")
    for k, step in enumerate(steps):
        if isinstance(step, Affine) and (not isinstance(step.linear, torch.nn.Linear) or step.linear.bias is None):
            refuse(k, "a plan serves Affine steps of nn.Linear layers with a bias")
    return graph_layers, node, concat, head, steps[i]


def _fold_columns(linear: torch.nn.Linear, scale: torch.Tensor, shift: torch.Tensor, dtype):
    """``(W diag(scale), b - W shift)`` for a layer whose input is ``scale * x - shift``: the
    columns with scale 1 and shift 0 are copied as they are, the others computed in float64."""
    columns = torch.nonzero((scale != 1) | (shift != 0)).flatten()
    w = linear.weight.detach().to(dtype, copy=True)
    part = _f64(w[:, columns])
    b = _f64(linear.bias) - part @ shift[columns]
    w[:, columns] = (part * scale[columns]).to(dtype)
    return w, b.to(dtype)


def _f64(t: torch.Tensor) -> torch.Tensor:
    """A float64 copy (the folds' precision; never the model's own storage)."""
    return t.detach().to(torch.float64, copy=True)
