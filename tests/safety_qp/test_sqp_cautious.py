"""Uncertain labels: the plausible classes, the cautious row (each bound the most cautious), the
row in force and its report, and the limits table loaded once (one immutable table per file)."""

import dataclasses
import pickle

import numpy as np
import pytest

import safety_qp.limits as limits_module
from plant.labels import CLASS_KEYS, class_mask, mask_classes, plausible_classes
from safety_qp.limits import ALL_KEYS, ClassLimits, LimitsTable, clear_limits_cache, load_limits
from safety_qp.row_in_force import CLASS_CAUTIOUS, CLASS_INVALID, describe, row_in_force

SURE_LHS = [1.0, 0.0, 1.0, 0.0, 0.0, 1.0]  # light, hard, slippery
UNSURE_WEIGHT = [0.6, 0.4, 0.97, 0.03, 0.02, 0.98]  # hard and slippery sure, the weight not


def small_table() -> LimitsTable:
    """Four distinct rows whose bounds each pick a different most cautious row."""
    rows = {key: ClassLimits(finger_max=9.0, total_max=20.0) for key in ALL_KEYS}
    rows["light-hard-slippery"] = ClassLimits(finger_max=6.0, total_max=12.0, min_grip=0.0, contact_stiffness=15000)
    rows["heavy-hard-slippery"] = ClassLimits(finger_max=7.5, total_max=15.0, min_grip=4.0, contact_stiffness=15000)
    rows["light-soft-slippery"] = ClassLimits(finger_max=2.5, total_max=5.0, min_grip=0.0, contact_stiffness=1200,
                                              free_finger_speed=0.05, free_finger_ramp=0.35, contact_memory=0.2)
    rows["heavy-soft-slippery"] = ClassLimits(finger_max=3.0, total_max=3.5, min_grip=3.5, contact_stiffness=1700,
                                              free_finger_speed=0.08, free_finger_ramp=0.3, contact_memory=0.1)
    return LimitsTable(classes=rows, objects={"tube": {"total_max": 2.0}})


# ----------------------------------------------------------------------------- plausible classes

def test_plausible_classes_at_the_threshold():
    assert plausible_classes(SURE_LHS, 0.9) == ("light-hard-slippery",)
    assert plausible_classes([0.9, 0.1, 0.95, 0.05, 0.0, 1.0], 0.9) == ("light-hard-slippery",)  # >= tau: sure
    assert plausible_classes(UNSURE_WEIGHT, 0.9) == ("light-hard-slippery", "heavy-hard-slippery")
    assert plausible_classes([0.5] * 6, 0.9) == CLASS_KEYS
    # a pair claiming both names, or neither, is unsure
    assert plausible_classes([0.95, 0.95, 1, 0, 0, 1], 0.9) == ("light-hard-slippery", "heavy-hard-slippery")
    assert plausible_classes([0.05, 0.05, 1, 0, 0, 1], 0.9) == ("light-hard-slippery", "heavy-hard-slippery")
    assert plausible_classes([0.8, 0.2, 1, 0, 0, 1], 0.75) == ("light-hard-slippery",)
    with pytest.raises(ValueError, match="threshold"):
        plausible_classes(SURE_LHS, 0.5)


@pytest.mark.parametrize("bad", [[np.nan, 0, 1, 0, 0, 1], [np.inf, 0, 1, 0, 0, 1], [1.2, 0, 1, 0, 0, 1],
                                 [-0.1, 1, 1, 0, 0, 1], [1, 0, 1]])
def test_bad_probabilities_leave_every_class_plausible(bad):
    assert plausible_classes(bad, 0.9) == CLASS_KEYS


def test_class_masks_round_trip():
    assert class_mask(CLASS_KEYS) == 255 and class_mask([]) == 0
    for i, key in enumerate(CLASS_KEYS):
        assert class_mask([key]) == 1 << i and mask_classes(1 << i) == (key,)
    assert mask_classes(class_mask(["heavy-soft-slippery", "light-hard-non_slippery"])) == (
        "light-hard-non_slippery", "heavy-soft-slippery")
    with pytest.raises(ValueError):
        class_mask(["default"])


# ----------------------------------------------------------------------------- the cautious row

def test_each_bound_is_the_most_cautious_over_the_plausible_rows():
    table = small_table()
    keys = ("light-hard-slippery", "heavy-hard-slippery", "light-soft-slippery", "heavy-soft-slippery")
    unset = {"free_finger_speed": 1.0, "free_finger_ramp": 0.5, "contact_memory": 0.0}
    row = table.cautious_row(keys, unset=unset)
    assert row.finger_max == 2.5  # lowest upper limits ...
    assert row.total_max == 3.5
    assert row.contact_stiffness == 15000  # ... stiffest contact (largest predicted force change)
    assert row.free_finger_speed == 0.05 and row.free_finger_ramp == 0.3  # slowest, soonest
    assert row.contact_memory == 0.2  # longest memory
    assert row.min_grip == 3.5  # the heavy floor 4.0 capped at the cautious total 3.5


def test_the_grip_floor_is_the_largest_need_every_plausible_class_bears():
    table = small_table()
    weight = table.cautious_row(("light-hard-slippery", "heavy-hard-slippery"))
    assert weight.min_grip == 4.0  # a heavy object whose weight is unsure keeps its own floor ...
    assert weight.total_max == 12.0  # ... which the light class's limit allows
    assert table.cautious_row(("light-soft-slippery", "heavy-hard-slippery")).min_grip == 4.0  # 5 N allowed
    soft = table.cautious_row(("heavy-soft-slippery", "heavy-hard-slippery"))
    assert soft.min_grip == soft.total_max == 3.5  # the hard floor 4 N capped: never over the soft limit
    assert table.cautious_row(("light-hard-slippery", "light-soft-slippery")).min_grip == 0.0  # no heavy class
    tube = table.cautious_row(("light-hard-slippery", "heavy-hard-slippery"), "tube")  # overrides first
    assert tube.total_max == 2.0 and tube.min_grip == 2.0


def test_unset_approach_rules():
    table = small_table()
    hard = ("light-hard-slippery", "heavy-hard-slippery")
    assert table.cautious_row(hard).free_finger_speed is None  # no row sets it: the filter's own
    unset = {"free_finger_speed": 0.02, "free_finger_ramp": 0.5, "contact_memory": 0.4}
    mixed = table.cautious_row(hard + ("light-soft-slippery",), unset=unset)
    # an unset row stands for the filter's value, which may be the more cautious one
    assert mixed.free_finger_speed == 0.02 and mixed.contact_memory == 0.4 and mixed.free_finger_ramp == 0.35
    assert table.cautious_row(["heavy-soft-slippery"]) == table.row("heavy-soft-slippery")
    with pytest.raises(ValueError):
        table.cautious_row([])


# ----------------------------------------------------------------------------- the row in force

def test_zero_one_labels_select_the_row_as_before(limits):
    for i, key in enumerate(CLASS_KEYS):
        names = key.split("-")
        labels = [float(n in names) for n in ("light", "heavy", "hard", "soft", "non_slippery", "slippery")]
        assert row_in_force(limits, labels, "sponge") == (limits.row(key, "sponge"), i, 1 << i)
    assert row_in_force(limits, np.zeros(6)) == (limits.row("default"), ALL_KEYS.index("default"), 0)
    assert row_in_force(limits, [1, 1, 0, 1, 1, 0]) == (limits.row("default"), CLASS_INVALID, 0)
    with pytest.raises(ValueError):
        row_in_force(limits, [1, 0, 1])


def test_uncertain_labels_put_the_cautious_row_in_force(limits):
    sure = row_in_force(limits, [0.96, 0.04, 0.99, 0.01, 0.03, 0.97])  # every pair sure: that class
    assert sure == (limits.row("light-hard-slippery"), CLASS_KEYS.index("light-hard-slippery"),
                    1 << CLASS_KEYS.index("light-hard-slippery"))
    keys = ("light-hard-slippery", "heavy-hard-slippery")
    cache = {}
    got = row_in_force(limits, UNSURE_WEIGHT, threshold=0.9, cautious=cache)
    assert got == (limits.cautious_row(keys), CLASS_CAUTIOUS, class_mask(keys))
    assert row_in_force(limits, [0.7, 0.3, 0.97, 0.03, 0.02, 0.98], cautious=cache) is got  # kept by bitmask
    assert row_in_force(limits, UNSURE_WEIGHT, threshold=0.55).index == CLASS_KEYS.index("light-hard-slippery")
    assert describe(got.index, got.plausible) == ("cautious", keys)
    assert describe(CLASS_INVALID, 0) == ("default", ())


@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.5, 1.5])
def test_bad_probabilities_give_the_cautious_row_over_every_class(limits, bad):
    labels = np.array(SURE_LHS)
    labels[3] = bad
    got = row_in_force(limits, labels, "sponge")
    assert got == (limits.cautious_row(CLASS_KEYS, "sponge"), CLASS_CAUTIOUS, 255)


# ----------------------------------------------------------------------------- one table per file

def test_a_table_is_immutable_and_pickles(limits):
    with pytest.raises(TypeError):
        limits.classes["default"] = limits.classes["light-hard-slippery"]
    with pytest.raises(TypeError):
        limits.objects["sponge"]["total_max"] = 100.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        limits.taxel_max = 5.0
    again = pickle.loads(pickle.dumps(limits))
    assert again == limits and again.row("light-soft-non_slippery", "sponge") == limits.row(
        "light-soft-non_slippery", "sponge")


def test_a_file_is_parsed_once_until_its_bytes_change(tmp_path, monkeypatch):
    calls = []
    parse = limits_module.parse_limits
    monkeypatch.setattr(limits_module, "parse_limits", lambda doc, source: calls.append(source) or parse(doc, source))
    clear_limits_cache()
    path = tmp_path / "limits.yaml"
    text = limits_module.LIMITS_PATH.read_text()
    path.write_text(text)
    first = load_limits(path)
    assert load_limits(path) is first and load_limits(str(path)) is first and len(calls) == 1
    assert load_limits() is load_limits() and len(calls) == 2  # the shipped file: one more
    # rewritten in place with the same size (a stat key could miss it): parsed again
    changed = text.replace("light-hard-slippery:      {finger_max: 6.0, total_max: 12.0",
                           "light-hard-slippery:      {finger_max: 6.0, total_max: 11.0")
    assert len(changed) == len(text) and changed != text
    path.write_text(changed)
    second = load_limits(path)
    assert second is not first and second.row("light-hard-slippery").total_max == 11.0 and len(calls) == 3
