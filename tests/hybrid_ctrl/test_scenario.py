"""Scenario files: defaults, shipped files, and errors that name file, key and value."""
import pytest

from hybrid_ctrl.scenario import Scenario, load_scenario
from plant.config import ConfigError
from sims import SIMS_DIR


def test_default_scenario_loads():
    scenario = load_scenario()
    assert isinstance(scenario, Scenario)
    assert scenario.station.skin_layout == "paper-384" and scenario.control_period == pytest.approx(0.01)


@pytest.mark.parametrize("path", sorted(SIMS_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_scenario_loads(path):
    load_scenario(path)


def _write(tmp_path, text):
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return path


def test_unknown_key(tmp_path):
    path = _write(tmp_path, "station:\n  objekt: sponge\n")
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(path) in str(error.value) and "station.objekt" in str(error.value)
    assert "'sponge'" in str(error.value) and "known keys" in str(error.value)


def test_wrong_type(tmp_path):
    path = _write(tmp_path, "duration: soon\n")
    with pytest.raises(ConfigError, match=r"scenario.yaml: duration: expected a number, got 'soon'"):
        load_scenario(path)


def test_unknown_object(tmp_path):
    path = _write(tmp_path, "station: {object: teapot}\n")
    with pytest.raises(ConfigError, match=r"station.object: unknown object 'teapot'; known: plastic_tube"):
        load_scenario(path)


def test_unknown_contact_model_and_layout(tmp_path):
    with pytest.raises(ConfigError, match="station.contact_model: unknown contact model 'soft'"):
        load_scenario(_write(tmp_path, "station: {contact_model: soft}\n"))
    with pytest.raises(ConfigError, match="station.skin_layout: unknown layout 'paper-1'"):
        load_scenario(_write(tmp_path, "station: {skin_layout: paper-1}\n"))


def test_control_period_must_be_a_multiple_of_the_time_step(tmp_path):
    with pytest.raises(ConfigError, match="control_period"):
        load_scenario(_write(tmp_path, "control_period: 0.003\n"))


def test_randomisation_is_reproducible_and_within_range():
    from plant.objects import load_catalog

    r = load_scenario().randomization
    cylinder = load_catalog().get("potato_chip_cylinder")
    box = load_catalog().get("purse")
    samples = [r.sample(cylinder, (0.07, 0.0), 0.0, t) for t in range(50)]
    assert samples == [r.sample(cylinder, (0.07, 0.0), 0.0, t) for t in range(50)]
    assert all(abs(x - 0.07) <= 0.01 and abs(y) <= 0.01 and abs(yaw) <= 10 for x, y, yaw in samples)
    assert max(abs(r.sample(box, (0.07, 0.0), 0.0, t)[2]) for t in range(50)) > 10
