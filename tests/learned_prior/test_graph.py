"""The taxel graph: connected, symmetric, no edge between fingers, equal to PyG's gcn_norm."""
import numpy as np
import pytest
import torch
from torch_geometric.nn.conv.gcn_conv import gcn_norm

from plant import allegro_figures as fig
from plant.skin_layout import SkinLayout, Taxel, load_layout
from learned_prior.graph import EDGE_KINDS, build_graph, normalized_adjacency, straight_posture_poses



LAYOUTS = ("paper-384", "xela-368")


@pytest.fixture(scope="module", params=LAYOUTS)
def built(request):
    layout = load_layout(request.param)
    return layout, build_graph(layout)


def subset_layout(layout, patches, name="subset"):
    """A user-style layout: some patches of a built-in one, ids renumbered."""
    keep = [t for t in layout.taxels if t.patch in patches]
    taxels = [Taxel(i, t.body, t.position, t.normal, t.tangent, t.patch, t.finger, t.segment)
              for i, t in enumerate(keep)]
    return SkinLayout(name=name, taxels=taxels)


def test_graph_is_connected_symmetric_and_never_joins_two_fingers(built):
    layout, graph = built
    assert graph.num_nodes == layout.num_taxels
    a = graph.adjacency
    assert torch.equal(a, a.t()) and torch.all(a.diagonal() == 0)
    assert graph.components() == 1
    src, dst = graph.edge_index.numpy()
    f = layout.fingers
    cross = (f[src] != f[dst]) & (f[src] != "palm") & (f[dst] != "palm")
    assert cross.sum() == 0 and graph.inter_finger_edges() == 0
    # fingers reach the palm only through their base patch
    to_palm = (f[src] != "palm") & (f[dst] == "palm")
    assert set(layout.segments[src[to_palm]]) == {"PP1"}
    summary = graph.summary()
    assert all(summary["edges_by_kind"][k] > 0 for k in EDGE_KINDS)
    assert summary["edges"] == graph.num_edges == int(a.sum()) // 2


def test_normalized_adjacency_equals_pyg_gcn_norm(built):
    layout, graph = built
    n = graph.num_nodes
    ei, w = gcn_norm(graph.edge_index, None, n, add_self_loops=True)
    dense = torch.zeros(n, n)
    dense[ei[1], ei[0]] = w  # message j -> i lands in row i
    torch.testing.assert_close(graph.normalized, dense, atol=1e-6, rtol=1e-6)
    # and the formula itself on a path graph of three nodes
    path = torch.tensor([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=torch.float32)
    d = torch.tensor([2.0, 3.0, 2.0]).rsqrt()
    torch.testing.assert_close(normalized_adjacency(path), d[:, None] * (path + torch.eye(3)) * d[None])


def _degrees(graph, patch):
    idx = np.flatnonzero(graph.patches == patch)
    a = graph.adjacency.numpy()[np.ix_(idx, idx)]
    return a.sum(1), idx


def test_flat_patch_is_its_4_neighbour_grid():
    layout = load_layout("paper-384")
    graph = build_graph(layout)
    for patch in ("index_PP1", "thumb_MP", "palm_4"):
        deg, idx = _degrees(graph, patch)
        assert deg.sum() / 2 == 24  # 4 x 4 grid: 2 x 4 x 3 edges
        assert sorted(np.bincount(deg.astype(int)).tolist()[2:]) == [4, 4, 8]
        src, dst = graph.edge_index.numpy()
        inside = np.isin(src, idx) & np.isin(dst, idx)
        d = np.linalg.norm(layout.positions[src[inside]] - layout.positions[dst[inside]], axis=1)
        np.testing.assert_allclose(d, 0.0047, atol=1e-9)  # one pitch, never a diagonal
    assert graph.patch_kinds["index_PP1"] == "flat" and graph.patch_kinds["index_DP"] == "curved"


def test_fingertip_patches_join_their_sphere_neighbours():
    for name in LAYOUTS:
        layout = load_layout(name)
        graph = build_graph(layout)
        for finger in fig.FINGERS:
            deg, idx = _degrees(graph, f"{finger}_DP")
            assert deg.min() >= 2
            src, dst = graph.edge_index.numpy()
            inside = np.isin(src, idx) & np.isin(dst, idx)
            d = np.linalg.norm(layout.positions[src[inside]] - layout.positions[dst[inside]], axis=1)
            assert d.max() < 0.0050  # one grid step (4.7 mm arc on paper-384), never a diagonal
            if name == "paper-384":  # the 4 x 6 latitude x longitude grid exactly
                assert deg.sum() / 2 == 4 * 5 + 3 * 6
                assert sorted(np.bincount(deg.astype(int)).tolist()[2:]) == [4, 8, 12]


def test_neighbouring_patches_are_joined_at_their_facing_rows():
    layout = load_layout("paper-384")
    graph = build_graph(layout)
    links = {(k, a, b) for k, a, b in graph.patch_links}
    for finger in ("index", "middle", "ring"):
        for a, b in (("DP", "MP"), ("MP", "PP2"), ("PP2", "PP1")):
            assert ("finger", f"{finger}_{a}", f"{finger}_{b}") in links
    assert {("finger", "thumb_DP", "thumb_MP"), ("finger", "thumb_MP", "thumb_PP1")} <= links
    assert {b for k, a, b in links if k == "base"} <= {f"palm_{i}" for i in range(7)}
    assert sum(k == "base" for k, _, _ in links) == 4
    # index PP2 (distal) -> PP1 (proximal), both on link_1: PP2's lowest row meets PP1's top row
    src, dst = graph.edge_index.numpy()
    kind = graph.edge_kind.numpy()
    pp2, pp1 = np.flatnonzero(layout.patches == "index_PP2"), np.flatnonzero(layout.patches == "index_PP1")
    sel = np.isin(src, pp2) & np.isin(dst, pp1)
    assert sel.sum() == 4 and set(kind[sel]) == {EDGE_KINDS.index("finger")}
    z = layout.positions[:, 2]
    np.testing.assert_allclose(z[src[sel]], z[pp2].min())
    np.testing.assert_allclose(z[dst[sel]], z[pp1].max())
    # the fingertip's lowest latitude row meets MP
    dp = np.flatnonzero(layout.patches == "index_DP")
    mp = np.flatnonzero(layout.patches == "index_MP")
    sel = np.isin(src, dp) & np.isin(dst, mp)
    np.testing.assert_allclose(z[src[sel]], z[dp].min())


def test_palm_patches_join_their_grid_neighbours():
    expected = {"paper-384": {(0, 1), (1, 2), (3, 4), (4, 5), (0, 3), (1, 4), (2, 5), (4, 6), (5, 6)},
                "xela-368": {(0, 1), (1, 2)}}
    for name, pairs in expected.items():
        graph = build_graph(load_layout(name))
        got = {tuple(sorted(int(p.split("_")[1]) for p in (a, b))) for k, a, b in graph.patch_links if k == "palm"}
        assert got == pairs, name


def test_straight_posture_kinematics_match_drake():
    from pydrake.multibody.plant import MultibodyPlant

    from plant.hand_model import add_hand

    plant = MultibodyPlant(0.0)
    add_hand(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    X_WP = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("palm_link"))
    for name, (R, p) in straight_posture_poses().items():
        if name == "hand_root":
            continue
        X_PB = X_WP.inverse() @ plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(name))
        np.testing.assert_allclose(X_PB.rotation().matrix(), R, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(X_PB.translation(), p, atol=1e-9, err_msg=name)


def test_a_users_layout_file_works_unchanged(tmp_path):
    base = load_layout("paper-384")
    mine = subset_layout(base, {"index_DP", "index_MP", "index_PP1", "thumb_DP", "thumb_PP1", "palm_0", "palm_3"},
                         "my-kit")
    path = tmp_path / "my-kit.yaml"
    path.write_text(mine.to_yaml())
    layout = load_layout(path, check_surface=False)
    graph = build_graph(layout)
    assert graph.num_nodes == layout.num_taxels == 2 * 24 + 5 * 16
    assert graph.components() == 1 and graph.inter_finger_edges() == 0
    # index has no PP2: MP joins PP1 directly
    assert ("finger", "index_MP", "index_PP1") in graph.patch_links
    no_palm = subset_layout(base, {"index_DP", "index_MP", "thumb_DP"}, "no-palm")
    with pytest.warns(UserWarning, match="2 components"):
        assert build_graph(no_palm).components() == 2
