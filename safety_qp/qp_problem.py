r"""The safety QP's fixed structure: its variables, rows, the sparsity of P and A, and the views a
tick writes through (the maths is in :mod:`safety_qp.qp`).

Variables ``z = [dx_0, s_0, dx_1, s_1, ...]``, 17 per step: ``dx_h`` (16, rad) the change of step
h's joint targets from the last command and ``s_h`` the grip slack in units of ``slack_scale``
N. Rows are grouped by kind, each group contiguous so that a tick writes slices: box (16 H),
rate (16 (H - 1)), finger (4 H), total (H: the total and the minimum grip, ``sum_j t_j dx_hj +
slack_scale s_h``), slack (H). The force entries of the finger and total rows come from
:class:`safety_qp.qp_rows.ForceRows`; their positions in A's CSC data array are fixed, so a
tick's gains are one indexed write (``gain_pos``, ``gain_src``), or a few strided slices where the
entries allow (``gain_slices``).
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np
import scipy.sparse as sp

from safety_qp.qp_rows import ForceRows

NJ, NF = 16, 4  # joints, fingers
NV = NJ + 1  # variables per step: dx (16), s (1)
INF = 1e30  # OSQP_INFTY: "no bound" in l and u (what osqp.OSQP.update clips +-inf to)


class QpProblem:
    """P, A, q, l, u of a horizon of ``settings.horizon`` steps for joint weights ``weight`` (16)."""

    def __init__(self, settings, weight: np.ndarray, rows: ForceRows):
        self.H = H = settings.horizon
        self.n = NV * H
        count = {"box": NJ * H, "rate": NJ * (H - 1), "finger": NF * H, "total": H, "slack": H}
        start, offset = {}, 0
        for kind, size in count.items():
            start[kind], offset = offset, offset + size
        self.m = offset
        self.slices = {k: slice(start[k], start[k] + count[k]) for k in count}
        self.P = self._cost_matrix(settings, weight)
        self._constraint_matrix(settings, rows, start)
        self._vectors(settings, weight)

    def _cost_matrix(self, s, weight) -> sp.csc_matrix:
        """Upper triangle: 2 (W + w_d (1 + [h < H-1])) on dx_h, -2 w_d between dx_h and dx_{h+1},
        2 rho_2 slack_scale^2 on s_h."""
        H = self.H
        rows, cols, vals = [], [], []
        for h in range(H):
            x = np.arange(NV * h, NV * h + NJ)
            rows += list(x); cols += list(x)
            vals += list(2.0 * (weight + s.smooth_weight * (2.0 if h < H - 1 else 1.0)))
            if h + 1 < H:
                rows += list(x); cols += list(x + NV); vals += [-2.0 * s.smooth_weight] * NJ
            rows.append(NV * h + NJ); cols.append(NV * h + NJ)
            vals.append(2.0 * s.slack_weight * s.slack_scale ** 2)
        return sp.csc_matrix((vals, (rows, cols)), shape=(self.n, self.n))

    def _constraint_matrix(self, s, rows: ForceRows, start) -> None:
        """A (CSC, sorted indices), its data ``Ax``, and where the gains sit in it."""
        entries = []  # (row, col, value, gain source or -1, group: (kind, step) of a gain entry)
        for h in range(self.H):
            col = NV * h
            for j in range(NJ):
                entries.append((start["box"] + NJ * h + j, col + j, 1.0, -1, None))
                if h > 0:
                    row = start["rate"] + NJ * (h - 1) + j
                    entries += [(row, col + j, 1.0, -1, None), (row, col - NV + j, -1.0, -1, None)]
            for finger, joint, source in rows.finger_entries():
                entries.append((start["finger"] + NF * h + finger, col + joint, 1.0, source, ("finger", h)))
            for joint, source in rows.total_entries():
                entries.append((start["total"] + h, col + joint, 1.0, source, ("total", h)))
            entries.append((start["total"] + h, col + NJ, s.slack_scale, -1, None))
            entries.append((start["slack"] + h, col + NJ, 1.0, -1, None))
        r, c, v, g = (np.array(t) for t in list(zip(*entries))[:4])
        A = sp.csc_matrix((v.astype(float), (r, c)), shape=(self.m, self.n))
        A.sort_indices()
        if A.nnz != len(v):
            raise AssertionError("duplicate entries in the constraint matrix")
        self.A, self.Ax = A, A.data.copy()
        col_of = np.repeat(np.arange(self.n), np.diff(A.indptr))
        position = {(int(A.indices[k]), int(col_of[k])): k for k in range(A.nnz)}
        gained = [e for e in entries if e[3] >= 0]
        self.gain_pos = np.array([position[(e[0], e[1])] for e in gained])
        self.gain_src = np.array([e[3] for e in gained])
        values = len(rows.values(np.zeros(rows.size)))
        self.gain_slices = _as_slices(gained, self.gain_pos, len(self.Ax), values)

    def _vectors(self, s, weight) -> None:
        """q, l, u with their constant parts, and the views of them a tick writes."""
        H, sl = self.H, self.slices
        self.l, self.u = l, u = np.full(self.m, -INF), np.full(self.m, INF)
        l[sl["rate"]], u[sl["rate"]] = -s.rate_limit, s.rate_limit
        l[sl["slack"]], u[sl["slack"]] = 0.0, (INF if s.min_grip_soft else 0.0)
        self.q = np.zeros(self.n)
        self.q.reshape(H, NV)[:, NJ] = s.slack_linear_weight * s.slack_scale
        self.q_x = self.q.reshape(H, NV)[:, :NJ]  # (H, 16)
        self.box_l, self.box_u = l[sl["box"]].reshape(H, NJ), u[sl["box"]].reshape(H, NJ)
        self.force_rows = slice(sl["finger"].start, sl["total"].stop)  # finger rows, then total rows
        self.force_l, self.force_u = l[self.force_rows], u[self.force_rows]
        frac = (np.arange(1, H + 1) / H)[:, None] if s.interpolate else np.ones((H, 1))
        self.track = (-2.0 * weight) * frac  # (H, 16): q_h = track_h * (target - q_prev)


def _as_slices(gained, pos: np.ndarray, size: int, values: int) -> Optional[Tuple[slice, ...]]:
    """The gain entries as at most two strided slices of A's data, each taking the whole value
    vector in order (``Ax[slice] = values``), or None where they do not fall so (H > 1)."""
    groups: List[list] = []
    for k, e in enumerate(gained):
        if not groups or groups[-1][0] != e[4]:
            groups.append([e[4], [], []])
        groups[-1][1].append(int(pos[k]))
        groups[-1][2].append(e[3])
    if len(groups) > 2:
        return None
    slices = []
    for _, where, src in groups:
        steps = set(np.diff(where).tolist())
        if src != list(range(values)) or len(steps) != 1 or min(steps) <= 0:
            return None
        step = steps.pop()
        slices.append(slice(where[0], where[0] + step * values, step))
    probe = np.zeros(size)
    for where in slices:
        probe[where] += np.arange(1, values + 1)
    expected = np.zeros(size)
    expected[pos] = np.array([e[3] for e in gained]) + 1.0
    return tuple(slices) if np.array_equal(probe, expected) else None
