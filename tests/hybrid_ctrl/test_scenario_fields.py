"""The scenario's safety, station_type, hardware and emulator fields: loading and errors that
name the file, key and value."""
import pytest

from hybrid_ctrl.scenario import Scenario, load_scenario
from plant.config import ConfigError
from plant.object_pull import ObjectPullConfig
from sims import scenario_path


def _write(tmp_path, text):
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return path


def test_the_shipped_default_runs_the_hybrid_in_sim():
    scenario = load_scenario()
    assert scenario.station_type == "sim" and scenario.controller == "policy" and scenario.safety.enabled is True
    assert scenario.policy.checkpoint == ""  # the shipped checkpoint
    assert scenario.safety.horizon == 1 and scenario.safety.limits == "" and scenario.safety.labels_override == []
    assert scenario.hardware.lcm_url == "memq://" and scenario.emulator.faults == []


def test_the_dataclass_defaults_are_the_demonstrator_without_the_filter():
    scenario = Scenario()
    assert scenario.controller == "scripted" and scenario.safety.enabled is False


def test_new_sections_load(tmp_path):
    path = _write(tmp_path, """
station_type: hardware
safety: {enabled: true, horizon: 3, labels_override: [heavy, hard, slippery]}
hardware: {lcm_url: "udpm://239.255.76.67:7667?ttl=0", driver_joint_order: ros1}
emulator:
  tactile_latency: 0.002
  faults: [{kind: drop_status, start: 1.0, stop: 1.5}]
""")
    s = load_scenario(path)
    assert s.station_type == "hardware" and s.safety.horizon == 3
    assert s.safety.labels_override == ["heavy", "hard", "slippery"]
    assert s.hardware.driver_joint_order == "ros1" and s.hardware.lcm_url.startswith("udpm://")
    assert s.emulator.faults[0].kind == "drop_status" and s.emulator.faults[0].stop == 1.5


def test_an_unset_free_finger_ramp_follows_the_engage_fraction(tmp_path):
    s = load_scenario(_write(tmp_path, "safety: {free_finger_engage: 0.3}\n"))  # below the old 0.5 default
    assert s.safety.free_finger_engage == 0.3 and s.safety.free_finger_ramp is None  # a step at 0.3
    assert load_scenario(_write(tmp_path, "safety: {free_finger_ramp: 0.2}\n")).safety.free_finger_ramp == 0.2


def test_shipped_hardware_scenario():
    s = load_scenario(scenario_path("hardware"))
    assert s.station_type == "hardware" and s.safety.enabled
    assert s.hardware.lcm_url.startswith("udpm://")  # memq:// cannot reach another process
    from hybrid_ctrl.commands.emulate_hardware import load_setup

    station, hardware, emulator = load_setup(scenario_path("hardware"))  # the emulator's view
    assert station.object == s.station.object and hardware == s.hardware and emulator == s.emulator


@pytest.mark.parametrize("text, key, message", [
    ("station_type: robot\n", "station_type", "unknown station type 'robot'; known: sim, hardware"),
    ("safety: {labels_override: [heavy, slimy, soft]}\n", "safety.labels_override", "unknown label 'slimy'"),
    ("safety: {labels_override: [heavy, light, soft, slippery]}\n", "safety.labels_override", "exactly one of each pair"),
    ("safety: {horizon: 0}\n", "safety.horizon", "expected an integer >= 1, got 0"),
    ("safety: {horizon: 1.5}\n", "safety.horizon", "expected an integer, got 1.5"),
    ("safety: {contact_memory: -0.5}\n", "safety.contact_memory", "expected seconds >= 0, got -0.5"),
    ("safety: {force_rise_time: -0.1}\n", "safety.force_rise_time", "expected seconds >= 0, got -0.1"),
    ("safety: {free_finger_speed: 0}\n", "safety.free_finger_speed", "expected rad/s > 0, got 0"),
    ("safety: {free_finger_engage: -1}\n", "safety.free_finger_engage", "got -1"),
    ("safety: {free_finger_engage: 0.5, free_finger_ramp: 0.6}\n", "safety.free_finger_ramp",
     "expected a fraction in [0, free_finger_engage = 0.5] of the total limit, got 0.6"),
    ("safety: {max_joint_speed: 0}\n", "safety.max_joint_speed", "expected rad/s in (0, 1000], got 0"),
    ("safety: {contact_finger_speed: -2}\n", "safety.contact_finger_speed", "expected rad/s > 0, got -2"),
    ("scripted: {power_wrap_shapes: [box, cube]}\n", "scripted.power_wrap_shapes[1]", "got 'cube'"),
    ("scripted: {command_noise: -0.01}\n", "scripted.command_noise", "expected a number >= 0, got -0.01"),
    ("safety: {enabled: maybe}\n", "safety.enabled", "expected true or false, got 'maybe'"),
    ("safety: {limits: no_such_limits.yaml}\n", "safety.limits", "no such limits file 'no_such_limits.yaml'"),
    ("safety: {labels: [heavy]}\n", "safety.labels", "unknown key"),
    ("hardware: {publish_offset: 0.02}\n", "hardware.publish_offset", "must be in [0, publish_period), got 0.02"),
    ("hardware: {status_period: 0}\n", "hardware.status_period", "expected a positive number, got 0"),
    ("hardware: {driver_joint_order: mine}\n", "hardware.driver_joint_order", "unknown driver joint order 'mine'"),
    ("hardware: {lcm_uri: x}\n", "hardware.lcm_uri", "unknown key"),
    ("emulator: {faults: [{kind: boom}]}\n", "emulator.faults[0].kind", "unknown 'boom'"),
    ("station_type: hardware\nhardware: {control_period: 0.02}\n", "hardware.control_period",
     "must equal control_period (0.01)"),
    ("station_type: hardware\nhardware: {hand_height: 0.2}\n", "hardware.hand_height",
     "must equal station.hand_height (0.13)"),
    # the pull on the object (plant/object_pull.py)
    ("station: {pull: {enabled: true, direction: up}}\n", "station.pull.direction",
     "unknown direction 'up'; known: down, sideways"),
    ("station: {pull: {direction: diagonal}}\n", "station.pull.direction", "unknown direction 'diagonal'"),
    ("station: {pull: {enabled: true, magnitude: -1}}\n", "station.pull.magnitude",
     "expected a finite number in [0, 50] N, got -1"),
    ("station: {pull: {enabled: true, magnitude: 1e3}}\n", "station.pull.magnitude", "got 1000"),
    ("station: {pull: {enabled: true, duration: 0}}\n", "station.pull.duration", "expected a finite number in (0, 10] s, got 0"),
    ("station: {pull: {enabled: true, onset: -0.5}}\n", "station.pull.onset", "got -0.5"),
    ("station: {pull: {enabled: true, onset: 9.0}}\nduration: 8.0\n", "station.pull.onset",
     "must be before the episode's end (duration 8.0 s), got 9.0"),
    ("station: {pull: {enabled: true, magnitude: '2'}}\n", "station.pull.magnitude", "expected a number, got the string '2'"),
    ("station: {pull: {enabled: yes please}}\n", "station.pull.enabled", "expected true or false"),
    ("station: {pull: {force: 2}}\n", "station.pull.force", "unknown key"),
    ("station_type: hardware\nstation: {pull: {enabled: true}}\n", "station.pull.enabled",
     "needs the sim station"),
])
def test_errors_name_file_key_and_value(tmp_path, text, key, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    text = str(error.value)
    assert text.startswith(f"{path}: {key}: "), text
    assert message in text, text


def test_a_bad_limits_file_names_that_file(tmp_path):
    limits = tmp_path / "limits.yaml"
    limits.write_text("taxel_max: -1\ndefault: {finger_max: 1, total_max: 2}\nclasses: {}\n")
    with pytest.raises(ConfigError, match=r"limits.yaml: taxel_max: expected a positive number, got -1"):
        load_scenario(_write(tmp_path, f"safety: {{enabled: true, limits: {limits}}}\n"))


def test_a_pull_section_loads(tmp_path):
    s = load_scenario(_write(tmp_path, "station: {pull: {enabled: true, direction: sideways, magnitude: 3, "
                                       "onset: 2.5, duration: 0.2}}\nduration: 4.0\n"))
    assert s.station.pull == ObjectPullConfig(True, "sideways", 3.0, 2.5, 0.2)
    assert load_scenario().station.pull.enabled is False  # the shipped default pulls nothing
