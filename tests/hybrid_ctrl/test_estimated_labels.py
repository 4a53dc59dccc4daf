"""``labels: estimated``: the estimator in the diagram in the labels source's place, feeding the
filter (the cautious row while unsure) and the policy, validated, and reported by the summary."""

import numpy as np
import pytest
import torch

import safety_qp.limits as limits_module
from hybrid_ctrl.diagram import build_diagram
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import Scenario, validate
from learned_prior.label_estimator import EstimatorConfig, LabelEstimatorNet, save_estimator
from learned_prior.label_system import LabelEstimatorSystem
from plant.config import ConfigError
from plant.labels import CLASS_KEYS
from plant.skin_layout import load_layout


@pytest.fixture(scope="module")
def heavy_hard_estimator(tmp_path_factory):
    """A real estimator network that says heavy and hard whatever it reads, slippery unsure."""
    layout = load_layout("paper-384")
    net = LabelEstimatorNet(EstimatorConfig(), layout)
    with torch.no_grad():
        net.head[-1].weight.zero_()
        net.head[-1].bias.copy_(torch.tensor([10.0, -10.0, 0.0]))
    return str(save_estimator(tmp_path_factory.mktemp("est") / "est.pt", net, layout))


def _scenario(checkpoint, obj="potato_chip_cylinder", duration=1.0) -> Scenario:
    scenario = Scenario()
    scenario.controller = "policy"
    scenario.station.object = obj
    scenario.recording = False
    scenario.duration = duration
    scenario.safety.enabled = True
    scenario.labels = "estimated"
    scenario.label_estimator.checkpoint = checkpoint
    return scenario


def test_the_estimator_takes_the_labels_sources_place(heavy_hard_estimator):
    hd = build_diagram(validate(_scenario(heavy_hard_estimator), "test"))
    labels = hd.diagram.GetSubsystemByName("labels")
    assert isinstance(labels, LabelEstimatorSystem)
    assert hd.controller.limits_object is None  # the filter is not told which object it holds


def test_before_contact_the_filter_uses_the_cautious_row_over_every_class(heavy_hard_estimator):
    summary = run_episode(validate(_scenario(heavy_hard_estimator, duration=0.15), "test"))
    assert summary["label_estimate"]["first_contact"] is None
    assert summary["safety_limits_row"] == "cautious"
    assert summary["safety_limits_plausible"] == list(CLASS_KEYS)
    assert summary["safety_total_limit"] == limits_module.load_limits().cautious_row(CLASS_KEYS).total_max


def test_after_contact_latched_pairs_narrow_the_row_and_the_summary_says_what_was_estimated(heavy_hard_estimator):
    summary = run_episode(validate(_scenario(heavy_hard_estimator), "test"))
    est = summary["label_estimate"]
    assert est["first_contact"] is not None and est["first_contact"] < 0.8
    assert est["weight"]["estimate"] == "heavy" and not est["weight"]["correct"]  # the chip cylinder is light
    assert est["hardness"]["estimate"] == "hard" and est["hardness"]["correct"]
    assert est["weight"]["confident_at"] == pytest.approx(0.04)  # 5 sure ticks from contact
    assert est["slipperiness"]["confident_at"] is None and not est["all_confident"]
    keys = ["heavy-hard-non_slippery", "heavy-hard-slippery"]
    assert summary["safety_limits_row"] == "cautious" and summary["safety_limits_plausible"] == keys
    assert summary["safety_total_limit"] == limits_module.load_limits().cautious_row(keys).total_max


def test_one_limits_parse_per_episode_with_estimated_labels(heavy_hard_estimator, monkeypatch):
    calls = []
    parse = limits_module.parse_limits
    monkeypatch.setattr(limits_module, "parse_limits", lambda doc, source: calls.append(source) or parse(doc, source))
    limits_module.clear_limits_cache()
    try:
        run_episode(validate(_scenario(heavy_hard_estimator, duration=0.3), "test"))
        run_episode(validate(_scenario(heavy_hard_estimator, duration=0.3), "test"))
    finally:
        limits_module.clear_limits_cache()
    assert calls == [str(limits_module.LIMITS_PATH)]


@pytest.mark.parametrize("change, key", [
    (lambda s: setattr(s, "labels", "guessed"), "labels"),
    (lambda s: setattr(s.label_estimator, "checkpoint", "no/such.pt"), "label_estimator.checkpoint"),
    (lambda s: setattr(s.safety, "labels_override", ["heavy", "hard", "slippery"]), "safety.labels_override"),
    (lambda s: setattr(s, "controller_labels_override", ["heavy", "hard", "slippery"]), "controller_labels_override"),
    (lambda s: setattr(s.label_estimator, "unsure", ["heavy", "light", "hard"]), "label_estimator.unsure"),
    (lambda s: setattr(s.label_estimator, "confirm_ticks", 0), "label_estimator.confirm_ticks"),
    (lambda s: (setattr(s.station, "skin_layout", "xela-368"), setattr(s, "controller", "scripted")),
     "label_estimator.checkpoint"),  # a checkpoint for another skin layout
])
def test_a_bad_estimated_labels_scenario_is_refused_naming_its_key(heavy_hard_estimator, change, key):
    scenario = _scenario(heavy_hard_estimator)
    change(scenario)
    with pytest.raises(ConfigError) as info:
        validate(scenario, "my.yaml")
    assert f"my.yaml: {key}" in str(info.value)


def test_the_hardware_station_takes_the_estimator_too(heavy_hard_estimator):
    scenario = _scenario(heavy_hard_estimator)
    scenario.station_type = "hardware"
    hd = build_diagram(validate(scenario, "test"))
    assert isinstance(hd.diagram.GetSubsystemByName("labels"), LabelEstimatorSystem)
    assert np.isfinite(hd.controller.label_values).all()


def test_unknown_labels_tell_the_filter_nothing_and_the_policy_its_prior():
    scenario = Scenario()
    scenario.controller = "policy"
    scenario.station.object = "sponge"
    scenario.recording = False
    scenario.duration = 0.3
    scenario.labels = "unknown"
    scenario.label_estimator.unsure = ["heavy", "hard", "slippery"]
    hd = build_diagram(validate(scenario, "test"))
    policy_labels = hd.diagram.GetSubsystemByName("controller_labels")
    context = policy_labels.CreateDefaultContext()
    np.testing.assert_array_equal(policy_labels.get_output_port().Eval(context), [0, 1, 1, 0, 0, 1])
    summary = run_episode(validate(scenario, "test"))
    assert summary["safety_limits_row"] == "cautious" and summary["safety_limits_plausible"] == list(CLASS_KEYS)
    assert "label_estimate" not in summary


def test_evaluate_with_estimated_labels_reports_the_estimates_rates(heavy_hard_estimator, tmp_path, capsys):
    import json

    from hybrid_ctrl.cli import main

    out = tmp_path / "report.json"
    assert main(["evaluate", "--labels", "estimated", "--label-estimator", heavy_hard_estimator, "--objects",
                 "potato_chip_cylinder", "--trials", "1", "--duration", "0.8", "--json", str(out), "--no-progress"]) == 0
    report = json.loads(out.read_text())
    assert report["labels"] == "estimated" and report["label_estimator"] == heavy_hard_estimator
    assert report["estimate_correct"]["hardness"] == 1.0 and report["estimate_correct"]["weight"] == 0.0
    assert report["estimate_confident"]["slipperiness"] == 0.0
    assert "labels estimated from touch" in capsys.readouterr().out


def test_the_filter_holds_while_the_estimate_is_unsure_at_most_hold_seconds(heavy_hard_estimator):
    scenario = _scenario(heavy_hard_estimator, duration=1.5)  # slipperiness never latches
    scenario.label_estimator.hold = 0.3
    summary = run_episode(validate(scenario, "test"))
    assert summary["safety_held_ticks"] == 30  # 0.3 s of 10 ms ticks from the first contact
    scenario.label_estimator.hold = 0.0
    assert run_episode(validate(scenario, "test"))["safety_held_ticks"] == 0


def test_an_episode_reads_the_estimator_checkpoint_once(heavy_hard_estimator, monkeypatch):
    import learned_prior.label_estimator as estimator_module

    calls = []
    read = estimator_module.read_format
    monkeypatch.setattr(estimator_module, "read_format", lambda *a, **k: calls.append(a[0]) or read(*a, **k))
    monkeypatch.setattr(estimator_module, "_KEPT", {})
    run_episode(validate(_scenario(heavy_hard_estimator, duration=0.2), "test"))  # validation, then the system
    assert len(calls) == 1
