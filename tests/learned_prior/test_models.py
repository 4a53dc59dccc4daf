"""Models by name (Table I): the graph layer equals PyG's GCNConv, shapes, sizes, no-label variant.

The paper-sized FC layers of models I-III are only built on the meta device (model I would
allocate 1.4 GB); their layer stacks are run for real on shrunken configs."""
import pytest
import torch
from torch_geometric.nn import GCNConv

from plant.skin_layout import load_layout
from learned_prior.graph import build_graph
from learned_prior.models import MODELS, DenseGCNConv, count_parameters, describe_models, model_config
from learned_prior.registry import build_from_config, build_model


@pytest.fixture(scope="module")
def graph(layout):
    return build_graph(layout)


def _inputs(batch=2, n=384, device="cpu", seed=0):
    g = torch.Generator().manual_seed(seed)
    make = (lambda *s: torch.rand(*s, generator=g)) if device == "cpu" else (lambda *s: torch.empty(*s, device=device))
    return make(batch, n, 3), make(batch, 16), make(batch, 6)


def test_dense_gcn_layer_equals_pyg_gcnconv(graph):
    torch.manual_seed(0)
    pyg = GCNConv(3, 14)
    torch.nn.init.normal_(pyg.bias)  # a non-zero bias, so it is checked too
    dense = DenseGCNConv(3, 14)
    with torch.no_grad():
        dense.weight.copy_(pyg.lin.weight)
        dense.bias.copy_(pyg.bias)
    x = torch.randn(5, graph.num_nodes, 3)
    expected = torch.stack([pyg(x[b], graph.edge_index) for b in range(5)])
    got = dense(x, graph.normalized)
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(dense(x[0], graph.normalized), expected[0], atol=1e-5, rtol=1e-5)  # unbatched


def test_dense_gcn_layer_reset_parameters_like_pyg():
    layer = DenseGCNConv(28, 56)
    assert layer.weight.shape == (56, 28) and torch.all(layer.bias == 0)
    bound = (6 / (28 + 56)) ** 0.5  # glorot
    assert layer.weight.abs().max() <= bound and layer.weight.std() > 0.3 * bound
    before = layer.weight.clone()
    layer.reset_parameters()
    assert not torch.equal(before, layer.weight)
    assert "28, 56" in repr(layer)


def test_registry_holds_the_paper_models_and_the_compact_ones():
    assert set(MODELS) == {"model-i", "model-ii", "model-iii", "model-iv", "gcn-compact", "gcn-lite"}
    assert MODELS["model-i"].gcn == (14, 28, 56, 112, 112, 112) and MODELS["model-i"].fc == (8000, 1000, 120, 50)
    assert MODELS["model-ii"].gcn == (14, 28, 56, 112) and MODELS["model-iii"].gcn == (14, 28, 56)
    assert MODELS["model-iv"].gcn == () and MODELS["model-iv"].fc == (1500, 3000, 1500, 700, 350, 100, 50)
    with pytest.raises(KeyError, match="known: model-i"):
        model_config("model-v")


@pytest.mark.parametrize("name, fc_inputs, total", [
    ("model-i", 384 * 112 + 22, 352_409_782), ("model-ii", 384 * 112 + 22, 352_384_470),
    ("model-iii", 384 * 56 + 22, 180_346_086), ("model-iv", 1152 + 22, 12_104_016),
    ("gcn-compact", 384 * 8 + 22, 1_687_766), ("gcn-lite", 384 * 4 + 22, 419_828)])
def test_paper_sizes_on_the_meta_device(name, fc_inputs, total):
    cfg = model_config(name, 384)
    assert cfg.head_inputs == fc_inputs
    model = build_from_config(cfg, device="meta")  # allocates nothing
    assert model.num_parameters() == count_parameters(cfg)["total"] == total
    out = model(*_inputs(2, device="meta"))
    assert out.shape == (2, 16) and out.device.type == "meta"
    first = model.head[0]
    assert first.in_features == fc_inputs
    no_labels = build_from_config(model_config(name, 384, use_labels=False), device="meta")
    assert no_labels.head[0].in_features == fc_inputs - 6
    assert no_labels(_inputs(2, device="meta")[0], _inputs(2, device="meta")[1]).shape == (2, 16)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_model_runs_for_real_on_a_shrunken_head(name, layout, graph):
    """The whole layer stack (graph layers at full size, FC widths shrunk) on a batch of 2."""
    fc = MODELS[name].fc
    small = tuple(max(4, w // 100) for w in fc) if name != "gcn-compact" else fc
    torch.manual_seed(0)
    model = build_model(name, layout, graph=graph, fc=small)
    assert len(model.convs) == len(MODELS[name].gcn)
    t, j, l = _inputs(2)
    out = model(t, j, l)
    assert out.shape == (2, 16) and torch.isfinite(out).all()
    assert model.num_parameters() == count_parameters(model.config)["total"]
    linear = [m for m in model.head if isinstance(m, torch.nn.Linear)]
    relus = [m for m in model.head if isinstance(m, torch.nn.ReLU)]
    assert [m.out_features for m in linear] == list(small) + [16] and len(relus) == len(linear) - 1
    if MODELS[name].gcn:
        assert model.node_features(t).shape == (2, 384, MODELS[name].gcn[-1])
    # no labels: 6 fewer inputs, labels ignored
    torch.manual_seed(0)
    blind = build_model(name, layout, use_labels=False, graph=graph, fc=small)
    assert blind.head[0].in_features == model.head[0].in_features - 6
    torch.testing.assert_close(blind(t, j, l), blind(t, j))
    with pytest.raises(ValueError, match="pass labels"):
        model(t, j)


def test_normalisation_buffers_standardise_inputs_and_target(layout, graph):
    torch.manual_seed(1)
    model = build_model("model-iv", layout, fc=(8,))
    tactile = torch.randn(50, 384, 3) * torch.tensor([0.1, 0.2, 3.0]) + torch.tensor([0.0, 0.0, 1.0])
    joints, target = torch.randn(50, 16) * 0.3 + 0.5, torch.randn(50, 16) * 0.2 - 0.1
    joints[:, 3] = 0.7  # a joint that never moves: std floored, not zero
    stats = model.set_normalization(tactile, joints, target)
    torch.testing.assert_close(model.tactile_mean, tactile.reshape(-1, 3).mean(0), atol=1e-5, rtol=1e-5)
    assert model.joints_std[3] == pytest.approx(1e-3)
    state = model.state_dict()
    assert all(k in state for k in stats)
    t, j, l = tactile[:2], joints[:2], torch.zeros(2, 6)
    torch.testing.assert_close(model(t, j, l), model.forward_normalized(t, j, l) * model.target_std + model.target_mean)


def test_describe_models_reports_every_model_without_allocating(layout):
    info = describe_models(layout)
    assert set(info["models"]) == set(MODELS)
    assert info["models"]["model-i"]["parameters"] == 352_409_782
    assert info["models"]["model-i"]["parameters_no_labels"] == 352_409_782 - 6 * 8000
    assert info["models"]["gcn-compact"]["fc_inputs"] == 3094
    assert info["graph"]["components"] == 1 and info["graph"]["inter_finger_edges"] == 0
    xela = describe_models(load_layout("xela-368"))
    assert xela["models"]["model-i"]["fc_inputs"] == 368 * 112 + 22


def test_a_residual_model_predicts_an_offset_from_the_measured_joints(layout):
    """residual: the network's standardised output is the offset from the joints, so its target
    statistics are those of target - joints and the joints pass straight through."""
    model = build_model("gcn-lite", layout, residual=True)
    tactile, joints = torch.rand(50, 384, 3), torch.rand(50, 16)
    target = joints + 0.01 * torch.randn(50, 16) + 0.05
    stats = model.set_normalization(tactile, joints, target)
    torch.testing.assert_close(stats["target_mean"], (target - joints).mean(0).float())
    with torch.no_grad():
        out = model(tactile, joints, torch.ones(50, 6))
        offset = model.forward_normalized(tactile, joints, torch.ones(50, 6)) * model.target_std + model.target_mean
    torch.testing.assert_close(out, joints + offset)


def test_the_forward_is_its_steps_in_order(layout, graph):
    """forward_steps lists what forward runs: standardise, graph layers, per-node reduction,
    concatenate, the FC layers (ReLU on all but the last), back to radians."""
    from learned_prior.models import Affine, Concat, GraphLayer, Output, Standardize, run_steps

    torch.manual_seed(0)
    model = build_model("gcn-compact", layout, graph=graph, fc=(32, 16))
    model.set_normalization(torch.rand(20, 384, 3), torch.rand(20, 16), torch.rand(20, 16))
    steps = model.forward_steps()
    assert [type(s) for s in steps] == ([Standardize] + [GraphLayer] * 6 + [Affine, Concat] + [Affine] * 3
                                        + [Output])
    assert [s.relu for s in steps if isinstance(s, (GraphLayer, Affine))] == [True] * 7 + [True, True, False]
    assert steps[1].conv is model.convs[0] and steps[7].linear is model.reduce and steps[-2].linear is model.head[-1]
    assert steps[8].labels == 6 and steps[0].mean is model.tactile_mean  # the buffers themselves, not copies
    t, j, l = _inputs(3)
    torch.testing.assert_close(model(t, j, l), run_steps(steps, t, j, l), atol=0, rtol=0)
    torch.testing.assert_close(model.forward_normalized(t, j, l), run_steps(steps[:-1], t, j, l), atol=0, rtol=0)
    mlp = build_model("model-iv", layout, use_labels=False, fc=(8,)).forward_steps()
    assert [type(s) for s in mlp] == [Standardize, Concat, Affine, Affine, Output] and mlp[1].labels == 0
