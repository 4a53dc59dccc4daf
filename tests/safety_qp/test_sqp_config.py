"""SafetyConfig: its validation names safety.<field> and the value; the filter is built from it
(keyword arguments replace single fields); the limits YAML loads through the typed reader."""

import dataclasses

import pytest

from plant.config import ConfigError
from safety_qp.config import SafetyConfig, validate_safety
from safety_qp.filter import SafetyCore
from safety_qp.limits import LIMITS_PATH, load_limits, parse_limits
from safety_qp.system import SafetyFilter


@pytest.mark.parametrize("field, value, message", [
    ("horizon", 0, "expected an integer >= 1, got 0"),
    ("contact_memory", -1.0, "expected seconds >= 0, got -1.0"),
    ("force_rise_time", -0.5, "expected seconds >= 0, got -0.5"),
    ("free_finger_speed", 0.0, "expected rad/s > 0, got 0.0"),
    ("contact_finger_speed", -2.0, "expected rad/s > 0, got -2.0"),
    ("free_finger_engage", -0.1, "got -0.1"),
    ("free_finger_ramp", 0.7, "expected a fraction in [0, free_finger_engage = 0.5] of the total limit, got 0.7"),
    ("max_joint_speed", 2000.0, "expected rad/s in (0, 1000], got 2000.0"),
    ("min_grip_engage", -1.0, "got -1.0"),
    ("labels_override", ["heavy", "slimy", "soft"], "unknown label 'slimy'"),
    ("label_confidence", 0.5, "expected a probability in (0.5, 1], got 0.5"),
    ("label_confidence", 1.01, "expected a probability in (0.5, 1], got 1.01"),
    ("label_confidence", float("nan"), "expected a probability in (0.5, 1], got nan"),
    ("limits", "no_such_limits.yaml", "no such limits file 'no_such_limits.yaml'"),
])
def test_validation_names_the_field_and_value(field, value, message):
    with pytest.raises(ConfigError) as error:
        validate_safety(dataclasses.replace(SafetyConfig(), **{field: value}), "my.yaml")
    assert str(error.value).startswith(f"my.yaml: safety.{field}: ") and message in str(error.value)


def test_the_defaults_are_valid():
    assert validate_safety(SafetyConfig(), "x") == SafetyConfig()


def test_the_core_reads_its_config_and_keyword_fields_replace_single_ones(layout, limits, kinematics):
    config = SafetyConfig(horizon=3, max_joint_speed=2.0, contact_finger_speed=1.0, servo_lag=False,
                          min_grip_engage=0.8)
    core = SafetyCore(layout, limits, kinematics=kinematics, control_period=0.02, config=config)
    assert core.config is not config and core.config == config
    assert core.qp.H == 3 and core.qp.settings.rate_limit == pytest.approx(0.04)
    assert core.contact_finger_step == pytest.approx(0.02) and not core.servo_lag and core.min_grip_engage == 0.8
    again = SafetyCore(layout, limits, kinematics=kinematics, config=config, horizon=1)
    assert again.qp.H == 1 and again.config.max_joint_speed == 2.0 and config.horizon == 3
    with pytest.raises(TypeError):
        SafetyCore(layout, limits, kinematics=kinematics, no_such_setting=1.0)
    with pytest.raises(ConfigError, match="safety.force_rise_time"):
        SafetyCore(layout, limits, kinematics=kinematics, config=dataclasses.replace(config, force_rise_time=-1.0))


def test_the_filter_loads_the_limits_its_config_names(tmp_path, layout, kinematics):
    text = LIMITS_PATH.read_text().replace("light-hard-slippery:      {finger_max: 6.0, total_max: 12.0,",
                                           "light-hard-slippery:      {finger_max: 6.0, total_max: 11.0,")
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    config = SafetyConfig(enabled=True, limits=str(path), horizon=2)
    safety = SafetyFilter.from_config(config, layout, "sponge", kp=2.0, control_period=0.02, kinematics=kinematics)
    core = safety.core
    assert core.limits.source == str(path) and core.limits.row("light-hard-slippery").total_max == 11.0
    assert core.object_name == "sponge" and core.qp.H == 2 and core.qp.settings.rate_limit == pytest.approx(0.14)
    assert (core.force_model.kp == 2.0).all() and safety.control_period == 0.02
    shipped = SafetyFilter.from_config(SafetyConfig(), layout, kinematics=kinematics)
    assert shipped.core.limits.row("light-hard-slippery").total_max == 12.0


def test_limits_keep_the_file_order_and_take_an_empty_objects_key(tmp_path):
    table = load_limits()
    assert list(table.objects) == ["sponge", "sponge_large", "plastic_tube"]  # as written
    path = tmp_path / "limits.yaml"
    path.write_text(LIMITS_PATH.read_text().split("\nobjects:")[0] + "\nobjects:\n")
    assert load_limits(path).objects == {}
    doc = {"default": {"finger_max": 1, "total_max": 2}, "classes": {}, "objects": {"sponge": {"total_max": 1.5}}}
    with pytest.raises(ConfigError, match=r"x.yaml: classes.light-hard-non_slippery: missing"):
        parse_limits(doc, "x.yaml")
