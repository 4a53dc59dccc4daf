r"""``InferencePlan``: a :class:`~learned_prior.models.TactileJointModel`'s forward with its
normalisation folded into the weights, for the policy's batch-1 tick.

It serves the GCN family: TactileJointModels whose graph layers are
:class:`~learned_prior.models.DenseGCNConv` (``conv: GCNConv``, the default) and the MLP
(model-iv); :meth:`InferencePlan.supports` says which. Other models (another graph
convolution, a user's model) run their own forward.

A plan is a **snapshot**: it copies the model's weights, normalisation buffers and
propagation adjacency when it is built and never reads the model again; build a new plan after
the weights change (training, ``load_state_dict``, ``set_normalization``). ``plan(tactile,
joints, labels)`` equals ``model(tactile, joints, labels)`` (radians) to float32 rounding. It
is for inference: run it under ``torch.inference_mode()`` (the policy does); no gradient
reaches the model.

Exact folds (computed in float64, stored in the model's dtype), with X (N, 3) one sample's
tactile values, :math:`\hat A` the normalised adjacency and :math:`\mathbf 1` a column of ones:

- *Tactile normalisation into graph layer 0.* With :math:`X' = (X - \mathbf 1\mu^\top)
  \operatorname{diag}(1/\sigma)`,

  .. math:: \hat A X' W^\top + b = \hat A X (W \operatorname{diag}(1/\sigma))^\top
            + \big[\mathbf 1 b^\top - (\hat A\mathbf 1)(W (\mu/\sigma))^\top\big],

  a per-node bias (N, C_1), since the row sums :math:`\hat A\mathbf 1` differ between nodes.
  (An MLP has the same fold in the first FC layer's tactile columns, as for the joints.)
- *Joint normalisation into the first FC layer.* With its joint columns :math:`W_j`,
  :math:`W_j (q - \mu_j)/\sigma_j + b = (W_j \operatorname{diag}(1/\sigma_j)) q
  + [b - W_j (\mu_j/\sigma_j)]`.
- *Output de-normalisation into the last FC layer.* :math:`\operatorname{diag}(s)(W x + b) + m
  = (\operatorname{diag}(s) W) x + (s \odot b + m)`, s, m the target's std and mean.

Per graph layer the product :math:`\hat A X W^\top` is taken on the narrower side: with
:math:`C_{in} \le C_{out}` (all of gcn-compact's layers) as :math:`(\hat A X) W^\top` with the
bias fused into one ``addmm``, otherwise as :math:`\hat A (X W^\top)` then ``add_`` of the
bias; ReLUs run in place. The adjacency is the one the model multiplies by under
``torch.inference_mode()`` (:meth:`~learned_prior.models.TactileJointModel.propagation_adjacency`:
CSR with int32 indices on a CPU, dense elsewhere). For B > 1 the graph layers hold the rows
node-major, (node, sample), so one product with :math:`\hat A` on the (N, B C) view covers every
sample (the trick of ``_propagate_sparse``); at B = 1 no reshaping is done at all. The per-node
reduction and the FC layers use ``F.linear`` with the (out, in) weights of ``nn.Linear`` (at
batch 1 faster than ``addmm`` with a contiguous transposed copy).
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import torch
import torch.nn.functional as F

from learned_prior.models import TactileJointModel


class InferencePlan:
    """``model``'s forward (eval mode) from a snapshot of its weights; see the module docstring."""

    @staticmethod
    def supports(model: torch.nn.Module) -> bool:
        """True for a TactileJointModel with DenseGCNConv graph layers, or none (the MLP)."""
        return isinstance(model, TactileJointModel) and model.config.dense_gcn

    def __init__(self, model: TactileJointModel):
        if not self.supports(model):
            raise ValueError(f"an InferencePlan serves TactileJointModels with GCNConv layers, not "
                             f"{type(model).__name__} {getattr(model.config, 'name', '')!r}")
        if model.training:
            raise ValueError("build an InferencePlan from a model in eval mode")
        cfg = model.config
        self.use_labels, self.name, self.residual = cfg.use_labels, cfg.name, cfg.residual
        dtype = model.tactile_mean.dtype
        mu, sigma = _f64(model.tactile_mean), _f64(model.tactile_std)
        self.adjacency, self.layers, self.reduce = None, [], None
        if cfg.gcn:
            with torch.inference_mode():
                self.adjacency = model.propagation_adjacency()
            self.adjacency = self.adjacency.clone()  # outside inference mode: a normal tensor
            for i, conv in enumerate(model.convs):
                w, b = _f64(conv.weight), _f64(conv.bias)
                if i == 0:
                    row_sums = _f64(model.adjacency).sum(1, keepdim=True)  # A_hat 1, (N, 1)
                    w, b = w / sigma, b - row_sums * (w @ (mu / sigma))  # per-node bias (N, C_1)
                c_out, c_in = w.shape
                self.layers.append((w.t().contiguous().to(dtype), b.to(dtype), c_in <= c_out))
            if model.reduce is not None:  # (out, in) for F.linear: 112 -> 8 in ~half addmm's time
                self.reduce = (_f64(model.reduce.weight).to(dtype), _f64(model.reduce.bias).to(dtype))
        # the first FC layer sees scale * x - shift, column by column
        scale = torch.ones(cfg.head_inputs, dtype=torch.float64, device=mu.device)
        shift = torch.zeros_like(scale)
        tactile_columns = cfg.num_taxels * cfg.node_features
        if not cfg.gcn:  # node-major flattening: channel c of taxel k is column 3k + c
            scale[:tactile_columns] = (1 / sigma).repeat(cfg.num_taxels)
            shift[:tactile_columns] = (mu / sigma).repeat(cfg.num_taxels)
        joints = slice(tactile_columns, tactile_columns + cfg.num_joints)
        scale[joints] = 1 / _f64(model.joints_std)
        shift[joints] = _f64(model.joints_mean) * scale[joints]
        linears = [m for m in model.head if isinstance(m, torch.nn.Linear)]
        self.head: List[Tuple[torch.Tensor, torch.Tensor]] = []
        for i, linear in enumerate(linears):
            if i == 0 and len(linears) > 1:  # only the normalised columns change: fold those in float64
                self.head.append(_fold_columns(linear, scale, shift, dtype))  # (model-i's FC1: 1.4 GB)
                continue
            w, b = _f64(linear.weight), _f64(linear.bias)
            if i == 0:
                w, b = w * scale, b - w @ shift
            if i == len(linears) - 1:
                std, mean = _f64(model.target_std), _f64(model.target_mean)
                w, b = std[:, None] * w, std * b + mean
            self.head.append((w.to(dtype), b.to(dtype)))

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
            for wt, bias, propagate_first in self.layers:
                if b > 1 and bias.dim() == 2:  # the per-node bias, one row per (node, sample)
                    bias = bias.repeat_interleave(b, 0)
                h = torch.addmm(bias, propagate(h), wt) if propagate_first else propagate(torch.mm(h, wt)).add_(bias)
                h.relu_()
            if self.reduce is not None:
                h = F.linear(h, *self.reduce).relu_()
            h = h.view(1, -1) if b == 1 else h.view(n, b, -1).transpose(0, 1).reshape(b, -1)
        else:
            h = tactile.reshape(b, -1)
        parts = [h, joints]
        if self.use_labels:
            if labels is None:
                raise ValueError(f"{self.name} was built with labels: pass labels (B, 6)")
            parts.append(labels.to(h.dtype))
        x = torch.cat(parts, 1)
        last = len(self.head) - 1
        for i, (w, bias) in enumerate(self.head):
            x = F.linear(x, w, bias)
            if i < last:
                x.relu_()
        return x + joints if self.residual else x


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
