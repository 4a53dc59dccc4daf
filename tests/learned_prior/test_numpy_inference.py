"""NumpyPlan: the InferencePlan at batch 1 with numpy, the path GcnPolicy runs on a CPU."""
import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from learned_prior.inference import InferencePlan
from learned_prior.numpy_inference import NumpyPlan, set_blas_threads
from learned_prior.policy import DEFAULT_CHECKPOINT, GcnPolicy
from test_inference import PLAN_CASES, realistic, trained_like


@pytest.mark.parametrize("name, overrides", PLAN_CASES)
@pytest.mark.parametrize("use_labels", [True, False])
def test_the_numpy_plan_equals_the_models_forward(name, overrides, use_labels, layout):
    model = trained_like(name, layout, use_labels, **overrides)
    plan = NumpyPlan(InferencePlan(model))
    for seed in range(3):
        tactile, joints, labels = realistic(1, seed=seed)
        with torch.inference_mode():
            expected = model(tactile, joints, labels)[0].numpy()
        got = plan(tactile[0].numpy(), joints[0].numpy(), labels[0].numpy() if use_labels else None)
        assert got.shape == (16,) and got.dtype == np.float32
        np.testing.assert_allclose(got, expected, atol=1e-5, rtol=1e-5)
        assert np.abs(expected - model.target_mean.numpy()).max() > 1e-2  # the network, not the mean


def test_labels_are_required_and_only_float32_cpu_plans_run(layout):
    model = trained_like("model-iv", layout, fc=(8,))
    with pytest.raises(ValueError, match="labels"):
        NumpyPlan(InferencePlan(model))(*(t[0].numpy() for t in realistic(1)[:2]))
    with pytest.raises(ValueError, match="float32"):
        NumpyPlan(InferencePlan(model.double()))


def test_the_policy_runs_the_numpy_plan_on_a_cpu(layout):
    policy = GcnPolicy(str(DEFAULT_CHECKPOINT), layout)
    assert isinstance(policy._numpy_plan, NumpyPlan)
    tactile, joints, labels = realistic(1, seed=7)
    with torch.inference_mode():
        expected = policy._plan(tactile, joints, labels)[0].numpy()
    got = policy.predict(joints[0].numpy(), tactile.numpy().reshape(-1), labels[0].numpy())
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)


def test_set_blas_threads_sets_numpys_blas_pool():
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    if not blas:
        pytest.skip("numpy's BLAS is not one threadpoolctl can see")
    before = blas[0]["num_threads"]
    try:
        set_blas_threads(1)
        assert all(i["num_threads"] == 1 for i in threadpool_info() if i["user_api"] == "blas")
    finally:
        set_blas_threads(before)


@pytest.mark.parametrize("name, overrides", [c for c in PLAN_CASES if c[0].startswith("gcn") or "gcn" in c[1]])
def test_the_compiled_sparse_product_gives_the_public_products_numbers(name, overrides, layout):
    """The products with the adjacency through scipy's compiled kernel (into buffers) are the
    numbers of ``adjacency @ h`` bit for bit; float64 inputs take the public product."""
    plan = InferencePlan(trained_like(name, layout, True, **overrides))
    compiled, public = NumpyPlan(plan), NumpyPlan(plan, compiled_sparse=False)
    assert compiled._csr is not None and public._csr is None
    for seed in range(4):
        tactile, joints, labels = (t[0].numpy() for t in realistic(1, seed=seed))
        np.testing.assert_array_equal(compiled(tactile, joints, labels), public(tactile, joints, labels))
        wide = tactile.astype(np.float64)
        np.testing.assert_allclose(compiled(wide, joints, labels), public(tactile, joints, labels), atol=1e-5)
