"""The experiments of ``hybrid-ctrl experiment``: tables, cached trials, the report, the paper's numbers."""

import json

import pytest

from hybrid_ctrl import trials as trials_module
from hybrid_ctrl.cli import main
from hybrid_ctrl.experiments import EXPERIMENTS, base, report, safety, untrained
from hybrid_ctrl.experiments.paper import PAPER_FILE, load_paper
from hybrid_ctrl.summary import traces
from plant.config import ConfigError


def _tiny(tmp_path, **kw):
    return base.ExperimentRun(tmp_path / "exp", quick=True, backend=1, progress=False, max_objects=1,
                              duration=0.3, **kw)


def _count_episodes(monkeypatch):
    calls = []
    real = trials_module.run_episode

    def counted(scenario, **kw):
        calls.append(scenario.station.object)
        return real(scenario, **kw)

    monkeypatch.setattr(trials_module, "run_episode", counted)
    return calls


def test_the_paper_numbers_load_and_a_bad_count_names_the_file_and_key(tmp_path):
    paper = load_paper()
    assert paper.table_2_total.rate == pytest.approx(0.7375)
    assert len(paper.table_2) == 16 and paper.table_2_of("plastic_beaker").successes == 5
    assert [m.successes for m in paper.table_1] == [5, 1, 0, 0]
    bad = tmp_path / "paper.yaml"
    bad.write_text(PAPER_FILE.read_text().replace("{successes: 59, trials: 80}", "{successes: 81, trials: 80}"))
    with pytest.raises(ConfigError, match=r"paper\.yaml.*table_2_total.*81/80"):
        load_paper(bad)
    bad.write_text(PAPER_FILE.read_text().replace("object: cork_block", "object: no_such_thing"))
    with pytest.raises(ConfigError, match="no_such_thing"):
        load_paper(bad)


def test_traces_keep_each_windows_peak():
    times = [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]  # 0.3 s: 3 windows, the sample at 0.3 joins the last
    out = traces(times, [1.0, 3.0, 2.0, 0.5, 4.0, 0.0, 5.0], [0.1, 0.0, 0.2, 0.3, 0.0, 0.0, 0.0])
    assert out["total_normal_force"] == [3.0, 2.0, 5.0]
    assert out["compression_mm"] == [0.1, 0.3, 0.0]
    assert traces([], [])["total_normal_force"] == []


def test_rate_and_cells():
    cell = base.rate([{"success": True}, {"success": False}, {"success": True}, {"success": True}])
    assert cell["successes"] == 3 and cell["rate"] == 0.75 and cell["interval_95"][0] < 0.75 < cell["interval_95"][1]
    assert base.fraction(cell).startswith("3/4 (0.75, ")
    assert base.pm(base.mean_sd([1.0, 3.0, None])) == "2.00 +- 1.41"
    assert base.fraction(base.rate([])) == "-"


def test_every_experiment_module_keeps_the_contract():
    import importlib
    for name, module in EXPERIMENTS.items():
        try:
            m = importlib.import_module(module)
        except ModuleNotFoundError:
            pytest.fail(f"experiment {name}: no module {module}")
        assert m.NAME == name and m.TITLE and m.PAPER and callable(m.run)


def test_safety_runs_once_then_reuses_its_trials_and_the_report_holds_its_table(tmp_path, monkeypatch):
    run = _tiny(tmp_path)
    calls = _count_episodes(monkeypatch)
    value = safety.run(run)
    assert len(calls) == 2  # one object (first class), hybrid and policy alone
    table = value["tables"][0]
    assert [row[2] for row in table["rows"]] == ["filter on (hybrid)", "filter off (policy alone)"]
    assert table["rows"][0][0] == "light-soft-slippery" and table["verdict"].startswith("Filter on:")
    assert (run.out / "safety" / "result.json").is_file()
    spent = value["trial_time"]
    assert spent["trials"] == 2 and spent["invocations"] == 1 and spent["seconds"] > 0
    again = safety.run(run)
    assert len(calls) == 2, "a rerun takes the cached trials"
    assert again["trial_time"] == spent and again["numbers"] == value["numbers"]
    path = report.write_report(run.out)
    text = path.read_text()
    assert "## The safety filter on and off" in text and "| class | object | controller |" in text
    assert "Not run: models, labels, features, disturbance, untrained" in text
    assert "quick runs" in text and "Its 2 trials took" in text
    data = json.loads((run.out / "report.json").read_text())
    assert data["experiments"]["safety"]["numbers"]["light-soft-slippery"]["hybrid"]["success"]["trials"] == 1
    assert data["paper"]["table_2_total"] == {"successes": 59, "trials": 80}


def test_untrained_lays_out_table_2_with_the_papers_cells(tmp_path, monkeypatch):
    run = _tiny(tmp_path)
    calls = _count_episodes(monkeypatch)
    value = untrained.run(run)
    assert calls == ["plastic_beaker"] * 3  # the policy alone, the hybrid, the demonstrator
    summary, *layouts = value["tables"]
    assert [row[0] for row in summary["rows"]] == [base.CONTROLLER_NAMES[c] for c in base.CONTROLLERS]
    assert summary["rows"][0][2] == "59/80 (0.7375)" and "against the paper's 0.7375" in summary["verdict"]
    soft = layouts[0]["rows"][0]
    assert soft[0] == "soft" and soft[1].startswith("plastic_beaker ") and soft[1].endswith("(paper 5/5)")
    assert layouts[0]["rows"][1][1:] == ["-"] * 4  # no hard object in this tiny run


def test_the_experiment_command_refuses_a_bad_catalog_before_running(tmp_path, capsys):
    bad = tmp_path / "c.yaml"
    bad.write_text("objects: [1, 2]\n")
    assert main(["experiment", "untrained", "--quick", "--catalog", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "c.yaml" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing")]) == 2


def test_a_trials_key_holds_only_what_differs_from_the_defaults():
    import copy

    from hybrid_ctrl.scenario import Scenario
    from hybrid_ctrl.trials import task_key
    plain = Scenario()
    assert task_key((plain, 0)) == task_key((copy.deepcopy(plain), 0))
    assert task_key((plain, 0)) != task_key((plain, 1))
    longer = copy.deepcopy(plain)
    longer.duration = 3.0
    assert task_key((longer, 0)) != task_key((plain, 0))
    nested = copy.deepcopy(plain)
    nested.safety.horizon = plain.safety.horizon + 1
    assert task_key((nested, 0)) != task_key((plain, 0))


def test_a_new_trial_behaviour_version_runs_finished_trials_again(monkeypatch):
    from hybrid_ctrl import trials
    from hybrid_ctrl.scenario import Scenario
    before = trials.task_key((Scenario(), 0))
    monkeypatch.setattr(trials, "TRIAL_BEHAVIOUR_VERSION", trials.TRIAL_BEHAVIOUR_VERSION + 1)
    assert trials.task_key((Scenario(), 0)) != before


def test_a_table_of_batch_seeds_is_summarised_in_the_report():
    assert report._seed_text("batches", {"a": 2401, "b": 2310, "c": 2555}) == \
        "batches: 3 batches, seeds 2310-2555 (each in report.json)"
    assert report._seed_text("trials", 2320) == "trials 2320"
