"""Limits table: the shipped YAML, label -> class mapping, and validation errors."""

import itertools

import numpy as np
import pytest

from plant.config import ConfigError
from safety_qp.limits import ALL_KEYS, CLASS_KEYS, DEFAULT_KEY, class_key, load_limits, parse_limits

GOOD = {
    "taxel_max": 3.0,
    "default": {"finger_max": 2.0, "total_max": 4.0, "min_grip": 0.0, "contact_stiffness": 15000},
    "classes": {key: {"finger_max": 2.0, "total_max": 4.0, "min_grip": 1.0 if key.startswith("heavy") else 0.0}
                for key in CLASS_KEYS},
}


def write(tmp_path, text, name="limits.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_table_has_every_class_and_plausible_values(limits):
    assert set(limits.classes) == set(ALL_KEYS) and len(ALL_KEYS) == 9
    assert limits.taxel_max == 3.0  # uSkin manual
    for key, row in limits.classes.items():
        assert 0 < row.finger_max <= row.total_max
        assert 0 <= row.min_grip <= row.total_max
        assert row.contact_stiffness > 0
        if "soft" in key:
            assert row.total_max <= 6.0
        if "hard" in key:
            assert row.total_max <= 15.0  # heavy-hard-slippery: tune-limits' 1.25 x 12 N (README)
        if "soft" in key:  # the soft rows' own approach rules (safety_qp.filter, steps 3c and 5b)
            assert row.free_finger_speed > 0 and 0 <= row.free_finger_ramp <= 1 and row.contact_memory > 0
        elif key != DEFAULT_KEY:
            assert row.free_finger_speed is None and row.contact_memory is None
        if key.startswith("light") or key == DEFAULT_KEY:
            assert row.min_grip == 0.0
        else:
            assert row.min_grip > 0.0
    # default is the strictest row
    d = limits.classes[DEFAULT_KEY]
    assert all(d.total_max <= r.total_max and d.finger_max <= r.finger_max for r in limits.classes.values())


def test_object_override_applies_on_top_of_the_labels_row(limits):
    base = limits.row("light-soft-non_slippery")
    sponge = limits.row("light-soft-non_slippery", "sponge")
    assert sponge.total_max < base.total_max and sponge.min_grip == base.min_grip
    assert limits.row("light-soft-non_slippery", "no_such_object") == base
    # an override under another class's min grip caps that min grip at the new total
    assert limits.row("heavy-soft-slippery", "sponge").min_grip <= limits.row("heavy-soft-slippery", "sponge").total_max


def test_class_key_for_every_combination_matches_the_catalog_convention():
    from plant.objects import label_class

    for bits in itertools.product((0, 1), repeat=3):
        labels = np.zeros(6)
        for pair, bit in enumerate(bits):
            labels[2 * pair + bit] = 1.0
        assert class_key(labels) == label_class(labels)
        assert class_key(labels) in CLASS_KEYS
    assert class_key([0, 1, 0, 1, 1, 0]) == "heavy-soft-non_slippery"  # the paper's kitchen paper
    assert class_key(np.zeros(6)) == DEFAULT_KEY
    assert class_key([1, 0, 0, 0, 1, 0]) == DEFAULT_KEY  # hardness unknown


@pytest.mark.parametrize("labels", [[1, 1, 1, 0, 1, 0], [1, 0, 1, 1, 1, 0], [1, 0, 1, 0, 1, 1],
                                    [0.5, 0.5, 1, 0, 1, 0], [1, 0, 1, 0, 1], [np.nan, 0, 1, 0, 1, 0],
                                    [2, 0, 1, 0, 1, 0]])
def test_class_key_rejects_invalid_vectors(labels):
    with pytest.raises(ValueError, match="labels"):
        class_key(labels)


def test_catalog_objects_all_have_a_row_and_overrides_name_catalog_objects(limits):
    from plant.objects import load_catalog

    catalog = load_catalog()
    for name, spec in catalog.objects.items():
        assert limits.for_labels(spec.labels, name).total_max > 0
    assert set(limits.objects) <= set(catalog.objects)


def test_error_names_file_key_and_value(tmp_path):
    text = (load_limits.__globals__["LIMITS_PATH"]).read_text().replace(
        "heavy-soft-slippery:      {finger_max: 3.0, total_max: 6.0,",
        "heavy-soft-slippery:      {finger_max: 3.0, total_max: -3,")
    assert "total_max: -3" in text
    with pytest.raises(ConfigError) as error:
        load_limits(write(tmp_path, text))
    message = str(error.value)
    assert "limits.yaml" in message
    assert "classes.heavy-soft-slippery.total_max" in message
    assert "expected a positive number, got -3" in message


@pytest.mark.parametrize("mutate, key, shown", [
    (lambda d: d["classes"]["light-hard-slippery"].update(finger_max="2.0"),  # written quoted
     "classes.light-hard-slippery.finger_max", "'2.0'"),
    (lambda d: d["classes"]["light-hard-slippery"].update(total_max=True),
     "classes.light-hard-slippery.total_max", "True"),
    (lambda d: d["classes"]["heavy-hard-slippery"].update(min_grip=-1),
     "classes.heavy-hard-slippery.min_grip", "-1"),
    (lambda d: d["classes"]["heavy-hard-slippery"].update(min_grip=9.0),
     "classes.heavy-hard-slippery.min_grip", "9"),
    (lambda d: d["classes"]["heavy-hard-slippery"].update(max_force=1.0),
     "classes.heavy-hard-slippery.max_force", "1.0"),
    (lambda d: d["classes"].pop("light-soft-slippery"), "classes.light-soft-slippery", "missing"),
    (lambda d: d["classes"].update({"medium-soft-slippery": {"finger_max": 1, "total_max": 2}}),
     "classes.medium-soft-slippery", "unknown class"),
    (lambda d: d["default"].pop("total_max"), "default.total_max", "missing"),
    (lambda d: d.update(taxel_max=0), "taxel_max", "0"),
    (lambda d: d["classes"]["light-soft-slippery"].update(free_finger_speed=0),
     "classes.light-soft-slippery.free_finger_speed", "expected a positive number, got 0"),
    (lambda d: d["classes"]["light-soft-slippery"].update(free_finger_ramp=1.5),
     "classes.light-soft-slippery.free_finger_ramp", "expected a fraction in [0, 1] of total_max, got 1.5"),
    (lambda d: d.update(objects={"sponge": {"contact_memory": -0.1}}), "objects.sponge.contact_memory", "-0.1"),
    (lambda d: d.update(objects={"sponge": {"total_max": float("nan")}}), "objects.sponge.total_max", "nan"),
    (lambda d: d.update(objects={"sponge": [1, 2]}), "objects.sponge", "[1, 2]"),
])
def test_validation_errors(tmp_path, mutate, key, shown):
    import copy

    import yaml

    doc = copy.deepcopy(GOOD)
    mutate(doc)
    path = write(tmp_path, yaml.safe_dump(doc), "my_limits.yaml")
    with pytest.raises(ConfigError) as error:
        load_limits(path)
    message = str(error.value)
    assert "my_limits.yaml" in message and key in message and shown in message


def test_good_document_parses_and_missing_file_is_named(tmp_path):
    table = parse_limits(GOOD, "inline.yaml")
    assert table.row("heavy-soft-slippery").min_grip == 1.0
    assert table.row("heavy-soft-slippery").free_finger_speed is None  # unset: the filter's own
    assert "free_finger_speed" not in table.row("heavy-soft-slippery").fields()
    import copy

    doc = copy.deepcopy(GOOD)
    doc["classes"]["light-soft-slippery"].update(free_finger_speed=0.05, free_finger_ramp=0.0, contact_memory=0.0)
    doc["objects"] = {"sponge": {"free_finger_speed": 0.1}}
    table = parse_limits(doc, "inline.yaml")
    row = table.row("light-soft-slippery")
    assert (row.free_finger_speed, row.free_finger_ramp, row.contact_memory) == (0.05, 0.0, 0.0)
    assert table.row("light-soft-slippery", "sponge").free_finger_speed == 0.1
    with pytest.raises(ConfigError, match="nope.yaml"):
        load_limits(tmp_path / "nope.yaml")
