"""controller_labels_override: the demonstrator plans with other labels than the object's (the
wrong-label test), independently of the labels the safety filter is told."""
import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from hybrid_ctrl.controller import add_controller, planning_spec
from hybrid_ctrl.diagram import nominal_object_pose
from hybrid_ctrl.scenario import SafetyConfig, Scenario, validate
from hybrid_ctrl.scripted import grip_plan
from plant.config import ConfigError
from plant.station import build_sim_station

WRONG = ["heavy", "hard", "slippery"]


def _scenario(controller_labels=(), safety=True):
    scenario = Scenario()
    scenario.station.object = "plastic_tube"  # light, soft, slippery
    scenario.recording = False
    scenario.safety = SafetyConfig(enabled=safety)
    scenario.controller_labels_override = list(controller_labels)
    return validate(scenario, "test")


def _plan(scenario):
    station = build_sim_station(scenario.station)
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station.diagram)
    return add_controller(builder, station.diagram, scenario, station.object_spec, nominal_object_pose(scenario),
                          station.layout)


def test_the_planning_spec_carries_the_override_and_squeezes_harder():
    from plant.objects import load_catalog

    tube = load_catalog().get("plastic_tube")
    assert planning_spec(_scenario(), tube) is tube
    told = planning_spec(_scenario(WRONG), tube)
    assert told.label_names == WRONG and told.dims == tube.dims and told.name == tube.name
    config = _scenario().scripted
    assert grip_plan(told, config).squeeze > grip_plan(tube, config).squeeze  # hard + heavy: deeper


def test_the_override_changes_the_scripted_squeeze_not_the_filters_labels():
    own, wrong = _plan(_scenario()), _plan(_scenario(WRONG))
    times, knots = own.keyframes
    _, wrong_knots = wrong.keyframes
    pinch = times.index(_scenario().scripted.t_pinch)
    assert np.abs(np.asarray(wrong_knots[pinch]) - np.asarray(knots[pinch])).max() > 0.01  # a deeper pinch
    np.testing.assert_array_equal(own.initial_positions, wrong.initial_positions)  # same open posture
    # the filter is still told the tube's true labels and uses its own limits
    np.testing.assert_array_equal(wrong.label_values, own.label_values)
    assert wrong.limits_object == "plastic_tube"


def test_an_unknown_label_is_a_clear_error():
    scenario = Scenario()
    scenario.controller_labels_override = ["heavy", "squishy", "slippery"]
    with pytest.raises(ConfigError, match="controller_labels_override"):
        validate(scenario, "test")
    scenario.controller_labels_override = ["heavy", "light", "hard"]
    with pytest.raises(ConfigError, match="controller_labels_override"):
        validate(scenario, "test")
