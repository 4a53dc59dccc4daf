"""The disturbance experiment (hybrid_ctrl/experiments/disturbance.py): its plan, tables, figure and cache."""
import json

import pytest

from hybrid_ctrl import trials
from hybrid_ctrl.experiments import base, disturbance


def test_the_full_plan_has_16_trials_a_direction_at_2_n_and_every_batch_its_own_seed(tmp_path):
    objects = disturbance.training_objects()
    assert len(objects) == 8
    full = disturbance.plan(base.ExperimentRun(tmp_path, quick=False, seed=10), objects)
    assert len({b.seed for b in full}) == len(full) == len({b.name for b in full}) == 3 * (1 + 2 * 5)
    for controller in base.CONTROLLERS:
        mine = [b for b in full if b.controller == controller]
        for direction in disturbance.DIRECTIONS:
            key = [b for b in mine if b.direction == direction and b.magnitude == 2.0]
            assert len(key) == 1 and key[0].trials * len(key[0].objects) >= 16
            assert key[0].objects == objects
            others = [b for b in mine if b.direction == direction and b.magnitude not in (0.0, 2.0)]
            assert sorted(b.magnitude for b in others) == [0.5, 1.0, 3.0, 4.0]
            assert all(b.trials * len(b.objects) < 16 for b in others)  # fewer elsewhere
        assert [b.magnitude for b in mine].count(0.0) == 1  # one no-pull baseline
    quick = disturbance.plan(base.ExperimentRun(tmp_path, quick=True, seed=10), objects)
    # one 10 s episode a batch (3-6 s each): every cell of the hybrid, the baseline, 2 N and 4 N of
    # the others: about 2 minutes on one core
    assert all(b.trials == 1 and len(b.objects) == 1 for b in quick)
    assert len(quick) == 11 + 2 * 5
    assert {o for b in quick for o in b.objects} == set(objects)
    seeds = {b.name: b.seed for b in full}
    assert all(seeds[b.name] == b.seed for b in quick)  # a batch's seed is the same in both runs
    # within a cell the controllers see the same object
    for cell in {(b.direction, b.magnitude) for b in quick}:
        assert len({b.objects[0] for b in quick if (b.direction, b.magnitude) == cell}) == 1


def test_the_pull_scenario_is_the_controllers_with_the_pull_in_its_hold():
    s = disturbance.pull_scenario("hybrid", "sideways", 3.0)
    assert s.controller == "policy" and s.safety.enabled and s.duration == 10.0
    assert (s.station.pull.enabled, s.station.pull.direction, s.station.pull.magnitude) == (True, "sideways", 3.0)
    assert s.station.pull.onset == 6.5 and s.station.pull.duration == 0.3
    assert disturbance.pull_scenario("demonstrator", "down", 0.0).controller == "expert"


def test_a_tiny_run_writes_its_tables_and_figure_and_a_second_run_reuses_its_trials(tmp_path, monkeypatch):
    # one controller, one direction, one magnitude, one object, 2.5 s episodes pulled at 1.5 s
    # (the hybrid holds the purse by 1 s): a pulled batch and the baseline, one episode each
    monkeypatch.setattr(disturbance, "CONTROLLERS", ("hybrid",))
    monkeypatch.setattr(disturbance, "DIRECTIONS", ("down",))
    monkeypatch.setattr(disturbance, "MAGNITUDES", (2.0,))
    monkeypatch.setattr(disturbance, "EPISODE_DURATION", 2.5)
    monkeypatch.setattr(disturbance, "ONSET", 1.5)
    monkeypatch.setattr(disturbance, "training_objects", lambda: ["purse"])
    run = base.ExperimentRun(tmp_path, quick=True, progress=False, seed=7)
    value = disturbance.run(run)
    assert (value["name"], value["paper"]) == ("disturbance", "Sec. V-D")
    result = json.loads((tmp_path / "disturbance" / base.RESULT_FILE).read_text())
    assert result["tables"] == value["tables"]
    all_trials, held, baseline, displacement = value["tables"]
    assert all_trials["paper"] == "disturbance" and all_trials["columns"] == ["controller", "direction", "2 N"]
    assert len(all_trials["rows"]) == 1 and all_trials["rows"][0][:2] == [base.CONTROLLER_NAMES["hybrid"], "down"]
    cell = value["numbers"]["cells"]["hybrid"]["down"]["2"]
    assert all_trials["rows"][0][2] == base.fraction(cell["all"]) and cell["all"]["trials"] == 1
    assert held["rows"][0][2] == base.fraction(cell["held"])
    assert "2 N down" in all_trials["verdict"] and "goal 0.80" in all_trials["verdict"]
    assert baseline["rows"][0][0] == base.CONTROLLER_NAMES["hybrid"]
    assert value["numbers"]["baseline"]["hybrid"]["success"]["trials"] == 1
    assert displacement["rows"][0][2].count("+-") == 1
    assert cell["held_at_onset"] == 1 and cell["max_displacement_mm"]["mean"] > 0.5  # it held the purse; 2 N moved it
    assert value["figures"] == ["recovery.png"] and (tmp_path / "disturbance" / "recovery.png").stat().st_size > 1000
    assert set(value["seeds"]["batches"]) == {"hybrid-no-pull", "hybrid-down-2N"}
    cached = sorted(p.name for p in (tmp_path / "disturbance" / "trials").glob("*.jsonl"))
    assert cached == ["hybrid-down-2N.jsonl", "hybrid-no-pull.jsonl"]

    def no_more(task):
        raise AssertionError("a cached trial ran again")

    monkeypatch.setattr(trials, "run_trial", no_more)
    again = disturbance.run(run)
    assert again["tables"] == value["tables"] and again["numbers"] == value["numbers"]
