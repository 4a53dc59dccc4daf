"""The taxel graph: one node per taxel of any skin layout, edges that follow the hand.

Nodes are the layout's taxels in layout order (node k = taxel k = tactile values
``[3k:3k+3]``). Edges, all undirected, come in four kinds, built from the layout alone:

1. **Inside a patch** (``patch``), in the patch's body frame:

   * a *flat* patch (all normals equal within 1e-3) is a grid: taxels ``i, j`` are joined
     when ``|p_i - p_j| <= 1.05 * pitch``, where ``pitch`` is the patch's median
     nearest-neighbour distance (4.7 mm on the built-ins: the 4-neighbour grid, no
     diagonals, since a diagonal is sqrt(2) pitch away);
   * a *curved* patch (a fingertip sphere) is joined by its *relative neighbourhood
     graph* on the chord distance in the body frame (on a 12 mm sphere the chord is within
     1 % of the geodesic at these spacings): ``i, j`` are joined unless some taxel ``k`` of
     the patch is closer to both, ``max(d_ik, d_jk) < d_ij``. It is a nearest-neighbour
     graph without a parameter: on the tips' latitude x longitude grids it is exactly the
     grid (the neighbours along the latitude row and the ones above and below, although the
     rows close up toward the pole), where k-nearest neighbours (k = 4) would add diagonals
     and two-step edges at the patch's border;

   then, if a patch is still in pieces (a user's irregular patch), its pieces are joined
   by their closest pair until it is one piece.

2. **Along a finger** (``finger``): consecutive patches of the chain DP - MP - PP2 - PP1
   (the thumb: DP - MP - PP1; a segment a layout lacks is skipped) are joined where they
   face each other. Patches lie on different bodies, so positions are first mapped into
   the palm frame through the hand's *straight-posture* kinematics (q = 0; the fixed
   joint origins of ``plant.allegro_figures``, composed with numpy; the tests check it
   against Drake's ``MultibodyPlant`` at q = 0; the thumb's q = 0 lies outside its joint_12
   range, which only matters for the choice of its nearest palm patch). With ``u`` the unit vector from patch a's
   centroid to patch b's, a's *facing row* is its taxels within half a pitch of its
   largest ``p . u`` and b's facing row its taxels within half a pitch of its smallest
   ``p . u`` (on a flat phalanx patch: the 4-taxel row nearest the joint; on a fingertip:
   the lowest latitude row). Every facing taxel is joined to its nearest facing taxel on
   the other side (union over both directions).

3. **Finger base to palm** (``base``): the finger's most proximal patch (PP1 on the
   built-ins) is joined to the nearest palm patch (smallest taxel-to-taxel distance in the
   palm frame) through the facing rows of the two, as in 2.

4. **Palm to palm** (``palm``): palm patches are adjacent when they are neighbours in the
   *Gabriel graph* of their centroids with a 5 degree margin: a, b are adjacent unless the
   centroid of some other palm patch c sees the segment ab at an angle of 85 degrees or
   more (the margin makes a rectangle's diagonals, seen at exactly 90 degrees from the
   other corners, drop reliably). The 3 x 2 grid of paper-384 gives its 7 grid sides (no
   diagonals) and its seventh patch, below and between palm_4 and palm_5, joins both;
   xela-368's row of three gives 0-1 and 1-2. Should that leave the palm in pieces (an
   unusual user layout), the pieces are joined by their closest patches. Adjacent patches
   are joined through their facing rows.

No edge joins two different fingers (the tests check it): fingers meet only through the
palm. A layout with no palm taxels gives one component per finger (a warning).

The normalised adjacency of Kipf & Welling (the paper's Eq. 2) is
``A_hat = D^-1/2 (A + I) D^-1/2`` with ``D_ii = 1 + sum_j A_ij``; it equals PyG's
``gcn_norm(edge_index, add_self_loops=True)`` on the same ``edge_index`` (tested).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Dict, List, Sequence, Tuple

import numpy as np
import torch

from plant import allegro_figures as fig

CHAIN = ("DP", "MP", "PP2", "PP1")  # distal to proximal; the last present one is the base
EDGE_KINDS = ("patch", "finger", "base", "palm")
FLAT_TOLERANCE = 1e-3  # normals equal within this: a flat patch
PITCH_FACTOR = 1.05  # flat patch: join taxels up to 1.05 pitch apart


# ----------------------------------------------------------------------------- kinematics


def _rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes X, Y, Z): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def straight_posture_poses() -> Dict[str, Tuple[np.ndarray, np.ndarray]]:
    """Every link's pose in the palm frame at q = 0: ``{name: (R_PB (3,3), p_PB (3,))}``.

    Composes the figures' joint origins (``xyz``, ``rpy``); a revolute joint at 0 adds no
    rotation. ``hand_root`` is included (the palm's parent)."""
    poses = {"palm_link": (np.eye(3), np.zeros(3))}
    root = fig.JOINTS[0]
    poses[root.parent] = (np.eye(3), -np.array(root.xyz, float))
    pending = list(fig.JOINTS[1:])
    while pending:
        rest = []
        for joint in pending:
            if joint.parent not in poses:
                rest.append(joint)
                continue
            R, p = poses[joint.parent]
            poses[joint.child] = (R @ _rpy_matrix(joint.rpy), p + R @ np.array(joint.xyz, float))
        if len(rest) == len(pending):
            raise ValueError(f"joints with unknown parents: {[j.name for j in rest]}")
        pending = rest
    return poses


def positions_in_palm_frame(layout) -> np.ndarray:
    """(N, 3) taxel positions in the palm frame at the straight posture."""
    poses = straight_posture_poses()
    out = np.empty((layout.num_taxels, 3))
    for k, (body, p) in enumerate(zip(layout.bodies, layout.positions)):
        R, o = poses[str(body)]
        out[k] = o + R @ p
    return out


# ----------------------------------------------------------------------------- helpers


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)


def _components(n: int, edges: List[Tuple[int, int]]) -> np.ndarray:
    """Connected-component label of each of n nodes (union-find)."""
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in edges:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[ri] = rj
    roots = [find(i) for i in range(n)]
    _, labels = np.unique(roots, return_inverse=True)
    return labels


def _pitch(points: np.ndarray) -> float:
    if len(points) < 2:
        return 0.0
    d = _distances(points, points) + np.diag(np.full(len(points), np.inf))
    return float(np.median(d.min(axis=1)))


def _patch_edges(points: np.ndarray, normals: np.ndarray) -> Tuple[List[Tuple[int, int]], str, float]:
    """Local (i, j) pairs, i < j, inside one patch; its kind ('flat' | 'curved') and pitch."""
    n = len(points)
    pitch = _pitch(points)
    if n < 2:
        return [], "flat", pitch
    d = _distances(points, points)
    flat = bool(np.all(np.abs(normals - normals[0]).max(axis=1) < FLAT_TOLERANCE))
    if flat:
        adj = (d <= PITCH_FACTOR * pitch) & ~np.eye(n, dtype=bool)
    else:
        adj = _relative_neighbourhood(d)
    edges = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(adj, 1)))]
    # join pieces of an irregular patch by their closest pair until it is one piece
    labels = _components(n, edges)
    while labels.max() > 0:
        inside, outside = np.flatnonzero(labels == 0), np.flatnonzero(labels != 0)
        sub = d[np.ix_(inside, outside)]
        a, b = np.unravel_index(np.argmin(sub), sub.shape)
        i, j = sorted((int(inside[a]), int(outside[b])))
        edges.append((i, j))
        labels = _components(n, edges)
    return edges, ("flat" if flat else "curved"), pitch


def _relative_neighbourhood(d: np.ndarray) -> np.ndarray:
    """(n, n) bool: i-j unless some k has max(d_ik, d_jk) < d_ij (ties keep the edge)."""
    n = len(d)
    lune = np.maximum(d[:, None, :], d[None, :, :])  # [i, j, k] = max(d_ik, d_jk)
    mask = np.ones((n, n, n), bool)
    idx = np.arange(n)
    mask[idx, :, idx] = False  # k = i
    mask[:, idx, idx] = False  # k = j
    blocked = np.any((lune < d[:, :, None] * (1 - 1e-9)) & mask, axis=2)
    return ~blocked & ~np.eye(n, dtype=bool)


def _gabriel(centres: np.ndarray, margin_deg: float = 5.0) -> List[Tuple[int, int]]:
    """Pairs (a, b), a < b, that no other centre c sees at an angle >= 90 - margin degrees."""
    limit = np.cos(np.radians(90.0 - margin_deg))
    pairs = []
    for a in range(len(centres)):
        for b in range(a + 1, len(centres)):
            ok = True
            for c in range(len(centres)):
                if c in (a, b):
                    continue
                u, v = centres[a] - centres[c], centres[b] - centres[c]
                if u @ v <= limit * np.linalg.norm(u) * np.linalg.norm(v):
                    ok = False
                    break
            if ok:
                pairs.append((a, b))
    return pairs


def _facing_edges(pa: np.ndarray, pb: np.ndarray, pitch_a: float, pitch_b: float) -> List[Tuple[int, int]]:
    """Local (i in a, j in b) pairs joining the facing rows of two patches (common frame)."""
    u = pb.mean(axis=0) - pa.mean(axis=0)
    u = u / max(np.linalg.norm(u), 1e-12)
    sa, sb = pa @ u, pb @ u
    fa = np.flatnonzero(sa >= sa.max() - 0.5 * max(pitch_a, 1e-9))
    fb = np.flatnonzero(sb <= sb.min() + 0.5 * max(pitch_b, 1e-9))
    d = _distances(pa[fa], pb[fb])
    pairs = {(int(fa[i]), int(fb[j])) for i, j in enumerate(d.argmin(axis=1))}
    pairs |= {(int(fa[i]), int(fb[j])) for j, i in enumerate(d.argmin(axis=0))}
    return sorted(pairs)


def _gap(pa: np.ndarray, pb: np.ndarray) -> float:
    return float(_distances(pa, pb).min())


# ----------------------------------------------------------------------------- the graph


@dataclass
class TaxelGraph:
    """The taxel graph of one skin layout.

    ``edge_index`` (2, 2E) int64: both directions of every undirected edge, no self loops
    (PyG's convention: row 0 source, row 1 target). ``edge_kind`` (2E,) indexes
    ``EDGE_KINDS``. ``adjacency`` (N, N) float32 0/1, symmetric, zero diagonal.
    ``normalized`` (N, N) float32: ``D^-1/2 (A + I) D^-1/2``."""

    layout_name: str
    fingerprint: str
    num_nodes: int
    edge_index: torch.Tensor
    edge_kind: torch.Tensor
    fingers: np.ndarray
    segments: np.ndarray
    patches: np.ndarray
    patch_kinds: Dict[str, str] = field(default_factory=dict)
    patch_links: List[Tuple[str, str, str]] = field(default_factory=list)  # (kind, patch a, patch b)

    @property
    def num_edges(self) -> int:
        """Undirected edges."""
        return int(self.edge_index.shape[1] // 2)

    @property
    def adjacency(self) -> torch.Tensor:
        a = torch.zeros(self.num_nodes, self.num_nodes)
        a[self.edge_index[0], self.edge_index[1]] = 1.0
        return a

    @property
    def normalized(self) -> torch.Tensor:
        return normalized_adjacency(self.adjacency)

    def components(self) -> int:
        pairs = self.edge_index.t().tolist()
        return int(_components(self.num_nodes, pairs).max() + 1) if self.num_nodes else 0

    def inter_finger_edges(self) -> int:
        """Undirected edges joining two different fingers (palm excluded): 0 by construction."""
        f = self.fingers
        src, dst = self.edge_index.numpy()
        bad = (f[src] != f[dst]) & (f[src] != "palm") & (f[dst] != "palm")
        return int(bad.sum() // 2)

    def summary(self) -> dict:
        kinds = self.edge_kind.numpy()
        return {"layout": self.layout_name, "fingerprint": self.fingerprint, "nodes": self.num_nodes,
                "edges": self.num_edges,
                "edges_by_kind": {k: int((kinds == i).sum() // 2) for i, k in enumerate(EDGE_KINDS)},
                "components": self.components(), "inter_finger_edges": self.inter_finger_edges(),
                "mean_degree": round(2 * self.num_edges / max(self.num_nodes, 1), 3),
                "patch_links": [list(link) for link in self.patch_links]}


def normalized_adjacency(adjacency: torch.Tensor) -> torch.Tensor:
    """``D^-1/2 (A + I) D^-1/2`` of a dense (N, N) adjacency, ``D_ii = sum_j (A + I)_ij``."""
    a = adjacency + torch.eye(adjacency.shape[0], dtype=adjacency.dtype, device=adjacency.device)
    d = a.sum(dim=1).pow(-0.5)
    return d[:, None] * a * d[None, :]


def build_graph(layout) -> TaxelGraph:
    """The taxel graph of a ``plant.skin_layout.SkinLayout`` (see the module docstring)."""
    n = layout.num_taxels
    patches = np.asarray(layout.patches, str)
    fingers = np.asarray(layout.fingers, str)
    segments = np.asarray(layout.segments, str)
    body_pos = np.asarray(layout.positions, float)
    normals = np.asarray(layout.normals, float)
    palm_pos = positions_in_palm_frame(layout)
    members = {p: np.flatnonzero(patches == p) for p in dict.fromkeys(patches.tolist())}
    edges: Dict[Tuple[int, int], int] = {}

    def add(i: int, j: int, kind: str) -> None:
        key = (min(i, j), max(i, j))
        if key[0] != key[1] and key not in edges:
            edges[key] = EDGE_KINDS.index(kind)

    pitch, kinds = {}, {}
    for name, idx in members.items():
        local, kinds[name], pitch[name] = _patch_edges(body_pos[idx], normals[idx])
        for i, j in local:
            add(int(idx[i]), int(idx[j]), "patch")

    links: List[Tuple[str, str, str]] = []

    def join(a: str, b: str, kind: str) -> None:
        ia, ib = members[a], members[b]
        for i, j in _facing_edges(palm_pos[ia], palm_pos[ib], pitch[a], pitch[b]):
            add(int(ia[i]), int(ib[j]), kind)
        links.append((kind, a, b))

    def patch_of(finger: str, segment: str) -> List[str]:
        return [p for p, idx in members.items() if fingers[idx[0]] == finger and segments[idx[0]] == segment]

    palm = [p for p, idx in members.items() if fingers[idx[0]] == "palm"]
    for finger in fig.FINGERS:
        chain = []
        for segment in CHAIN:
            found = patch_of(finger, segment)
            if len(found) > 1:  # several patches of one segment: join them to each other first
                for a, b in zip(found, found[1:]):
                    join(a, b, "finger")
            chain += found[:1]
        for a, b in zip(chain, chain[1:]):
            join(a, b, "finger")
        if chain and palm:
            base = chain[-1]
            nearest = min(palm, key=lambda p: _gap(palm_pos[members[base]], palm_pos[members[p]]))
            join(base, nearest, "base")

    if len(palm) > 1:
        centres = np.array([palm_pos[members[p]].mean(axis=0) for p in palm])
        pairs = _gabriel(centres)
        labels = _components(len(palm), pairs)
        while labels.max() > 0:  # join the pieces by their closest patches
            inside, outside = np.flatnonzero(labels == 0), np.flatnonzero(labels != 0)
            a, b = min(((int(i), int(j)) for i in inside for j in outside),
                       key=lambda ij: _gap(palm_pos[members[palm[ij[0]]]], palm_pos[members[palm[ij[1]]]]))
            pairs.append((min(a, b), max(a, b)))
            labels = _components(len(palm), pairs)
        for a, b in sorted(pairs):
            join(palm[a], palm[b], "palm")

    pairs = sorted(edges)
    src = [i for i, _ in pairs] + [j for _, j in pairs]
    dst = [j for _, j in pairs] + [i for i, _ in pairs]
    kind = [edges[p] for p in pairs] * 2
    graph = TaxelGraph(layout.name, layout.fingerprint, n,
                       torch.tensor([src, dst], dtype=torch.long).reshape(2, -1),
                       torch.tensor(kind, dtype=torch.long), fingers, segments, patches, kinds, links)
    if n and graph.components() > 1:
        warnings.warn(f"taxel graph of layout {layout.name!r} has {graph.components()} components "
                      f"(no palm taxels, or a finger without patches?)", stacklevel=2)
    return graph
