"""The learned policy as the controller (``controller: policy``): a tiny randomly initialised
gcn-compact checkpoint drives short episodes on the sim station and the hardware loopback."""
import json

import numpy as np
import pytest
import torch
from pydrake.systems.analysis import Simulator

from hybrid_ctrl.cli import main
from hybrid_ctrl.diagram import build_diagram
from hybrid_ctrl.scenario import PolicyConfig, Scenario, SafetyConfig, validate
from hybrid_ctrl.scripted import open_posture
from learned_prior.checkpoint import save_checkpoint
from learned_prior.registry import build_model
from learned_prior.policy import GcnPolicy
from plant.config import ConfigError
from plant.hardware_station import HardwareConfig
from plant.skin_layout import load_layout


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    layout = load_layout("paper-384")
    torch.manual_seed(0)
    model = build_model("gcn-compact", layout, fc=(32, 16))
    model.set_normalization(torch.rand(20, 384, 3), torch.rand(20, 16), torch.rand(20, 16))
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt", model, layout)


def test_simulate_with_the_policy_writes_a_summary(tmp_path, checkpoint, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--object", "sponge", "--controller", "policy", "--checkpoint", str(checkpoint),
                 "--duration", "0.5", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "policy" and summary["object"] == "sponge"
    assert summary["policy_checkpoint"] == str(checkpoint)
    assert summary["policy_updates"] >= 49 and summary["policy_holds"] == 0  # one pass per 10 ms
    assert summary["ik_converged"] is None  # the policy plans nothing
    assert summary["scenario"]["policy"]["checkpoint"] == str(checkpoint)


def test_a_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    missing = tmp_path / "nope.pt"
    assert main(["simulate", "--controller", "policy", "--checkpoint", str(missing), "--duration", "0.1",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "policy.checkpoint" in err and str(missing) in err and "no such checkpoint" in err


def test_a_corrupt_checkpoint_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["simulate", "--controller", "policy", "--checkpoint", str(bad), "--duration", "0.1",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "policy.checkpoint" in err and str(bad) in err


def test_checkpoint_without_the_policy_controller_is_refused(tmp_path, checkpoint, capsys):
    assert main(["simulate", "--controller", "scripted", "--checkpoint", str(checkpoint), "--duration", "0.1",
                 "--out", str(tmp_path / "run")]) == 2
    assert "--controller policy" in capsys.readouterr().err


def test_a_checkpoint_for_another_layout_is_refused(checkpoint):
    scenario = Scenario(controller="policy", policy=PolicyConfig(checkpoint=str(checkpoint)))
    scenario.station.skin_layout = "xela-368"
    with pytest.raises(ConfigError, match=r"policy\.checkpoint: .*paper-384.*xela-368"):
        validate(scenario, "s.yaml")


@pytest.mark.parametrize("blend", [0.0, 1.5])
def test_blend_out_of_range_names_the_key(checkpoint, blend):
    scenario = Scenario(controller="policy", policy=PolicyConfig(checkpoint=str(checkpoint), blend=blend))
    with pytest.raises(ConfigError, match=r"s\.yaml: policy\.blend: .*" + str(blend)):
        validate(scenario, "s.yaml")


def test_the_policy_drives_the_hardware_loopback(checkpoint):
    """Same controller half over LCM: the policy reads the hardware station's ports, its
    proposal goes through the safety filter, and the hand starts in the open posture."""
    scenario = validate(Scenario(station_type="hardware", hardware=HardwareConfig(lcm_url="memq://"),
                                 safety=SafetyConfig(enabled=True), controller="policy",
                                 policy=PolicyConfig(checkpoint=str(checkpoint)),
                                 controller_labels_override=["heavy", "hard", "slippery"]), "test")
    scenario.station.object = "sponge"
    loop = build_diagram(scenario, loopback=True)
    wiring = {(dst.get_name(), dst.get_input_port(i).get_name()): (src.get_name(), src.get_output_port(o).get_name())
              for (dst, i), (src, o) in loop.diagram.connection_map().items()}
    assert isinstance(loop.controller.controller, GcnPolicy)
    assert wiring[("safety_filter", "proposal")] == ("controller", "proposal")
    assert wiring[("controller", "hand.state")] == ("station", "hand.state")
    assert wiring[("controller", "hand.tactile")] == ("station", "hand.tactile")
    assert wiring[("controller", "labels")] == ("controller_labels", "y0")  # told other labels
    assert wiring[("safety_filter", "labels")] == ("labels", "y0")  # the filter: the sponge's
    np.testing.assert_allclose(loop.controller.initial_positions, open_posture())
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.setup_context(context)
    simulator.AdvanceTo(0.1)
    policy = loop.controller.controller
    status = policy.GetOutputPort("status").Eval(policy.GetMyContextFromRoot(context))
    assert status[2] >= 5  # forward passes ran on what came back over LCM


def test_evaluate_runs_the_policy(tmp_path, checkpoint, capsys):
    out = tmp_path / "eval.json"
    assert main(["evaluate", "--controller", "policy", "--checkpoint", str(checkpoint), "--objects", "sponge",
                 "--trials", "1", "--duration", "0.3", "--json", str(out), "--no-progress"]) == 0
    report = json.loads(out.read_text())
    assert report["controller"] == "policy" and report["policy_checkpoint"] == str(checkpoint)
    assert len(report["results"]) == 1 and not report["results"][0].get("error")


def test_the_shipped_default_checkpoint_fits_the_default_layout():
    """An empty policy.checkpoint means learned_prior/data/gcn-compact.pt (package data)."""
    from learned_prior.policy import DEFAULT_CHECKPOINT

    if not DEFAULT_CHECKPOINT.is_file():
        pytest.skip("no shipped checkpoint")
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20e6
    validate(Scenario(controller="policy"), "test")  # reads it and checks the layout fingerprint
