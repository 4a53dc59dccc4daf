"""The sim station: ports, command sanitising, objects and the catalog."""
import numpy as np
import pytest
import yaml
from pydrake.systems.analysis import Simulator

from plant.config import ConfigError
from plant.objects import LABEL_NAMES, label_class, load_catalog
from plant.station import StationConfig, build_sim_station


@pytest.fixture(scope="module")
def station():
    return build_sim_station(StationConfig(object="sponge"))


def test_ports_have_the_documented_sizes(station):
    d = station.diagram
    assert d.GetInputPort("hand.position_command").size() == 16
    sizes = {name: d.GetOutputPort(name).size() for name in
             ("hand.state", "hand.position_commanded", "hand.tactile", "object.state", "object.penetration")}
    assert sizes == {"hand.state": 32, "hand.position_commanded": 16, "hand.tactile": 1152,
                     "object.state": 13, "object.penetration": 1}


def test_commands_stay_within_joint_limits_and_nan_holds(station):
    d = station.diagram
    simulator = Simulator(d)
    context = simulator.get_mutable_context()
    station.set_object_pose(context, 0.07, 0.0, 0.0)
    command = np.full(16, 1e6)
    command[:4] = -1e6
    command[5] = np.nan
    command[6] = np.inf
    d.GetInputPort("hand.position_command").FixValue(context, command)
    simulator.AdvanceTo(0.3)
    applied = d.GetOutputPort("hand.position_commanded").Eval(context)
    lo, hi = station.indexing.lower, station.indexing.upper
    assert np.all(np.isfinite(applied))
    np.testing.assert_allclose(applied[:4], lo[:4])
    assert applied[5] == pytest.approx(0.0)  # NaN: held at the last valid (initial) value
    assert applied[6] == pytest.approx(0.0)  # inf is not a target either: held
    q = d.GetOutputPort("hand.state").Eval(context)[:16]
    assert np.all(q >= lo - 0.02) and np.all(q <= hi + 0.02)
    # finite targets whose sum overflows are clamped, not held
    command = np.full(16, 1.7e308)
    d.GetInputPort("hand.position_command").FixValue(context, command)
    np.testing.assert_allclose(d.GetOutputPort("hand.position_commanded").Eval(context), hi)


def test_catalog_has_the_papers_objects_with_labels_in_order():
    catalog = load_catalog()
    assert catalog.names("train") == ["plastic_tube", "sponge", "mayonnaise", "kitchen_paper",
                                      "potato_chip_cylinder", "mango_replica", "saran_wrap", "purse"]
    assert len(catalog.names("untrained")) == 16
    classes = {catalog.get(n).label_class for n in catalog.names("train")}
    assert len(classes) == 8  # 2 x 2 x 2
    assert catalog.get("kitchen_paper").labels == (0, 1, 0, 1, 1, 0)  # the paper's example
    assert LABEL_NAMES == ("light", "heavy", "hard", "soft", "non_slippery", "slippery")
    for name in catalog.names("all"):
        spec = catalog.get(name)
        assert (spec.mass < 0.06) == bool(spec.labels[0])
        assert (spec.friction < 0.5) == bool(spec.labels[5])
        assert (spec.hydroelastic_modulus < 1e6) == bool(spec.labels[3])
    with pytest.raises(ValueError):
        label_class([1, 1, 0, 1, 1, 0])


def test_an_unknown_object_lists_the_known_ones():
    with pytest.raises(ConfigError, match="unknown object 'teapot'; known: plastic_tube, sponge"):
        load_catalog().get("teapot")


def test_a_bad_catalog_entry_names_file_key_and_value(tmp_path):
    path = tmp_path / "catalog.yaml"
    path.write_text(yaml.safe_dump({"objects": {"cube": {
        "labels": ["light", "hard", "slippery"], "shape": {"type": "box", "size": [0.05, 0.05, 0.05]},
        "mass": -1, "friction": 0.3, "hydroelastic_modulus": 1e7, "point_stiffness": 5e4}}}))
    with pytest.raises(ConfigError, match=r"catalog.yaml: objects.cube.mass: expected a positive number, got -1"):
        load_catalog(path)
    path.write_text(yaml.safe_dump({"objects": {"cube": {
        "labels": ["light", "heavy", "slippery"], "shape": {"type": "box", "size": [0.05, 0.05, 0.05]},
        "mass": 1, "friction": 0.3, "hydroelastic_modulus": 1e7, "point_stiffness": 5e4}}}))
    with pytest.raises(ConfigError, match=r"objects.cube.labels: needs exactly one of each pair"):
        load_catalog(path)


def test_a_user_catalog_object_runs_in_the_station(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"objects": {"tennis_ball": {
        "set": "other", "labels": ["heavy", "soft", "non_slippery"], "shape": {"type": "sphere", "radius": 0.033},
        "mass": 0.058, "friction": 0.9, "hydroelastic_modulus": "3e5", "point_stiffness": 800}}}))
    st = build_sim_station(StationConfig(object="tennis_ball", catalog=str(path)))
    simulator = Simulator(st.diagram)
    st.set_object_pose(simulator.get_mutable_context(), 0.07, 0.0, 0.0)
    st.diagram.GetInputPort("hand.position_command").FixValue(simulator.get_mutable_context(), np.zeros(16))
    simulator.AdvanceTo(0.2)
    z = st.diagram.GetOutputPort("object.state").Eval(simulator.get_context())[6]
    assert z == pytest.approx(0.033, abs=0.002)  # resting on the desk


def test_the_hand_touching_itself_is_not_external_unsensed_force(station):
    """The thumb swung into the palm (from a posture the demonstrator reached on the sponge, where
    the thumb's middle link pressed the palm with 22 N): the skin reports the self-contact as
    unsensed force, but not as external (object or desk) force."""
    curled = np.array([-0.2471, 0.0712, 1.706, 1.6163, -0.2086, -0.1498, 1.6522, 1.6039,
                       0.0016, 0.1169, 0.1071, 0.1018, 0.6745, 1.0776, 1.4973, 1.7009])
    into_palm = curled.copy()
    into_palm[12] = 1.3  # thumb rotation toward the palm
    d = station.diagram
    simulator = Simulator(d)
    context = simulator.get_mutable_context()
    station.set_object_pose(context, 0.3, 0.3, 0.0)  # the sponge far from the hand
    station.set_hand_positions(context, curled)
    d.GetInputPort("hand.position_command").FixValue(context, into_palm)
    simulator.AdvanceTo(0.3)
    names = station.layout.body_names
    unsensed = np.linalg.norm(d.GetOutputPort("hand.unsensed_force").Eval(context).reshape(-1, 3), axis=1)
    external = np.linalg.norm(d.GetOutputPort("hand.unsensed_external_force").Eval(context).reshape(-1, 3), axis=1)
    assert d.GetOutputPort("hand.unsensed_external_force").size() == 3 * len(names)
    assert unsensed[names.index("palm_link")] > 1.0  # the thumb presses the palm away from its taxels
    assert external.max() == 0.0
