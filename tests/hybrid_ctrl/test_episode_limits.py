"""The limits table in an episode: parsed once (scenario validation, the filter and the summary
share one table), and the summary reports the row the filter reports in force, the cautious
row of uncertain labels included."""

import numpy as np
import pytest

import hybrid_ctrl.controller as controller
import hybrid_ctrl.summary as summary_module
import safety_qp.limits as limits_module
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import SafetyConfig, Scenario, validate

UNSURE_HARDNESS = [0.97, 0.03, 0.5, 0.5, 0.02, 0.98]  # light and slippery sure, hard or soft not


def _scenario(obj="sponge", duration=0.5, **safety) -> Scenario:
    scenario = Scenario()
    scenario.station.object = obj
    scenario.recording = False
    scenario.duration = duration
    scenario.safety = SafetyConfig(enabled=True, **safety)
    return scenario


@pytest.fixture
def parse_calls(monkeypatch):
    """The sources :func:`safety_qp.limits.parse_limits` parses, from a cleared cache."""
    calls = []
    parse = limits_module.parse_limits
    monkeypatch.setattr(limits_module, "parse_limits", lambda doc, source: calls.append(source) or parse(doc, source))
    limits_module.clear_limits_cache()
    yield calls
    limits_module.clear_limits_cache()


def test_one_limits_parse_per_episode(parse_calls, tmp_path, monkeypatch):
    path = tmp_path / "my_limits.yaml"
    path.write_text(limits_module.LIMITS_PATH.read_text())
    scenario = validate(_scenario(limits=str(path)), "test")  # validation reads it (objects, values) ...

    def recompute(*args, **kwargs):
        raise AssertionError("the summary reads the row the filter reports; it loads no table")

    monkeypatch.setattr(summary_module, "load_safety_limits", recompute)
    summary = run_episode(scenario)  # ... the filter and the summary use that table
    assert parse_calls == [str(path)]
    assert summary["safety_ticks"] == 50 and summary["safety_total_limit"] == 3.0  # the sponge's override
    assert summary["safety_limits_row"] == "light-soft-non_slippery"
    assert summary["safety_limits_plausible"] == ["light-soft-non_slippery"]
    run_episode(validate(_scenario(limits=str(path)), "test"))  # the next episode: the same table
    assert parse_calls == [str(path)]


def test_the_summary_reports_the_cautious_row_the_filter_reports(parse_calls, monkeypatch):
    """The filter told probabilities (an estimator's stand-in) instead of the object's labels."""
    def told(scenario, spec, source="<scenario>"):
        return np.array(UNSURE_HARDNESS), spec.name

    monkeypatch.setattr(controller, "controller_labels", told)
    summary = run_episode(validate(_scenario("potato_chip_cylinder"), "test"))
    table = limits_module.load_limits()
    keys = ["light-hard-slippery", "light-soft-slippery"]
    assert summary["safety_limits_row"] == "cautious" and summary["safety_limits_class_index"] == -2
    assert summary["safety_limits_plausible"] == keys
    assert summary["safety_total_limit"] == table.cautious_row(keys).total_max == 5.0  # not the hard row's 12
    assert summary["safety_max_force_ratio"] == pytest.approx(summary["peak_total_normal_force"] / 5.0)
    assert parse_calls == [str(limits_module.LIMITS_PATH)]

    scenario = _scenario("potato_chip_cylinder", duration=0.1)
    scenario.safety.enabled = False  # no filter: the row it would use
    off = run_episode(validate(scenario, "test"))
    assert (off["safety_limits_row"], off["safety_total_limit"]) == ("cautious", 5.0)
