"""GcnPolicy in a small Drake diagram: constant sources in, the network's prediction out."""
import numpy as np
import pytest
import torch
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from plant.skin_layout import load_layout
from learned_prior.checkpoint import CheckpointError, save_checkpoint
from learned_prior.registry import build_model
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


# ----------------------------------------------------------------------------- one read, one import


@pytest.fixture
def counted(monkeypatch):
    """Counts of torch.load calls, CRC passes (ZipFile.testzip) and plugin file imports."""
    import zipfile

    from learned_prior import registry

    counts = {"load": 0, "crc": 0, "plugin_files": 0}

    def counting(key, real):
        def wrapper(*args, **kwargs):
            counts[key] += 1
            return real(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(torch, "load", counting("load", torch.load))
    monkeypatch.setattr(zipfile.ZipFile, "testzip", counting("crc", zipfile.ZipFile.testzip))
    monkeypatch.setattr(registry, "_load_file", counting("plugin_files", registry._load_file))
    return counts


def test_a_scenarios_policy_reads_its_checkpoint_once(tmp_path, model, layout, counted):
    """The path a scenario takes (hybrid_ctrl.controller._add_policy): validate_policy, then
    policy_system on the same config. One read and one CRC check; later builds (episodes)
    read nothing while the file is unchanged; a rewritten file is read again."""
    from learned_prior.checkpoint import read_checkpoint, write_checkpoint
    from learned_prior.config import PolicyConfig, validate_policy
    from learned_prior.policy import policy_system

    path = save_checkpoint(tmp_path / "best.pt", model, layout)
    config = PolicyConfig(checkpoint=str(path), threads=0)
    validate_policy(config, "paper-384", "s.yaml")
    policy = policy_system(config, layout)
    assert (counted["load"], counted["crc"]) == (1, 1)
    assert policy.backend == "numpy-plan" and read_checkpoint(path, cached=True) is policy.checkpoint
    again = policy_system(config, layout)  # the next episode's policy
    assert (counted["load"], counted["crc"]) == (1, 1)
    state, tactile, labels = inputs(4)
    np.testing.assert_array_equal(again.predict(state[:16], tactile, labels), policy.predict(state[:16], tactile, labels))
    ckpt = read_checkpoint(path)  # uncached: a read of its own
    assert (counted["load"], counted["crc"]) == (2, 2)
    write_checkpoint(path, ckpt)  # the file replaced (a new inode, mtime)
    validate_policy(config, "paper-384", "s.yaml")
    policy_system(config, layout)
    assert (counted["load"], counted["crc"]) == (3, 3)


def test_a_scenarios_plugins_load_once(tmp_path, layout, counted):
    """validate_policy imports the plugin; policy_system (and every later build) finds it
    loaded: one import of the file, one read of the checkpoint of the model it registers."""
    from learned_prior.config import PolicyConfig, validate_policy
    from learned_prior.policy import policy_system
    from learned_prior.registry import load_plugins
    from test_registry import _write_plugin

    plugin = _write_plugin(tmp_path, "plugin-once", module="once_models")
    (module,) = load_plugins([str(plugin)])  # registers the model, so a checkpoint of it can be written
    assert counted["plugin_files"] == 1
    plugin_model = build_model("plugin-once", layout)
    plugin_model.set_normalization(torch.rand(10, 384, 3), torch.rand(10, 16), torch.rand(10, 16) + 1)
    path = save_checkpoint(tmp_path / "once.pt", plugin_model, layout)
    config = PolicyConfig(checkpoint=str(path), plugins=[str(plugin)], threads=0)
    validate_policy(config, "paper-384", "s.yaml")
    policy = policy_system(config, layout)
    policy_system(config, layout)
    assert counted["plugin_files"] == 1 and module.RUNS == [1]  # imported once, found loaded after
    assert counted["load"] == 1 and policy.backend == "model"  # a model no plan serves runs its forward
