r"""``NumpyPlan``: an :class:`~learned_prior.inference.InferencePlan` run with numpy and scipy at
batch 1 on a CPU, the path :class:`~learned_prior.policy.GcnPolicy` takes there.

It is derived from the plan, which is compiled from the model's own steps
(:meth:`~learned_prior.models.TactileJointModel.forward_steps`): it runs the plan's compiled
layers (``plan.layers``, ``plan.reduce``, ``plan.head``, their folded weights shared, not
copied) in the plan's order, with the plan's ReLU flags: per graph layer :math:`h \leftarrow
\mathrm{act}((\hat A h) W^\top + b)` (or :math:`\hat A (h W^\top) + b` where the plan
propagates last), :math:`\hat A` in scipy's CSR; the per-node reduction; the flattened node
features, joints and labels concatenated; the FC layers as matrix-vector products. Equal to
the model's forward to float32 rounding (``tests/learned_prior/test_numpy_inference.py``).

Why: at batch 1 the work per operation is small and torch's per-call dispatch (for each of
about 40 calls) is a large part of a pass, numpy's a small one; numpy's matrix-vector product
(OpenBLAS) also reads a large weight matrix faster than torch's (``benchmarks/policy.py``
measures both). For the same reason the products with :math:`\hat A` call scipy's compiled
CSR kernel (``scipy.sparse._sparsetools.csr_matvecs``, what ``csr_matrix @ dense`` runs after
its Python dispatch) into a preallocated buffer where the installed scipy has it, and
``adjacency @ h`` otherwise: the same kernel on the same operands, so the same numbers.

Threads: numpy's BLAS keeps its own thread pool beside torch's. :func:`set_blas_threads` sets
it (through ``threadpoolctl``) the way ``torch.set_num_threads`` sets torch's; the scenario's
``policy.threads`` sets both. Two pools both spinning on one core slow each other down.
"""

from __future__ import annotations

from typing import List, Optional, Union

import numpy as np
import scipy.sparse as sp
import torch
from threadpoolctl import threadpool_limits

from learned_prior.inference import InferencePlan

try:  # scipy's compiled CSR x dense kernel, behind csr_matrix.__matmul__ (absent: the public product)
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - depends on the installed scipy
    _csr_matvecs = None


def set_blas_threads(threads: int) -> None:
    """numpy's BLAS threads, process-wide (``threadpoolctl``); ``threads`` >= 1."""
    threadpool_limits(limits=int(threads), user_api="blas")


def _array(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()  # shares the plan's CPU storage


class NumpyPlan:
    """``plan`` (a CPU, float32 :class:`InferencePlan`, or a model to build one from) for one
    sample at a time; a model no plan serves is a ValueError (:meth:`InferencePlan.refusal`).

    Every intermediate lives in a buffer made once; the biases are stored tiled to their
    layer's (N, C) and each ReLU is ``np.maximum`` against a same-shaped zero array: numpy's
    vectorised loop for two contiguous operands, faster than a broadcast bias row and a scalar
    0. The buffers make a plan serve one call at a time; the result is a fresh array. numpy
    does the element-wise work too: torch's in-place ops on ``from_numpy`` views would make
    torch's OpenMP threads and OpenBLAS's threads wait on each other.
    """

    def __init__(self, plan: Union[InferencePlan, torch.nn.Module], compiled_sparse: bool = True):
        """``compiled_sparse``: the products with the adjacency through scipy's compiled kernel
        where available (False: ``adjacency @ h``, the same numbers)."""
        if isinstance(plan, torch.nn.Module):
            plan = InferencePlan(plan)
        tensors = [w for w, _, _ in plan.head] + ([plan.adjacency] if plan.adjacency is not None else [])
        if any(t.device.type != "cpu" or t.dtype != torch.float32 for t in tensors):
            raise ValueError("NumpyPlan runs a float32 plan on the CPU")
        self.name, self.use_labels, self.residual = plan.name, plan.use_labels, plan.residual
        self.adjacency: Optional[sp.csr_matrix] = None
        self.layers: List[tuple] = []  # (W^T, bias, propagate_first, out, zero or None (no ReLU), sparse_out)
        self.reduce = None
        self._csr = None  # (kernel, rows, cols, indptr, indices, data): the compiled product with the adjacency
        self._x = np.empty(plan.head[0][0].shape[1], np.float32)  # the first FC layer's input, written in place
        if plan.layers:
            adj = plan.adjacency  # CSR: what the model propagates with on a CPU
            self.adjacency = sp.csr_matrix((_array(adj.values()), _array(adj.col_indices()),
                                            _array(adj.crow_indices())), shape=tuple(adj.shape))
            n = self.adjacency.shape[0]
            a = self.adjacency
            kernel = _csr_matvecs if compiled_sparse and a.indices.dtype == a.indptr.dtype else None
            self._csr = None if kernel is None else (kernel, n, n, a.indptr, a.indices, a.data)
            zeros = {}
            for wt, b, first, relu in plan.layers:
                shape = (n, wt.shape[1])
                zero = zeros.setdefault(shape, np.zeros(shape, np.float32)) if relu else None
                bias = np.ascontiguousarray(np.broadcast_to(_array(b), shape))
                # the product with the adjacency: (N, C_in) before W (propagate first), else (N, C_out)
                sparse_out = np.empty((n, wt.shape[0]) if first else shape, np.float32)
                self.layers.append((_array(wt), bias, first, np.empty(shape, np.float32), zero, sparse_out))
            features = self._x[:n * (plan.reduce[0].shape[0] if plan.reduce is not None else shape[1])]
            if plan.reduce is not None:  # (in, out): h (N, in) @ it, straight into the FC input
                w, b, relu = plan.reduce
                out = features.reshape(n, -1)
                bias = np.ascontiguousarray(np.broadcast_to(_array(b), out.shape))
                self.reduce = (_array(w).T, bias, out, np.zeros(out.shape, np.float32) if relu else None)
            self._features = features
        self.head = [(_array(w), _array(b), np.empty(w.shape[0], np.float32), relu) for w, b, relu in plan.head]

    def __call__(self, tactile: np.ndarray, joints: np.ndarray, labels: Optional[np.ndarray] = None) -> np.ndarray:
        """tactile (N, 3) N, joints (16,) rad, labels (6,) 0/1 -> (16,) rad, float32."""
        if self.use_labels and labels is None:
            raise ValueError(f"{self.name} was built with labels: pass labels (6,)")
        x = self._x
        if self.layers:
            h = tactile
            for wt, bias, propagate_first, out, zero, sparse_out in self.layers:
                if propagate_first:
                    np.matmul(self._propagate(h, sparse_out), wt, out=out)
                else:
                    out[...] = self._propagate(h @ wt, sparse_out)
                np.add(out, bias, out=out)
                if zero is not None:  # the step's ReLU
                    np.maximum(out, zero, out=out)
                h = out
            if self.reduce is not None:
                w, bias, out, zero = self.reduce
                np.matmul(h, w, out=out)
                np.add(out, bias, out=out)
                if zero is not None:
                    np.maximum(out, zero, out=out)
            else:
                self._features[...] = h.reshape(-1)
            k = self._features.size
        else:
            k = tactile.size
            x[:k] = tactile.reshape(-1)
        x[k:k + joints.size] = joints
        if self.use_labels:
            x[k + joints.size:] = labels
        for w, bias, out, relu in self.head:
            x = np.matmul(w, x, out=out)
            x += bias
            if relu:
                np.maximum(x, 0.0, out=x)
        return x + joints if self.residual else x.copy()

    def _propagate(self, h: np.ndarray, out: np.ndarray) -> np.ndarray:
        r""":math:`\hat A h` for h (N, C) float32: into ``out`` (N, C) by the compiled kernel
        (zeroed, then accumulated, as scipy's product does), else a new array."""
        if self._csr is None or h.dtype != np.float32:
            return self.adjacency @ h
        kernel, rows, cols, indptr, indices, data = self._csr
        out.fill(0.0)
        kernel(rows, cols, h.shape[1], indptr, indices, data, np.ascontiguousarray(h).ravel(), out.ravel())
        return out
