"""The label estimator: network, checkpoints, the latch rule, training, and its LeafSystem."""

import json

import numpy as np
import pytest
import torch
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from learned_prior.checkpoint import CheckpointError
from learned_prior.demos import Header, Trial, write_demos
from learned_prior.label_data import first_contact, make_samples, touch_trials, window_ticks
from learned_prior.label_estimator import (
    EstimatorConfig,
    LabelEstimatorNet,
    load_estimator,
    read_estimator,
    save_estimator,
    six_probabilities,
)
from learned_prior.label_system import LabelEstimatorSystem
from learned_prior.train_labels import LabelTrainConfig, fit, latch
from plant.skin_layout import load_layout

N = 384


def biased_net(layout, logits):
    """A real network whose output is ``logits`` whatever it reads (head weights zeroed)."""
    torch.manual_seed(0)
    net = LabelEstimatorNet(EstimatorConfig(), layout)
    last = net.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(logits, dtype=torch.float32))
    return net


def test_the_network_reads_a_window_and_gives_three_logits(layout):
    net = LabelEstimatorNet(EstimatorConfig(), layout)
    out = net(torch.randn(3, 10, N, 3), torch.randn(3, 161))
    assert out.shape == (3, 3)
    p = six_probabilities(np.array([[0.8, 0.1, 0.5]]))
    np.testing.assert_allclose(p, [[0.2, 0.8, 0.9, 0.1, 0.5, 0.5]])


def test_a_checkpoint_round_trips_and_one_for_another_layout_is_refused(tmp_path, layout):
    net = biased_net(layout, [1.0, -2.0, 0.5])
    path = save_estimator(tmp_path / "est.pt", net, layout, {"seed": 3})
    again, ckpt = load_estimator(path, layout)
    assert ckpt["training"]["seed"] == 3 and ckpt["config"]["frames"] == 10
    w, g = torch.randn(2, 10, N, 3), torch.randn(2, 161)
    torch.testing.assert_close(again(w, g), net.eval()(w, g))
    torch.load(path, weights_only=True)  # plain values and tensors only
    with pytest.raises(CheckpointError, match="skin layout 'paper-384'"):
        load_estimator(path, load_layout("xela-368"))


def test_a_damaged_or_foreign_checkpoint_is_refused(tmp_path, layout):
    path = save_estimator(tmp_path / "est.pt", biased_net(layout, [0, 0, 0]), layout)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 8] = b"\x00" * 8
    bad = tmp_path / "bad.pt"
    bad.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="bad.pt"):
        read_estimator(bad)
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a label-estimator checkpoint"):
        read_estimator(tmp_path / "other.pt")


def test_a_property_latches_after_consecutive_sure_ticks_on_one_side():
    p = np.array([[0.5, 0.95, 0.2],
                  [0.95, 0.5, 0.05],
                  [0.5, 0.95, 0.05],
                  [0.05, 0.95, 0.05],
                  [0.95, 0.95, 0.05]])
    choice, tick = latch(p, threshold=0.9, confirm_ticks=2)
    assert choice.tolist() == [-1, 1, 0]  # heavy is never sure twice in a row on one side
    assert tick.tolist() == [-1, 3, 2]


def test_first_contact_and_window_ticks():
    tactile = np.zeros((20, N, 3), np.float32)
    tactile[7:, 0, 2] = 0.3
    assert first_contact(tactile, 0.2) == 7
    assert first_contact(tactile, 0.5) is None
    cfg = EstimatorConfig(frames=3, stride=4)
    assert window_ticks(5, cfg).tolist() == [0, 1, 5]


# ----------------------------------------------------------------------------- training


def synthetic_file(path, layout, trials_per_object=4, seed=0):
    """Two objects: 'heavy_soft' presses the index taxels at 2 N, 'light_hard' at 0.5 N."""
    rng = np.random.default_rng(seed)
    header = Header.from_layout(layout)
    trials = []
    for name, labels, force in (("heavy_soft", (0, 1, 0, 1, 1, 0), 2.0), ("light_hard", (1, 0, 1, 0, 1, 0), 0.5)):
        for k in range(trials_per_object):
            T = 160
            tactile = np.zeros((T, N, 3), np.float32)
            index = np.flatnonzero(np.asarray(layout.fingers) == "index")[:20]
            tactile[40:, index, 2] = force * (1 + 0.1 * rng.standard_normal((T - 40, index.size)))
            q = np.tile(np.linspace(0, 0.5, 16), (T, 1))
            trials.append(Trial(f"{name}/{k:04d}", np.arange(T) * 0.01, q, q, tactile, np.array(labels, float),
                                np.tile([1, 0, 0, 0, 0, 0, 0.02], (T, 1)), np.zeros((T, 5)),
                                {"object": name, "success": True}))
    return write_demos(path, header, trials)


def test_training_learns_a_separable_property_resumes_and_writes_its_figures(tmp_path, layout):
    data = synthetic_file(tmp_path / "touch.h5", layout, 6)
    test = synthetic_file(tmp_path / "test.h5", layout, 2, seed=1)
    cfg = LabelTrainConfig(data=[str(data)], out=tmp_path / "run", test=[str(test)], epochs=3, batch=16,
                           lr=5e-3, progress=False, validation_fraction=0.34)
    first = fit(cfg)
    assert len(first["history"]) == 3
    cfg.epochs = 6
    metrics = fit(cfg)  # resumes from last.pt: three more epochs
    assert [h["epoch"] for h in metrics["history"]] == [1, 2, 3, 4, 5, 6]
    result = metrics["test"][str(test)]
    assert result["trials"] == 4
    assert result["per_property"]["heavy"]["accuracy"] == 1.0
    assert result["per_property"]["soft"]["accuracy"] == 1.0
    assert (tmp_path / "run" / "confusion.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert saved["test"][str(test)]["confusion"]["heavy"] == [[2, 0], [0, 2]]
    assert read_estimator(tmp_path / "run" / "best.pt")["metrics"]["validation"]["trials"] == 4


def test_samples_start_at_first_contact(tmp_path, layout):
    from learned_prior.demos import load_demos

    trials = touch_trials(load_demos(synthetic_file(tmp_path / "t.h5", layout, 1)), EstimatorConfig())
    samples = make_samples(trials, EstimatorConfig(), grid=(0.1, 0.5, 5.0))
    assert len(make_samples(trials, EstimatorConfig())) == 2 * (15 + 18)  # contact at 0.4 s, trials 1.6 s long
    assert len(samples) == 4  # 5.0 s lies past the 1.6 s trials
    assert samples.tick.tolist() == [50, 90, 50, 90]
    w, g, y = samples.batch([0, 2])
    assert w.shape == (2, 10, N, 3) and g.shape == (2, 161)
    assert y.tolist() == [[1, 1, 0], [0, 0, 0]]


# ----------------------------------------------------------------------------- the system


def run_system(tmp_path, layout, logits, tactile, q=None, seconds=0.2, **kwargs):
    path = save_estimator(tmp_path / "est.pt", biased_net(layout, logits), layout)
    builder = DiagramBuilder()
    est = builder.AddSystem(LabelEstimatorSystem(path, layout, 0.01, 0.9, **kwargs))
    state = builder.AddSystem(ConstantVectorSource(np.zeros(32) if q is None else q))
    skin = builder.AddSystem(ConstantVectorSource(np.asarray(tactile, float).reshape(-1)))
    builder.Connect(state.get_output_port(), est.GetInputPort("hand.state"))
    builder.Connect(skin.get_output_port(), est.GetInputPort("hand.tactile"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(seconds)
    ctx = est.GetMyContextFromRoot(sim.get_context())
    return {name: est.GetOutputPort(name).Eval(ctx) for name in ("labels", "policy_labels", "confidence", "status", "hold")}


def test_before_contact_every_pair_is_unsure(tmp_path, layout):
    out = run_system(tmp_path, layout, [10.0, -10.0, 0.0], np.zeros((N, 3)))
    np.testing.assert_allclose(out["labels"], 0.5)
    assert out["status"][0] == -1 and out["status"][5] == 0  # no contact, no network pass


def test_after_contact_sure_pairs_latch_and_an_unsure_one_stays_a_probability(tmp_path, layout):
    tactile = np.zeros((N, 3))
    tactile[:5, 2] = 0.1  # 0.5 N in all
    out = run_system(tmp_path, layout, [10.0, -10.0, 0.0], tactile, confirm_ticks=5)
    np.testing.assert_allclose(out["labels"], [0, 1, 1, 0, 0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(out["confidence"], [1, 1, 0.5], atol=1e-6)
    status = out["status"]
    assert status[0] == 0.0  # contact at the first tick
    assert status[1] == pytest.approx(0.04) and status[2] == pytest.approx(0.04)  # 5 ticks: 0 .. 4
    assert status[3] == -1


def test_the_policy_reads_the_unsure_prior_until_a_pair_latches(tmp_path, layout):
    tactile = np.zeros((N, 3))
    tactile[:5, 2] = 0.1
    prior = np.array([0, 1, 1, 0, 0, 1.0])  # heavy, hard, slippery
    out = run_system(tmp_path, layout, [-10.0, 10.0, 0.0], tactile, unsure_values=prior)
    np.testing.assert_allclose(out["policy_labels"], [1, 0, 0, 1, 0, 1], atol=1e-6)  # latched light, soft; prior slippery


def test_a_non_finite_frame_holds_the_estimate(tmp_path, layout):
    tactile = np.zeros((N, 3))
    tactile[:5, 2] = 0.1
    tactile[7, 1] = np.nan
    out = run_system(tmp_path, layout, [10.0, -10.0, 0.0], tactile, seconds=0.1)
    assert out["status"][4] == 10  # every tick held (the ticks at 0, 0.01, .., 0.09)
    assert out["status"][5] == 0
    np.testing.assert_allclose(out["labels"], 0.5)


def test_a_control_period_it_was_not_trained_at_is_refused(tmp_path, layout):
    path = save_estimator(tmp_path / "est.pt", biased_net(layout, [0, 0, 0]), layout)
    with pytest.raises(ValueError, match="0.01 s it was trained at"):
        LabelEstimatorSystem(path, layout, 0.02)


@pytest.mark.parametrize("seconds, held", [(0.05, 1.0), (0.2, 0.0)])
def test_the_hold_lasts_while_slipperiness_is_unsure_at_most_hold_seconds(tmp_path, layout, seconds, held):
    tactile = np.zeros((N, 3))
    tactile[:5, 2] = 0.1
    out = run_system(tmp_path, layout, [10.0, -10.0, 0.0], tactile, seconds=seconds, hold=0.1)
    assert out["hold"][0] == held


def test_no_hold_once_hardness_and_slipperiness_latch(tmp_path, layout):
    tactile = np.zeros((N, 3))
    tactile[:5, 2] = 0.1
    out = run_system(tmp_path, layout, [0.0, -10.0, 10.0], tactile, seconds=0.1, hold=1.0)  # weight unsure
    assert out["hold"][0] == 0.0


def test_the_commands_train_and_measure(tmp_path, layout, capsys):
    from hybrid_ctrl.cli import main

    data = synthetic_file(tmp_path / "touch.h5", layout, 3)
    out = tmp_path / "run"
    assert main(["train-labels", "--data", str(data), "--out", str(out), "--epochs", "1", "--no-progress"]) == 0
    assert "validation:" in capsys.readouterr().out
    assert main(["label-accuracy", "--checkpoint", str(out / "best.pt"), "--data", str(data), "--out",
                 str(tmp_path / "acc")]) == 0
    printed = capsys.readouterr().out
    assert "heavy     accuracy" in printed and (tmp_path / "acc" / "accuracy.json").is_file()
    assert main(["label-accuracy", "--checkpoint", str(tmp_path / "missing.pt"), "--data", str(data)]) == 2


def test_lift_off_is_the_first_tick_3_mm_above_the_start():
    from types import SimpleNamespace

    from learned_prior.label_data import lift_off

    pose = np.tile([1.0, 0, 0, 0, 0.1, 0.0, 0.02], (50, 1))
    pose[30:, 6] = 0.0235
    assert lift_off(SimpleNamespace(object_pose=pose, attrs={})) == 30
    assert lift_off(SimpleNamespace(object_pose=pose[:30], attrs={})) is None
    assert lift_off(SimpleNamespace(object_pose=pose, attrs={"has_object_pose": False})) is None
