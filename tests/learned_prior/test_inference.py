"""InferencePlan: the model's forward with the normalisation folded in, compiled from the
model's own steps, and a weight snapshot; the plans (torch and numpy) equal the forward of the
shipped checkpoint and of every registered model they serve, and refuse the others."""
import types

import numpy as np
import pytest
import torch

from learned_prior.inference import InferencePlan
from learned_prior.models import MODELS, NormalizedModel
from learned_prior.registry import build_model
from learned_prior.policy import DEFAULT_CHECKPOINT, GcnPolicy


def realistic(batch, seed=0):
    """tactile 0-3 N with about a third of the taxels untouched, joints in [-0.5, 1.5] rad, 0/1 labels."""
    g = torch.Generator().manual_seed(seed)
    tactile = 3 * torch.rand(batch, 384, 3, generator=g)
    tactile[torch.rand(batch, 384, generator=g) < 0.3] = 0
    return tactile, 2 * torch.rand(batch, 16, generator=g) - 0.5, torch.rand(batch, 6, generator=g).round()


def trained_like(name, layout, use_labels=True, **overrides):
    """Random weights (non-zero graph biases) and normalisation set from realistic data."""
    torch.manual_seed(0)
    model = build_model(name, layout, use_labels, **overrides)
    with torch.no_grad():
        for conv in model.convs:
            torch.nn.init.normal_(conv.bias, std=0.3)
    tactile, joints, _ = realistic(200, seed=1)
    model.set_normalization(tactile, joints, 2 * torch.rand(200, 16) - 0.5)
    return model.eval()


PLAN_CASES = [  # (model name, build overrides): every kind of layer the plans fold and run
    ("gcn-compact", {}),
    ("model-iv", {"fc": (64, 32)}),
    ("model-iii", {"fc": (64, 32)}),
    ("model-iii", {"gcn": (2, 8, 4), "node_reduction": 3, "fc": (32,)}),  # C_in > C_out: transform first
    ("gcn-lite", {"residual": True}),  # the prediction is added to the measured joints
]


@pytest.mark.parametrize("name, overrides", PLAN_CASES)
@pytest.mark.parametrize("use_labels", [True, False])
def test_the_plan_equals_the_models_forward(name, overrides, use_labels, layout):
    model = trained_like(name, layout, use_labels, **overrides)
    plan = InferencePlan(model)
    for batch in (1, 5):
        tactile, joints, labels = realistic(batch, seed=batch)
        with torch.inference_mode():
            expected = model(tactile, joints, labels)
        got = plan(tactile, joints, labels if use_labels else None)
        assert got.shape == (batch, 16)
        torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)
        assert (expected - model.target_mean).abs().max() > 1e-2  # the network, not only the target mean


def test_labels_are_required_when_the_model_uses_them_and_eval_mode_is(layout):
    model = trained_like("model-iv", layout, fc=(8,))
    with pytest.raises(ValueError, match="labels"):
        InferencePlan(model)(*realistic(1)[:2])
    with pytest.raises(ValueError, match="eval"):
        InferencePlan(model.train())


def test_the_plan_is_a_snapshot_of_the_weights(layout):
    model = trained_like("gcn-compact", layout)
    plan = InferencePlan(model)
    x = realistic(2)
    before = plan(*x)
    with torch.no_grad():  # every kind of state the plan folds, changed in place
        model.convs[0].weight.mul_(1.5)
        model.convs[3].bias.add_(0.2)
        model.reduce.weight.mul_(0.5)
        model.head[0].weight.mul_(-1)
        model.adjacency.mul_(0.9)
    model.set_normalization(*realistic(50, seed=3)[:2], torch.rand(50, 16))
    with torch.inference_mode():
        changed = model(*x)
    assert not torch.allclose(changed, before, atol=1e-3)
    torch.testing.assert_close(plan(*x), before, atol=0, rtol=0)
    torch.testing.assert_close(InferencePlan(model)(*x), changed, atol=1e-5, rtol=1e-5)  # rebuilt: follows


def test_the_policys_predict_equals_the_shipped_models_forward(layout):
    policy = GcnPolicy(str(DEFAULT_CHECKPOINT), layout)
    for seed in range(3):
        tactile, joints, labels = realistic(1, seed)
        with torch.inference_mode():
            expected = policy.model(tactile, joints, labels)[0].numpy()
        got = policy.predict(joints[0].numpy(), tactile.numpy().reshape(-1), labels[0].numpy())
        np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)


# ----------------------------------------------------------------------------- plans from the model's steps


def relative_error(got, expected) -> float:
    """max |got - expected| over max |expected|."""
    got, expected = np.asarray(got, np.float64), np.asarray(expected, np.float64)
    return float(np.abs(got - expected).max() / np.abs(expected).max())


def assert_plans_equal_forward(model, batches=(1, 3)):
    """The torch plan (batch 1 and a batch) and the numpy plan (batch 1) against ``model(...)``
    in eval mode, within 1e-5 relative."""
    from learned_prior.numpy_inference import NumpyPlan

    plan, numpy_plan = InferencePlan(model), NumpyPlan(model)
    for batch in batches:
        for seed in range(2):
            tactile, joints, labels = realistic(batch, seed=10 * batch + seed)
            with torch.inference_mode():
                expected = model(tactile, joints, labels)
                assert relative_error(plan(tactile, joints, labels), expected) < 1e-5
            if batch == 1:
                got = numpy_plan(tactile[0].numpy(), joints[0].numpy(), labels[0].numpy())
                assert relative_error(got, expected[0]) < 1e-5


def test_the_plans_equal_the_shipped_checkpoints_forward(layout):
    from learned_prior.checkpoint import load_checkpoint

    model, _ = load_checkpoint(DEFAULT_CHECKPOINT, layout, "gcn-compact")
    assert not model.training and InferencePlan.supports(model)
    assert_plans_equal_forward(model)


SHRUNKEN_FC = {"model-i": (32, 16), "model-ii": (32, 16), "model-iii": (32, 16), "model-iv": (64, 32)}


@pytest.mark.parametrize("name", sorted(MODELS))  # the built-in registered models (a test's plugin may be registered too)
def test_the_plans_equal_a_fresh_model_of_every_registered_model(name, layout):
    """Every built-in registered model is served (the paper's FC widths shrunk: model-i's
    first layer alone would be 1.4 GB), and both plans give its forward's numbers."""
    overrides = {"fc": SHRUNKEN_FC[name]} if name in SHRUNKEN_FC else {}
    model = trained_like(name, layout, True, **overrides)
    assert InferencePlan.refusal(model) is None
    assert_plans_equal_forward(model)


class _OwnForward(NormalizedModel):
    """A policy model with a forward of its own and no forward_steps."""

    def __init__(self):
        super().__init__()
        self.config = types.SimpleNamespace(name="own-forward", num_taxels=384, use_labels=True)
        self.fc = torch.nn.Linear(3 + 16 + 6, 16)

    def forward(self, tactile, joints, labels):
        return self.fc(torch.cat([tactile.mean(1), joints, labels], 1))


def test_a_model_no_plan_serves_is_refused_with_the_reason_and_the_policy_runs_its_forward(layout):
    from learned_prior.numpy_inference import NumpyPlan

    own = _OwnForward().eval()
    pyg = build_model("gcn-compact", layout, conv="GraphConv", fc=(16,)).eval()
    relu_last = build_model("model-iv", layout, fc=(8,)).eval()
    relu_last.head.append(torch.nn.ReLU())  # the output layer's ReLU: Output cannot fold into it
    cases = [(own, r"_OwnForward 'own-forward': it does not state its forward as steps \(forward_steps"),
             (pyg, r"TactileJointModel 'gcn-compact': step 1 GraphLayer \(PygGraphLayer\): a plan serves "
                   r"DenseGCNConv graph layers"),
             (relu_last, r"step 3 Affine \(Linear\): the last FC layer has a ReLU")]
    for model, message in cases:
        assert not InferencePlan.supports(model) and "no InferencePlan for" in InferencePlan.refusal(model)
        for make in (InferencePlan, NumpyPlan):
            with pytest.raises(ValueError, match=r"no InferencePlan for .*" + message):
                make(model)
        policy = GcnPolicy(model, layout)
        assert policy.backend == "model" and policy._plan is None
        tactile, joints, labels = realistic(1, seed=3)
        with torch.inference_mode():
            expected = model(tactile, joints, labels)[0].numpy()
        got = policy.predict(joints[0].numpy(), tactile.numpy().reshape(-1), labels[0].numpy())
        np.testing.assert_allclose(got, expected, atol=1e-6, rtol=0)
