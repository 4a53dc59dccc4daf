"""Graph convolutions by name: the GCNConv fast path equals PyG's GCNConv in the whole model,
other PyG convolutions batch correctly and round-trip through checkpoints, bad names are errors."""
import numpy as np
import pytest
import torch

from learned_prior.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint, write_checkpoint
from learned_prior.graph import build_graph
from learned_prior.inference import InferencePlan
from learned_prior.models import DenseGCNConv, count_parameters
from learned_prior.registry import build_model
from learned_prior.policy import DEFAULT_CHECKPOINT, PolicySystem
from learned_prior.pyg_layers import PygGraphLayer, graph_convolutions

SMALL = {"gcn": (4, 8), "fc": (16,), "node_reduction": 2}


def _inputs(batch=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(batch, 384, 3, generator=g), torch.rand(batch, 16, generator=g), torch.rand(batch, 6, generator=g)


def _normalised(model):
    g = torch.Generator().manual_seed(1)
    model.set_normalization(torch.rand(20, 384, 3, generator=g) * 2, torch.rand(20, 16, generator=g),
                            torch.rand(20, 16, generator=g))
    return model.eval()


def test_the_gcnconv_fast_path_equals_pygs_gcnconv_in_the_whole_model(layout):
    torch.manual_seed(0)
    fast = _normalised(build_model("gcn-compact", layout, **SMALL))
    # GCNConv with an option is PyG's own layer; the edges come from the same adjacency buffer
    pyg = _normalised(build_model("gcn-compact", layout, conv="GCNConv", conv_options={"bias": True}, **SMALL))
    assert all(isinstance(c, DenseGCNConv) for c in fast.convs)
    assert all(isinstance(c, PygGraphLayer) and type(c.conv).__name__ == "GCNConv" for c in pyg.convs)
    with torch.no_grad():
        for dense, layer in zip(fast.convs, pyg.convs):
            layer.conv.lin.weight.copy_(dense.weight)
            layer.conv.bias.copy_(torch.randn_like(dense.bias))  # a non-zero bias, so it is checked too
            dense.bias.copy_(layer.conv.bias)
        pyg.reduce.load_state_dict(fast.reduce.state_dict())
        pyg.head.load_state_dict(fast.head.state_dict())
    x = _inputs()
    torch.testing.assert_close(pyg.node_features(x[0]), fast.node_features(x[0]), atol=1e-5, rtol=1e-5)
    with torch.inference_mode():  # the CSR propagation and the plan
        torch.testing.assert_close(pyg(*x), fast(*x), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(InferencePlan(fast)(*x), pyg(*x), atol=1e-5, rtol=1e-5)
    assert InferencePlan.supports(fast) and not InferencePlan.supports(pyg)


@pytest.mark.parametrize("conv, options", [("GraphConv", {}), ("ChebConv", {"K": 3}),
                                           ("GATConv", {"heads": 2, "concat": False}), ("SAGEConv", {})])
def test_a_batch_is_the_disjoint_union_of_its_samples(layout, conv, options):
    torch.manual_seed(0)
    model = _normalised(build_model("gcn-compact", layout, conv=conv, conv_options=options, **SMALL))
    assert [type(c.conv).__name__ for c in model.convs] == [conv, conv]
    assert model.num_parameters() == count_parameters(model.config)["total"]
    t, j, l = _inputs(3)
    with torch.no_grad():
        batched = model(t, j, l)
        one_by_one = torch.cat([model(t[b:b + 1], j[b:b + 1], l[b:b + 1]) for b in range(3)])
    torch.testing.assert_close(batched, one_by_one, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(batched[0], batched[1])  # the samples differ


def test_a_pyg_model_in_the_policy_runs_its_own_forward(layout):
    torch.manual_seed(0)
    model = _normalised(build_model("gcn-compact", layout, conv="GraphConv", **SMALL))
    policy = PolicySystem(model, layout)
    assert policy.backend == "model"
    t, j, l = _inputs(1, seed=4)
    got = policy.predict(j[0].numpy(), t[0].numpy(), l[0].numpy())
    with torch.inference_mode():
        np.testing.assert_allclose(got, model(t, j, l)[0].numpy(), atol=1e-6)


def test_the_edges_are_the_adjacency_buffers_off_diagonal_non_zeros(layout):
    model = build_model("gcn-compact", layout, conv="GraphConv", **SMALL)
    graph = build_graph(layout)
    got = {tuple(e) for e in model.edge_index().t().tolist()}
    assert got == {tuple(e) for e in graph.edge_index.t().tolist()} and len(got) == 2 * graph.num_edges
    assert model.edge_index() is model.edge_index()  # cached
    with torch.no_grad():
        model.adjacency.zero_()  # written to: rebuilt
    assert model.edge_index().shape == (2, 0)


def test_unknown_and_misfitting_convolutions_are_clear_errors(layout):
    with pytest.raises(ValueError, match=r"unknown graph convolution 'NoSuchConv'.*GraphConv, ChebConv, GATConv"):
        build_model("gcn-compact", layout, conv="NoSuchConv", **SMALL)
    with pytest.raises(ValueError, match="unknown graph convolution 'MLP'"):  # in torch_geometric.nn, not a conv
        build_model("gcn-compact", layout, conv="MLP", **SMALL)
    with pytest.raises(ValueError, match=r"ChebConv with options \{\}.*K"):
        build_model("gcn-compact", layout, conv="ChebConv", **SMALL)
    with pytest.raises(ValueError, match=r"gives 8 features per node, not out_channels = 4.*concat: false"):
        build_model("gcn-compact", layout, conv="GATConv", conv_options={"heads": 2}, **SMALL)
    assert {"GCNConv", "GraphConv", "ChebConv", "GATConv", "SAGEConv"} <= set(graph_convolutions())
    assert "MLP" not in graph_convolutions()


def test_a_checkpoint_without_conv_keys_loads_with_the_fast_layers(tmp_path, layout):
    torch.manual_seed(0)
    model = _normalised(build_model("gcn-compact", layout, **SMALL))
    ckpt = read_checkpoint(save_checkpoint(tmp_path / "new.pt", model, layout))
    assert ckpt["model"]["conv"] == "GCNConv" and ckpt["model"]["conv_options"] == {}
    del ckpt["model"]["conv"], ckpt["model"]["conv_options"]  # as checkpoints written before the key
    old, _ = load_checkpoint(write_checkpoint(tmp_path / "old.pt", ckpt), layout)
    assert old.config.conv == "GCNConv" and InferencePlan.supports(old)
    x = _inputs()
    torch.testing.assert_close(old(*x), model(*x), atol=0, rtol=0)


def test_the_shipped_checkpoint_loads_as_a_gcn_with_the_fast_path(layout):
    if not DEFAULT_CHECKPOINT.is_file():
        pytest.skip("no shipped checkpoint")
    assert "conv" not in read_checkpoint(DEFAULT_CHECKPOINT)["model"]  # written before the key: unchanged
    policy = PolicySystem(str(DEFAULT_CHECKPOINT), layout)
    assert policy.model.config.name == "gcn-compact" and policy.model.config.conv == "GCNConv"
    assert policy.backend == "numpy-plan"
