r"""Graph layers from PyTorch Geometric by name, over the taxel graph, batched.

:class:`PygGraphLayer` wraps one ``torch_geometric.nn`` convolution ``Conv(C_in, C_out,
**options)`` whose forward takes ``(x, edge_index)``: ``GCNConv``, ``GraphConv``, ``ChebConv``
(``K`` required), ``GATConv``, ``GATv2Conv``, ``SAGEConv``, ``TAGConv``, ``SGConv``, ... (see
:func:`graph_convolutions`). Each layer keeps PyG's own normalisation and self-loop handling;
the layer output must have ``C_out`` features per node (``GATConv`` with ``heads`` > 1 needs
``concat: false``), which is checked when the layer is built.

A batch (B, N, C) runs as one graph of B N nodes, the disjoint union of B copies of the taxel
graph: sample b's nodes are ``b N .. b N + N - 1`` and its edges ``edge_index + b N``, so no
message crosses between samples and the result equals B separate calls (tested).
"""

from __future__ import annotations

import inspect
from typing import Tuple

import torch
import torch_geometric.nn as pyg_nn
from torch import nn
from torch_geometric.nn.conv import MessagePassing

EXAMPLES = ("GCNConv", "GraphConv", "ChebConv", "GATConv", "SAGEConv", "TAGConv")


def _takes_x_and_edge_index(cls) -> bool:
    try:
        init = list(inspect.signature(cls.__init__).parameters)
        forward = list(inspect.signature(cls.forward).parameters)
    except (TypeError, ValueError):  # no signature to read
        return False
    return init[1:3] == ["in_channels", "out_channels"] and forward[1:3] == ["x", "edge_index"]


def graph_convolutions() -> Tuple[str, ...]:
    """The names in ``torch_geometric.nn`` a layer can be built from: message-passing
    convolutions constructed as ``Conv(in_channels, out_channels, ...)`` whose forward takes
    ``(x, edge_index, ...)`` (some need more options, e.g. ``ChebConv``'s ``K``)."""
    names = []
    for name in dir(pyg_nn):
        cls = getattr(pyg_nn, name)
        if isinstance(cls, type) and issubclass(cls, MessagePassing) and _takes_x_and_edge_index(cls):
            names.append(name)
    return tuple(sorted(names))


def convolution_class(name: str) -> type:
    """The ``torch_geometric.nn`` class ``name``; ValueError naming it and examples otherwise."""
    cls = getattr(pyg_nn, str(name), None)
    if not (isinstance(cls, type) and issubclass(cls, MessagePassing) and _takes_x_and_edge_index(cls)):
        raise ValueError(f"unknown graph convolution {name!r}: expected the name of a torch_geometric.nn "
                         f"convolution built as Conv(in_channels, out_channels, ...) whose forward takes "
                         f"(x, edge_index), e.g. {', '.join(EXAMPLES)}")
    return cls


class PygGraphLayer(nn.Module):
    """``torch_geometric.nn.<conv>(in_channels, out_channels, **options)`` over a fixed graph.

    Shapes: x (B, N, C_in) or (N, C_in); edge_index (2, E) int64 over the N nodes; output
    (B, N, C_out) or (N, C_out). The PyG module is ``self.conv``."""

    def __init__(self, conv: str, in_channels: int, out_channels: int, **options):
        super().__init__()
        cls = convolution_class(conv)
        try:
            self.conv = cls(in_channels, out_channels, **options)
        except TypeError as error:
            raise ValueError(f"graph convolution {conv} with options {options}: {error}") from None
        self.name, self.in_channels, self.out_channels = conv, in_channels, out_channels
        if not any(p.is_meta for p in self.conv.parameters()):
            with torch.no_grad():  # two nodes, one edge each way
                width = self.conv(torch.zeros(2, in_channels), torch.tensor([[0, 1], [1, 0]])).shape[-1]
            if width != out_channels:
                raise ValueError(f"graph convolution {conv} with options {options} gives {width} features per "
                                 f"node, not out_channels = {out_channels} (GATConv with heads > 1: concat: false)")

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            return self.conv(x, edge_index)
        b, n, c = x.shape
        if b == 1:
            return self.conv(x[0], edge_index).unsqueeze(0)
        offsets = torch.arange(b, device=edge_index.device).mul_(n).view(1, b, 1)
        union = (edge_index.unsqueeze(1) + offsets).reshape(2, -1)  # sample by sample
        return self.conv(x.reshape(b * n, c), union).reshape(b, n, -1)

    def extra_repr(self) -> str:
        return f"{self.name}: {self.in_channels}, {self.out_channels}"
