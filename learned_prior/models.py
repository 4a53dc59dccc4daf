"""The paper's networks (Table I) and a compact one, by name.

Every model maps one sample ``(tactile (B, N, 3), joints (B, 16), labels (B, 6))`` to the
joint vector 10 steps (0.1 s) ahead ``(B, 16)``, rad. ReLU follows every layer but the output
layer; no pooling, no dropout (Sec. IV-B).

=============  ===============================  ==========================================
name           tactile path                     head (after concatenating joints, labels)
=============  ===============================  ==========================================
model-i        GCN 3-14-28-56-112-112-112       FC 8000-1000-120-50, out 16
model-ii       GCN 3-14-28-56-112               FC 8000-1000-120-50, out 16
model-iii      GCN 3-14-28-56                   FC 8000-1000-120-50, out 16
model-iv       none (raw 3N values)             FC 1500-3000-1500-700-350-100-50, out 16
gcn-compact    GCN as model-i, then a per-node  FC 512-120-50, out 16
               linear 112 -> 8 (shared weights)
gcn-lite       GCN 3-8-16-16-32-32-32, then a   FC 256-64, out 16
               per-node linear 32 -> 4
=============  ===============================  ==========================================

GCN models flatten the last graph layer's node features (N x C, node-major) and concatenate
the 16 joint angles and the 6 labels before the first FC layer (Table I's "Input to FC");
model-iv concatenates the raw 3N tactile values, the joints and the labels. With
``use_labels=False`` (the paper's no-label ablation, Sec. V-C) the 6 label inputs are dropped:
the first layer has 6 fewer inputs and the labels passed to ``forward`` are ignored.

**The FC input size.** Table I gives 45,472 tactile features for models I and II and 22,736
for model III, i.e. 406 x 112 and 406 x 56: 406 nodes, although the paper's own sensor count
is 384 (4 x 24 + 18 x 16, Sec. III-A) and Table I's "Input to Conv" says 384 chips x 3 axes.
406 = 384 + 22 = 384 + 16 joints + 6 labels, so the likeliest reading is that the authors'
graph carried the 22 non-tactile inputs as extra nodes (or the count is a slip); the same table
lists the joints and labels *separately* as FC inputs, which is what is built here. With the
paper-384 layout the FC input is therefore 384 x 112 + 16 + 6 = 43,030 (models I, II) and
384 x 56 + 22 = 21,526 (model III); the first FC layer of model I has 43,030 x 8,000 = 344 M
weights (1.38 GB in fp32) and model I 352 M parameters in all. Sizes follow the layout's N
(xela-368: 368 x 112 + 22).

**Graph layers.** ``conv`` names the graph convolution of every graph layer.
``"GCNConv"`` (the default) with no ``conv_options`` is :class:`DenseGCNConv`: PyG's ``GCNConv``
computed with a normalised adjacency matrix, ``A_hat @ (X @ W^T) + b``, batched over (B, N, C);
it equals PyG's output to 1e-5 (tested). ``A_hat`` is kept dense (the ``adjacency`` buffer, what
training differentiates through); when autograd is off on a CPU (``torch.inference_mode()`` or
``torch.no_grad()``: validation) the layers multiply by the same matrix in CSR form instead
(1,750 non-zeros of 147,456 at N = 384; built from the buffer and cached), the same sums over
each node's neighbours without the zeros (equal to the dense result in float32 in the checks
made); the policy's tick runs these models through
:class:`learned_prior.inference.InferencePlan`, compiled from the model's steps. Any other
name, or ``GCNConv`` with options, is a ``torch_geometric.nn`` convolution taking ``(x,
edge_index)``, built as
``Conv(C_in, C_out, **conv_options)`` (e.g. ``GraphConv``, ``ChebConv`` with ``{K: 3}``,
``GATConv``, ``SAGEConv``; :mod:`learned_prior.pyg_layers`) over the edges of the same
``adjacency`` buffer (its non-zero off-diagonal entries, so a checkpoint's stored graph is the
one used) with PyG's own normalisation; a batch runs as one disjoint union of B copies of the
graph. The ReLU after each layer and everything after the graph layers are the same for every
``conv``.

**Normalisation.** Inputs and the target are standardised inside the model with buffers
(``tactile_mean/std`` per channel (3,), ``joints_mean/std`` and ``target_mean/std`` per joint
(16,)), set from the training split by :meth:`TactileJointModel.set_normalization` and saved in
the state dict; labels (0/1) pass unchanged. ``forward`` returns radians;
``forward_normalized`` returns the standardised prediction (what training's MSE is taken on).
Standard deviations are floored (tactile 1e-3 N, joints 1e-3 rad) so a channel that never
moved in the training data does not blow up at run time.

**The forward, once.** :meth:`TactileJointModel.forward_steps` states the forward pass as a
sequence of steps (:class:`Standardize`, :class:`GraphLayer`, :class:`Affine`,
:class:`Concat`, :class:`Output`; each holds its maths and runs it in torch): ``forward`` runs
them in order (:func:`run_steps`), ``forward_normalized`` all but the last, and the batch-1
plans (:mod:`learned_prior.inference`, :mod:`learned_prior.numpy_inference`) are compiled
from the same steps, so no second copy of the network's maths exists.

:data:`MODELS` holds the presets above by name (registered under the same names in
:mod:`learned_prior.registry`, whose :func:`~learned_prior.registry.build_model` builds any
registered model for a layout); :func:`model_config` is a preset's config;
:func:`count_parameters` counts a config's parameters without allocating it (model I would take
1.4 GB); :func:`describe_models` is the plain-data summary for ``hybrid-ctrl info``.
:class:`NormalizedModel` is the normalisation buffers and ``set_normalization`` for any policy
model to build on.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple, Union

import torch
from torch import nn

from learned_prior.graph import build_graph
from plant.skin_layout import load_layout

NUM_JOINTS = 16
NUM_LABELS = 6
TACTILE_CHANNELS = 3
HORIZON = 10  # steps of 10 ms ahead
STD_FLOOR = {"tactile": 1e-3, "joints": 1e-3, "target": 1e-3}
DEFAULT_CONV = "GCNConv"


@dataclass(frozen=True)
class ModelConfig:
    """One architecture. ``gcn`` empty -> an MLP on the raw tactile values.

    ``conv``: the graph convolution by name (see the module docstring); ``conv_options``:
    keyword arguments of that convolution's constructor (e.g. ``{"K": 3}`` for ``ChebConv``).
    ``residual``: the network predicts the standardised offset of the target from the measured
    joints, ``(q_ahead - q - target_mean) / target_std``, and the model returns ``q`` plus it;
    the target statistics are then those of the offset (see ``docs/policy.md``)."""

    name: str
    gcn: Tuple[int, ...] = ()
    fc: Tuple[int, ...] = ()
    node_reduction: int = 0  # > 0: a per-node linear C_last -> node_reduction before flattening
    use_labels: bool = True
    num_taxels: int = 384
    in_channels: int = TACTILE_CHANNELS
    num_joints: int = NUM_JOINTS
    num_labels: int = NUM_LABELS
    horizon: int = HORIZON
    description: str = ""
    conv: str = DEFAULT_CONV
    conv_options: Dict[str, object] = field(default_factory=dict, hash=False)
    residual: bool = False  # predict target - joints (standardised), add the joints back

    @property
    def kind(self) -> str:
        return "gcn" if self.gcn else "mlp"

    @property
    def dense_gcn(self) -> bool:
        """True when the graph layers are :class:`DenseGCNConv` (``GCNConv`` without options)."""
        return self.conv == DEFAULT_CONV and not self.conv_options

    @property
    def node_features(self) -> int:
        """Channels per node entering the head (after the optional reduction)."""
        if not self.gcn:
            return self.in_channels
        return self.node_reduction or self.gcn[-1]

    @property
    def head_inputs(self) -> int:
        """Size of the first FC layer's input."""
        return self.num_taxels * self.node_features + self.num_joints + (self.num_labels if self.use_labels else 0)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["gcn"], d["fc"] = list(self.gcn), list(self.fc)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in d.items() if k in known}
        d["gcn"], d["fc"] = tuple(int(x) for x in d.get("gcn", ())), tuple(int(x) for x in d.get("fc", ()))
        d["conv_options"] = dict(d.get("conv_options") or {})
        return cls(**d)


PAPER_FC = (8000, 1000, 120, 50)
MODELS: Dict[str, ModelConfig] = {
    "model-i": ModelConfig("model-i", (14, 28, 56, 112, 112, 112), PAPER_FC,
                           description="Table I Model I: 6 graph layers, FC 8000-1000-120-50"),
    "model-ii": ModelConfig("model-ii", (14, 28, 56, 112), PAPER_FC,
                            description="Table I Model II: 4 graph layers, FC 8000-1000-120-50"),
    "model-iii": ModelConfig("model-iii", (14, 28, 56), PAPER_FC,
                             description="Table I Model III: 3 graph layers, FC 8000-1000-120-50"),
    "model-iv": ModelConfig("model-iv", (), (1500, 3000, 1500, 700, 350, 100, 50),
                            description="Table I Model IV: MLP on the raw tactile values"),
    "gcn-compact": ModelConfig("gcn-compact", (14, 28, 56, 112, 112, 112), (512, 120, 50), node_reduction=8,
                               description="Model I's graph layers, per-node 112->8, FC 512-120-50 "
                                           "(real-time on a CPU)"),
    "gcn-lite": ModelConfig("gcn-lite", (8, 16, 16, 32, 32, 32), (256, 64), node_reduction=4,
                            description="6 narrower graph layers, per-node 32->4, FC 256-64 (the loop's "
                                        "policy: an eighth of gcn-compact's multiply-adds)"),
}


def model_config(name: str, num_taxels: int = 384, use_labels: bool = True, **overrides) -> ModelConfig:
    """The registered config ``name`` sized for ``num_taxels`` nodes (``overrides`` replace fields)."""
    if name not in MODELS:
        raise KeyError(f"no model named {name!r}; known: {', '.join(MODELS)}")
    return dataclasses.replace(MODELS[name], num_taxels=int(num_taxels), use_labels=bool(use_labels), **overrides)


# ----------------------------------------------------------------------------- layers


class DenseGCNConv(nn.Module):
    r"""Graph convolution of Kipf & Welling with a dense normalised adjacency.

    .. math::
        X' = \hat{D}^{-1/2} \hat{A} \hat{D}^{-1/2} X W^\top + b, \qquad \hat{A} = A + I,
        \; \hat{D}_{ii} = \textstyle\sum_j \hat{A}_{ij}

    (the paper's Eq. 2 before the activation). The caller passes the normalised adjacency
    ``adj`` = :math:`\hat{D}^{-1/2}\hat{A}\hat{D}^{-1/2}` (:func:`learned_prior.graph.normalized_adjacency`);
    the result equals ``torch_geometric.nn.GCNConv(in_channels, out_channels)`` with the same
    ``lin.weight`` and ``bias`` (glorot weight, zero bias at reset, as PyG).

    Args:
        in_channels: C_in, features per node.
        out_channels: C_out.
        bias: add a learnable bias b (C_out,).

    Shapes:
        - x: (B, N, C_in) or (N, C_in)
        - adj: (N, N), shared by the batch: dense, or a sparse CSR tensor (same result, no
          autograd through ``adj``)
        - output: (B, N, C_out) or (N, C_out)
    """

    def __init__(self, in_channels: int, out_channels: int, bias: bool = True):
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        if self.weight.is_meta:
            return
        nn.init.xavier_uniform_(self.weight)  # PyG's "glorot"
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def forward(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        h = torch.matmul(x, self.weight.t())
        out = _propagate_sparse(adj, h) if adj.layout == torch.sparse_csr else torch.matmul(adj, h)
        return out + self.bias if self.bias is not None else out

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}"


def _propagate_sparse(adj: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    """``adj @ h`` for a sparse CSR ``adj`` (N, N) and h (N, C) or (B, N, C)."""
    if h.dim() == 2:
        return torch.mm(adj, h)
    b, n, c = h.shape
    if b == 1:
        return torch.mm(adj, h[0]).unsqueeze(0)
    out = torch.mm(adj, h.transpose(0, 1).reshape(n, b * c))  # every sample's columns side by side
    return out.reshape(n, b, c).transpose(0, 1)


def graph_layer(conv: str, in_channels: int, out_channels: int, options: Optional[dict] = None) -> nn.Module:
    """One graph layer C_in -> C_out: :class:`DenseGCNConv` for ``GCNConv`` without options,
    else the ``torch_geometric.nn`` convolution ``conv`` (:class:`learned_prior.pyg_layers.PygGraphLayer`).

    The first takes ``(x, A_hat)``, the second ``(x, edge_index)``."""
    if conv == DEFAULT_CONV and not options:
        return DenseGCNConv(in_channels, out_channels)
    # torch_geometric takes seconds to import: only a model with such layers needs it
    from learned_prior.pyg_layers import PygGraphLayer

    return PygGraphLayer(conv, in_channels, out_channels, **(options or {}))


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers through ``sizes``, ReLU after every one but the last."""
    layers = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


# ----------------------------------------------------------------------------- the forward as steps


class Standardize(NamedTuple):
    r"""Step ``h <- (h - mean) / std``, per channel (the last axis): the tactile input's
    standardisation. mean, std (C,)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __call__(self, h, joints, labels):
        return (h - self.mean) / self.std


class GraphLayer(NamedTuple):
    r"""Step ``h <- act(conv(h, graph))``: h (B, N, C_in) or (N, C_in) -> (.., N, C_out); act
    is ReLU (``relu``) or the identity. ``graph``: what ``conv`` takes, the propagation
    adjacency :math:`\hat A` (N, N) for :class:`DenseGCNConv` (dense or CSR), the edges (2, E)
    for a :class:`~learned_prior.pyg_layers.PygGraphLayer`."""

    conv: nn.Module
    graph: torch.Tensor
    relu: bool = True

    def __call__(self, h, joints, labels):
        h = self.conv(h, self.graph)
        return torch.relu(h) if self.relu else h


class Affine(NamedTuple):
    r"""Step ``h <- act(h W^T + b)`` over the last axis (``linear``: an ``nn.Linear``); before
    :class:`Concat` it acts per node with shared weights, after it on the whole vector."""

    linear: nn.Linear
    relu: bool

    def __call__(self, h, joints, labels):
        h = self.linear(h)
        return torch.relu(h) if self.relu else h


class Concat(NamedTuple):
    r"""Step ``h <- [flatten(h), (q - mean) / std, labels]``: the node features (B, N, C)
    flattened node-major (channel c of node k is column C k + c), the standardised joints q
    (B, J) and, when ``labels`` > 0, that many label inputs (B, L), 0/1, unchanged.
    ``name``: the model's, for the error when labels are needed but not given."""

    joints_mean: torch.Tensor
    joints_std: torch.Tensor
    labels: int
    name: str

    def __call__(self, h, joints, labels):
        parts = [h.reshape(h.shape[0], -1), (joints - self.joints_mean) / self.joints_std]
        if self.labels:
            if labels is None:
                raise ValueError(f"{self.name} was built with labels: pass labels (B, {self.labels})")
            parts.append(labels.to(h.dtype))
        return torch.cat(parts, dim=1)


class Output(NamedTuple):
    r"""Step ``y <- h * std + mean``, plus the measured joints q with ``residual``: the
    standardised prediction back to radians. std, mean (J,)."""

    std: torch.Tensor
    mean: torch.Tensor
    residual: bool

    def __call__(self, h, joints, labels):
        out = h * self.std + self.mean
        return out + joints if self.residual else out


Step = Union[Standardize, GraphLayer, Affine, Concat, Output]


def run_steps(steps: Sequence[Step], tactile: torch.Tensor, joints: Optional[torch.Tensor] = None,
              labels: Optional[torch.Tensor] = None) -> torch.Tensor:
    """``h = tactile``, then ``h = step(h, joints, labels)`` for each step in order."""
    h = tactile
    for step in steps:
        h = step(h, joints, labels)
    return h


# ----------------------------------------------------------------------------- models


class NormalizedModel(nn.Module):
    """Input and target standardisation with buffers, for any policy model to build on.

    Buffers ``tactile_mean/std`` (C,), ``joints_mean/std`` and ``target_mean/std`` (J,), mean 0
    and std 1 until :meth:`set_normalization` sets them from the training split (the training
    entry point calls it before the first step); they are in the state dict, hence in every
    checkpoint. A subclass standardises its inputs with them and maps its standardised
    prediction back to radians with ``target_std`` and ``target_mean``."""

    def __init__(self, tactile_channels: int = TACTILE_CHANNELS, num_joints: int = NUM_JOINTS):
        super().__init__()
        for name, size in (("tactile", tactile_channels), ("joints", num_joints), ("target", num_joints)):
            self.register_buffer(f"{name}_mean", torch.zeros(size))
            self.register_buffer(f"{name}_std", torch.ones(size))

    @torch.no_grad()
    def set_normalization(self, tactile: torch.Tensor, joints: torch.Tensor, target: torch.Tensor) -> dict:
        """Set the buffers from training arrays: tactile (n, N, 3), joints (n, 16), target (n, 16)."""
        stats = normalization_stats(tactile, joints, target)
        for key, value in stats.items():
            getattr(self, key).copy_(value)
        return stats

    def normalization(self) -> Dict[str, torch.Tensor]:
        return {f"{k}_{s}": getattr(self, f"{k}_{s}").detach().cpu().clone()
                for k in ("tactile", "joints", "target") for s in ("mean", "std")}


class TactileJointModel(NormalizedModel):
    """A GCN (``config.gcn`` non-empty) or MLP from (tactile, joints, labels) to joints ahead.

    ``graph``: the layout's :class:`~learned_prior.graph.TaxelGraph` or its normalised adjacency
    (N, N); None leaves a zero placeholder (``load_state_dict`` fills it). Shapes: tactile
    (B, N, 3) newtons (s1, s2, f_n per taxel), joints (B, 16) rad, labels (B, 6) 0/1 (ignored
    with ``use_labels=False``); output (B, 16) rad."""

    def __init__(self, config: ModelConfig, graph=None):
        super().__init__(config.in_channels, config.num_joints)
        self.config = config
        n = config.num_taxels
        if config.gcn:
            adjacency = getattr(graph, "normalized", graph)  # a TaxelGraph or its A_hat
            if adjacency is None:  # placeholder, e.g. filled by load_state_dict
                adjacency = torch.zeros(n, n)
            if tuple(adjacency.shape) != (n, n):
                raise ValueError(f"adjacency is {tuple(adjacency.shape)}, expected ({n}, {n})")
            self.register_buffer("adjacency", adjacency.detach().clone().float())
            channels = (config.in_channels,) + tuple(config.gcn)
            self.convs = nn.ModuleList(graph_layer(config.conv, a, b, config.conv_options)
                                       for a, b in zip(channels, channels[1:]))
            self.reduce = nn.Linear(config.gcn[-1], config.node_reduction) if config.node_reduction else None
        else:
            self.convs = nn.ModuleList()
            self.reduce = None
        self.head = _mlp((config.head_inputs,) + tuple(config.fc) + (config.num_joints,))

    # forward -------------------------------------------------------------------------------

    def forward_steps(self) -> Tuple[Step, ...]:
        r"""The forward pass as data, in order: what :meth:`forward` runs (:func:`run_steps`)
        and what the batch-1 plans compile (:class:`learned_prior.inference.InferencePlan`)::

            Standardize(tactile_mean, tactile_std)        h = (X - mu_t) / sigma_t       (B, N, 3)
            GraphLayer(conv_l, graph, relu)  per layer     h = ReLU(conv_l(h, graph))     (B, N, C_l)
            Affine(reduce, relu)             if any        h = ReLU(h W_r^T + b_r) per node
            Concat(joints_mean, joints_std, L, name)       x = [flat(h), (q - mu_q) / sigma_q, labels]
            Affine(head_i, relu)             per layer     x = ReLU(x W_i^T + b_i), the last without ReLU
            Output(target_std, target_mean, residual)      y = x sigma_y + mu_y (+ q)

        ``graph`` is :meth:`propagation_adjacency` for ``DenseGCNConv`` layers, else
        :meth:`edge_index`; ReLU follows a head layer where ``head`` has an ``nn.ReLU`` after
        it. The steps hold the current modules and buffers (made at each call, nothing copied)."""
        cfg = self.config
        steps: List[Step] = [Standardize(self.tactile_mean, self.tactile_std)]
        if cfg.gcn:
            graph = self.propagation_adjacency() if cfg.dense_gcn else self.edge_index()
            steps += [GraphLayer(conv, graph, True) for conv in self.convs]
            if self.reduce is not None:
                steps.append(Affine(self.reduce, True))
        steps.append(Concat(self.joints_mean, self.joints_std, cfg.num_labels if cfg.use_labels else 0, cfg.name))
        head = list(self.head)
        steps += [Affine(m, i + 1 < len(head) and isinstance(head[i + 1], nn.ReLU))
                  for i, m in enumerate(head) if isinstance(m, nn.Linear)]
        steps.append(Output(self.target_std, self.target_mean, cfg.residual))
        return tuple(steps)

    def node_features(self, tactile: torch.Tensor, layer: int = -1) -> torch.Tensor:
        """Graph layer ``layer``'s output after its ReLU (default the last): (B, N, C_layer).

        GCN models only; ``layer`` counts from 0 like a list index (-1 the last)."""
        if not self.config.gcn:
            raise ValueError(f"{self.config.name} has no graph layers")
        steps = self.forward_steps()
        graph_layers = [s for s in steps if isinstance(s, GraphLayer)]
        stop = range(len(graph_layers))[layer] + 1
        return run_steps((steps[0],) + tuple(graph_layers[:stop]), tactile)

    def propagation_adjacency(self) -> torch.Tensor:
        """The ``A_hat`` the graph layers multiply by: on a CPU the ``adjacency`` buffer as a
        sparse CSR tensor (see the module docstring; autograd flows through the product to the
        features, never to ``A_hat``, a buffer), else the dense buffer.

        The CSR copy is cached and rebuilt when the buffer is replaced, moved, cast or written
        to (``load_state_dict``), always as a normal tensor (also when first asked for under
        ``inference_mode``); a buffer made under ``inference_mode`` (it has no version counter)
        is used dense. The cache is not part of the state dict, a copy or a pickle."""
        adj = self.adjacency
        if adj.requires_grad or adj.device.type != "cpu" or adj.layout != torch.strided or adj.is_inference():
            return adj
        return self._derived("csr", _csr)

    def edge_index(self) -> torch.Tensor:
        """The graph's edges (2, E) int64, both directions, no self loops: the non-zero
        off-diagonal entries of the ``adjacency`` buffer (cached as the CSR copy is)."""
        return self._derived("edge_index", _edge_index)

    def _derived(self, key: str, build):
        """``build(adjacency)``, cached until the buffer is replaced, moved, cast or written to."""
        adj = self.adjacency
        if adj.is_inference():  # no version counter to key a cache on
            return build(adj)
        cache = self.__dict__.setdefault("_derived_cache", {})
        hit = cache.get(key)
        if hit is None or hit[0] is not adj or hit[1] != adj._version:
            with torch.inference_mode(False):  # a normal tensor, usable by autograd later too
                hit = cache[key] = (adj, adj._version, build(adj))
        return hit[2]

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_derived_cache", None)  # derived; a CSR tensor does not deep-copy
        return state

    def forward_normalized(self, tactile: torch.Tensor, joints: torch.Tensor,
                           labels: Optional[torch.Tensor] = None) -> torch.Tensor:
        """The standardised prediction ``(q_ahead - target_mean) / target_std`` (of the offset
        ``q_ahead - q`` with ``residual``): every step but :class:`Output`, (B, 16)."""
        return run_steps(self.forward_steps()[:-1], tactile, joints, labels)

    def forward(self, tactile: torch.Tensor, joints: torch.Tensor,
                labels: Optional[torch.Tensor] = None) -> torch.Tensor:
        """tactile (B, N, 3) N, joints (B, 16) rad, labels (B, 6) 0/1 -> (B, 16) rad: the
        steps of :meth:`forward_steps`, in order."""
        return run_steps(self.forward_steps(), tactile, joints, labels)

    @torch.no_grad()
    def set_normalization(self, tactile: torch.Tensor, joints: torch.Tensor, target: torch.Tensor) -> dict:
        """As :meth:`NormalizedModel.set_normalization`; a residual model's target statistics
        are those of ``target - joints``."""
        if self.config.residual:
            target = torch.as_tensor(target) - torch.as_tensor(joints)
        return super().set_normalization(tactile, joints, target)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def _csr(adj: torch.Tensor) -> torch.Tensor:
    """``adj`` as a sparse CSR tensor, with int32 indices where they fit (what MKL takes, no
    conversion per product)."""
    with warnings.catch_warnings():  # "sparse CSR tensor support is in beta state"
        warnings.simplefilter("ignore", UserWarning)
        csr = adj.detach().to_sparse_csr()
        if adj.numel() < 2**31:
            csr = torch.sparse_csr_tensor(csr.crow_indices().int(), csr.col_indices().int(),
                                          csr.values(), tuple(adj.shape))
    return csr


def _edge_index(adj: torch.Tensor) -> torch.Tensor:
    linked = adj.detach() != 0
    linked.fill_diagonal_(False)
    return linked.nonzero().t().contiguous()


def normalization_stats(tactile, joints, target) -> Dict[str, torch.Tensor]:
    """Means and floored standard deviations (see the module docstring), float32."""
    tactile = torch.as_tensor(tactile, dtype=torch.float64).reshape(-1, TACTILE_CHANNELS)
    joints = torch.as_tensor(joints, dtype=torch.float64)
    target = torch.as_tensor(target, dtype=torch.float64)
    out = {}
    for key, x in (("tactile", tactile), ("joints", joints), ("target", target)):
        out[f"{key}_mean"] = x.mean(0).float()
        out[f"{key}_std"] = x.std(0, unbiased=False).clamp_min(STD_FLOOR[key]).float()
    return out


# ----------------------------------------------------------------------------- sizes


def count_parameters(config: ModelConfig) -> Dict[str, int]:
    """Parameters per part and in total, from the config alone (nothing allocated but the
    graph layers of a ``conv`` other than plain ``GCNConv``, which are small)."""
    channels = (config.in_channels,) + tuple(config.gcn)
    if config.dense_gcn:
        gcn = sum(a * b + b for a, b in zip(channels, channels[1:]))
    else:
        gcn = sum(p.numel() for a, b in zip(channels, channels[1:])
                  for p in graph_layer(config.conv, a, b, config.conv_options).parameters())
    reduce = (config.gcn[-1] * config.node_reduction + config.node_reduction) if config.gcn and config.node_reduction else 0
    sizes = (config.head_inputs,) + tuple(config.fc) + (config.num_joints,)
    layers = [a * b + b for a, b in zip(sizes, sizes[1:])]
    return {"graph_layers": gcn, "node_reduction": reduce, "head": sum(layers), "first_fc": layers[0],
            "total": gcn + reduce + sum(layers)}


def describe_models(layout=None, num_taxels: Optional[int] = None) -> dict:
    """Plain data for ``hybrid-ctrl info``: every preset's (:data:`MODELS`) sizes and parameter
    counts (with and without labels) for a layout (default paper-384), and the graph summary."""
    graph = None
    if layout is None and num_taxels is None:
        layout = load_layout("paper-384")
    if layout is not None:
        num_taxels = layout.num_taxels
        graph = build_graph(layout).summary()
        graph.pop("patch_links", None)
    models = {}
    for name in MODELS:
        cfg = model_config(name, num_taxels)
        counts = count_parameters(cfg)
        models[name] = {"kind": cfg.kind, "gcn": list(cfg.gcn), "fc": list(cfg.fc),
                        "node_reduction": cfg.node_reduction, "fc_inputs": cfg.head_inputs,
                        "parameters": counts["total"],
                        "parameters_no_labels": count_parameters(model_config(name, num_taxels, False))["total"],
                        "fp32_megabytes": round(counts["total"] * 4 / 1e6, 1),
                        "description": cfg.description}
    return {"num_taxels": num_taxels, "graph": graph, "models": models,
            "horizon_steps": HORIZON, "inputs": {"tactile": [num_taxels, TACTILE_CHANNELS],
                                                 "joints": NUM_JOINTS, "labels": NUM_LABELS}}
