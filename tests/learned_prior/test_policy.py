"""GcnPolicy in a small Drake diagram: constant sources in, the network's prediction out."""
import numpy as np
import pytest
import torch
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from plant.skin_layout import load_layout
from learned_prior.checkpoint import CheckpointError, save_checkpoint
from learned_prior.models import build_model
from learned_prior.policy import STATUS_HELD, STATUS_HOLDS, STATUS_UPDATES, GcnPolicy


@pytest.fixture(scope="module")
def model(layout):
    torch.manual_seed(0)
    m = build_model("gcn-compact", layout, fc=(32, 16))
    m.set_normalization(torch.rand(20, 384, 3), torch.rand(20, 16), torch.rand(20, 16))
    return m.eval()


def inputs(seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0, 1, 16)
    return np.concatenate([q, np.zeros(16)]), rng.uniform(0, 2, 3 * 384), np.array([1.0, 0, 0, 1, 1, 0])


def run(policy, state, tactile, labels, duration=0.05):
    builder = DiagramBuilder()
    system = builder.AddSystem(policy)
    for name, value in (("hand.state", state), ("hand.tactile", tactile), ("labels", labels)):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), system.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = system.GetMyContextFromRoot(simulator.get_context())
    return (system.GetOutputPort("proposal").Eval(context), system.GetOutputPort("status").Eval(context))


def test_ports_and_the_proposal_is_the_networks_prediction(model, layout):
    policy = GcnPolicy(model, layout)
    assert policy.get_input_port(0).get_name() == "hand.state" and policy.get_input_port(0).size() == 32
    assert policy.GetInputPort("hand.tactile").size() == 3 * 384 and policy.GetInputPort("labels").size() == 6
    assert policy.GetOutputPort("proposal").size() == 16
    state, tactile, labels = inputs()
    proposal, status = run(policy, state, tactile, labels, 0.05)
    with torch.inference_mode():
        expected = model(torch.tensor(tactile, dtype=torch.float32).reshape(1, 384, 3),
                         torch.tensor(state[:16], dtype=torch.float32)[None],
                         torch.tensor(labels, dtype=torch.float32)[None])[0].numpy()
    np.testing.assert_allclose(proposal, expected, atol=1e-6)
    # ticks at t = 0, 0.01, ..., 0.04 (the one at 0.05 runs at the start of the next step)
    assert status[STATUS_UPDATES] == 5 and status[STATUS_HOLDS] == 0


def test_nan_inputs_hold_the_last_proposal(model, layout):
    state, tactile, labels = inputs(1)
    tactile[7] = np.nan
    proposal, status = run(GcnPolicy(model, layout), state, tactile, labels, 0.03)
    np.testing.assert_allclose(proposal, state[:16])  # nothing valid yet: the measured q held
    assert status[STATUS_HELD] == 1 and status[STATUS_HOLDS] == 3 and status[STATUS_UPDATES] == 0


def test_policy_from_a_checkpoint_and_its_layout_check(tmp_path, model, layout):
    path = save_checkpoint(tmp_path / "best.pt", model, layout)
    policy = GcnPolicy(str(path), layout, control_period=0.02, blend=0.5)
    assert policy.checkpoint["model"]["name"] == "gcn-compact"
    state, tactile, labels = inputs(2)
    proposal, status = run(policy, state, tactile, labels, 0.04)
    assert np.all(np.isfinite(proposal)) and status[STATUS_UPDATES] == 2  # t = 0, 0.02
    with pytest.raises(CheckpointError, match="paper-384"):
        GcnPolicy(str(path), load_layout("xela-368"))
    with pytest.raises(ValueError, match="blend"):
        GcnPolicy(model, layout, blend=0.0)
    with pytest.raises(ValueError, match="368 taxels"):
        GcnPolicy(model, load_layout("xela-368"))


def test_finite_inputs_whose_sum_overflows_still_run_the_network(model, layout):
    """The policy's one-sum check of its inputs is only a shortcut: entries near the float limit
    (their sum is inf) are finite, so the network runs (its float32 output is then not finite,
    and held)."""
    state, tactile, labels = inputs(3)
    tactile[[0, 3]] = 1.5e308
    _, status = run(GcnPolicy(model, layout), state, tactile, labels, 0.02)
    assert status[STATUS_UPDATES] == 2
