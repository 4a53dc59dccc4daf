"""hybrid-ctrl tune-limits: scaling a class's limits, the YAML it writes, the scale it keeps, and a
tiny real sweep through the command line."""
import json

import pytest

from hybrid_ctrl.experiments import tune_limits as tl
from hybrid_ctrl.cli import main
from hybrid_ctrl.scenario import load_scenario
from safety_qp.limits import CLASS_KEYS, load_limits


def test_scaling_a_class_scales_its_row_and_its_objects_overrides():
    base = load_limits()
    scaled = tl.scale_table(base, "light-soft-slippery", 0.5, ["plastic_tube"])
    row, old = scaled.classes["light-soft-slippery"], base.classes["light-soft-slippery"]
    assert (row.finger_max, row.total_max) == pytest.approx((0.5 * old.finger_max, 0.5 * old.total_max))
    assert row.contact_stiffness == old.contact_stiffness
    assert scaled.objects["plastic_tube"]["total_max"] == pytest.approx(0.5 * base.objects["plastic_tube"]["total_max"])
    assert scaled.objects["sponge"] == base.objects["sponge"]  # another class's object
    for key in CLASS_KEYS:
        if key != "light-soft-slippery":
            assert scaled.classes[key] == base.classes[key]
    heavy = tl.scale_table(base, "heavy-hard-slippery", 0.1)  # total 1.2 N < min_grip 4 N: capped
    assert heavy.classes["heavy-hard-slippery"].min_grip == pytest.approx(heavy.classes["heavy-hard-slippery"].total_max)


def test_the_written_yaml_loads_back_to_the_same_table(tmp_path):
    base = load_limits()
    table = tl.scale_table(base, "heavy-soft-slippery", 0.7)
    path = tl.write_limits(table, tmp_path / "limits.yaml", "a header\nof two lines")
    text = path.read_text()
    assert text.startswith("# a header\n# of two lines\n") and "e+" not in text
    loaded = load_limits(path)
    assert set(loaded.classes) == set(table.classes)
    for key in table.classes:
        for field in ("finger_max", "total_max", "min_grip", "contact_stiffness"):
            assert getattr(loaded.classes[key], field) == pytest.approx(getattr(table.classes[key], field))
    assert loaded.objects.keys() == table.objects.keys()
    for name, fields in table.objects.items():
        assert loaded.objects[name] == pytest.approx(fields)
    assert loaded.taxel_max == table.taxel_max


@pytest.mark.parametrize("rates, target, expected", [
    ({0.5: 0.0, 0.7: 1.0, 1.0: 1.0, 1.3: 1.0}, 0.9, (0.7, True)),
    ({0.5: 1.0, 0.7: 0.5, 1.0: 1.0, 1.3: 1.0}, 0.9, (1.0, True)),  # a lucky low scale is not kept
    ({0.5: 0.0, 1.0: 0.5, 1.3: 0.5}, 0.9, (1.0, False)),  # none reaches: best rate, lowest scale
    ({0.5: 1.0}, 0.9, (0.5, True)),
])
def test_the_kept_scale(rates, target, expected):
    assert tl.choose_scale(rates, target) == expected


def test_the_sweep_keeps_the_lowest_scale_that_grasps(monkeypatch, tmp_path):
    """Runs faked: a grasp succeeds when the filter's total limit is at least 9 N. The scaled
    table must reach the runs (through safety.limits) and the kept one must be written."""
    from safety_qp.limits import load_limits as load

    def fake(scenario, trial=0, **kwargs):
        assert scenario.safety.enabled and scenario.safety.limits
        total = load(scenario.safety.limits).row("light-hard-slippery", scenario.station.object).total_max
        if trial == 1 and total < 10:
            raise RuntimeError("diverged\nmore")
        return {"object": scenario.station.object, "label_class": "light-hard-slippery", "trial": trial,
                "success": total >= 9.0, "peak_total_normal_force": 0.9 * total, "compression_peak_mm": None,
                "safety_max_force_ratio": 0.9, "safety_total_limit": total, "safety_fallbacks": 0,
                "safety_clamped_fraction": 0.1}

    monkeypatch.setattr(tl, "run_episode", fake)
    report = tl.tune_limits(load_scenario(), ["potato_chip_cylinder"], 2, tmp_path / "tuned.yaml",
                            scales=(0.5, 0.8, 1.0, 1.3), target_success=0.5)
    entry = report["classes"]["light-hard-slippery"]
    # 12 N base: x0.5 = 6 N fails; x0.8 = 9.6 N: trial 0 succeeds, trial 1 fails to simulate (rate 0.5)
    assert (entry["chosen_scale"], entry["reached_target"]) == (0.8, True)
    assert [s["success_rate"] for s in entry["sweep"]] == [0.0, 0.5, 1.0, 1.0]
    assert entry["sweep"][1]["errors"] == 1
    assert load(tmp_path / "tuned.yaml").classes["light-hard-slippery"].total_max == pytest.approx(9.6)
    data = json.loads((tmp_path / "tuned.json").read_text())
    assert data["classes"]["light-hard-slippery"]["chosen_scale"] == 0.8
    assert (tmp_path / "tuned.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_tiny_real_sweep_from_the_command_line(tmp_path, capsys):
    """0.3 s episodes lift nothing: no scale reaches the target, so no limits file is written
    (a table known to miss its target is not shipped), but the sweep's JSON and plot are."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text("duration: 0.3\nrecording: false\n")
    out = tmp_path / "sweep" / "limits.yaml"
    code = main(["tune-limits", "--objects", "potato_chip_cylinder", "--trials", "1", "--scales", "0.5,1.0",
                 "--scenario", str(scenario), "--out", str(out), "--no-progress"])
    assert code == 1
    assert not out.exists()
    report = json.loads(out.with_suffix(".json").read_text())
    entry = report["classes"]["light-hard-slippery"]
    assert [s["runs"] for s in entry["sweep"]] == [1, 1]
    assert all(s["success_rate"] == 0.0 for s in entry["sweep"])  # 0.3 s: nothing is lifted yet
    assert not entry["reached_target"] and entry["chosen_scale"] == 0.5
    assert report["missed_target"] == ["light-hard-slippery"] and report["outputs"]["limits"] is None
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "no scale reached the success target for light-hard-slippery" in capsys.readouterr().out
