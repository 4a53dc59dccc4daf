"""Physical plausibility bounds (plant/data/plausibility.yaml): hand frames and object labels."""
import warnings

import numpy as np
import pytest

from plant import allegro_figures as fig
from plant.config import ConfigError
from plant.objects import CATALOG_PATH, load_catalog
from plant.plausibility import (LabelContradictionWarning, frame_fault, label_contradictions,
                                load_plausibility)


def test_a_plausible_frame_passes_and_the_limits_plus_margin_hold():
    b = load_plausibility()
    upper = np.array([j.upper for j in fig.REVOLUTE_JOINTS])
    assert frame_fault(np.zeros(16), np.zeros(16), np.zeros((384, 3))) is None
    assert frame_fault(upper + 0.9 * (b.q_high - upper)) is None
    assert frame_fault(upper + 1.1 * (b.q_high - upper)) is not None


@pytest.mark.parametrize("q, v, forces, says", [
    ({3: 50.0}, None, None, "q[3] = 50 rad"),
    ({0: 1e30}, None, None, "q[0] = 1e+30 rad"),
    ({5: np.nan}, None, None, "q[5] = nan"),
    (None, {2: 1e6}, None, "v[2] = 1e+06 rad/s"),
    (None, None, (7, 2, 1e30), "taxel force [7,2] = 1e+30 N"),
    (None, None, (0, 0, -np.inf), "taxel force [0,0]"),
])
def test_an_implausible_status_or_skin_frame_says_why(q, v, forces, says):
    def vector(changes):
        x = np.zeros(16)
        for i, value in (changes or {}).items():
            x[i] = value
        return x
    taxels = None
    if forces is not None:
        taxels = np.zeros((384, 3))
        taxels[forces[0], forces[1]] = forces[2]
    reason = frame_fault(vector(q) if q else None, vector(v) if v else None, taxels)
    assert reason is not None and says in reason


def test_a_wrong_length_status_is_a_fault():
    assert "15 values" in frame_fault(np.zeros(15))


def test_a_light_object_of_5_kg_loads_with_a_warning(tmp_path):
    text = CATALOG_PATH.read_text()
    sponge = text.index("  sponge:")
    path = tmp_path / "cat.yaml"
    path.write_text(text[:sponge] + text[sponge:].replace("mass: 0.030", "mass: 5.0", 1))
    with pytest.warns(LabelContradictionWarning, match=r"objects\.sponge.*light but mass 5"):
        catalog = load_catalog(path)
    assert catalog.get("sponge").mass == 5.0
    with warnings.catch_warnings():
        warnings.simplefilter("error", LabelContradictionWarning)
        load_catalog()  # the shipped catalog agrees with its labels


def test_label_contradictions_checks_every_property():
    light_hard_slippery = [1, 0, 1, 0, 0, 1]
    assert label_contradictions(light_hard_slippery, {"mass": 0.04, "friction": 0.3,
                                                      "hydroelastic_modulus": 1e7}) == []
    found = label_contradictions(light_hard_slippery, {"mass": 0.04, "friction": 0.9,
                                                       "hydroelastic_modulus": 1e4})
    assert any("slippery but friction" in p for p in found) and any("hard but hydroelastic" in p for p in found)


def test_the_bounds_file_is_typed_data(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("joint_speed_max: '100'\n")
    with pytest.raises(ConfigError, match="joint_speed_max: expected a number, got the string"):
        load_plausibility(path)
    path.write_text("joint_speed_max: 5.0\njoint_speed_max: 500.0\n")
    with pytest.raises(ConfigError, match="duplicate key"):
        load_plausibility(path)
    path.write_text("joint_speed_max: 5.0\n")
    assert "v[0] = 6 rad/s" in frame_fault(v=np.full(16, 6.0), bounds=load_plausibility(path))
