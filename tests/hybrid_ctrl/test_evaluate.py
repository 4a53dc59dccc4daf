"""Evaluation keeps going when one episode's simulation fails."""
import copy

from hybrid_ctrl import trials
from hybrid_ctrl.experiments import evaluate as evaluation
from hybrid_ctrl.scenario import load_scenario


def test_a_failed_simulation_is_a_failed_trial_with_its_error(monkeypatch):
    def diverging(scenario, trial=0, **kwargs):
        raise RuntimeError("SceneGraph encountered a non-finite value (e.g., NaN or infinity)\nmore")

    monkeypatch.setattr(trials, "run_episode", diverging)
    report = evaluation.evaluate(copy.deepcopy(load_scenario()), ["sponge"], 2, 0, workers=1, progress=False)
    assert report["success_rate"] == 0.0
    assert [r["error"].startswith("SceneGraph encountered a non-finite") for r in report["results"]] == [True, True]
    assert report["objects"]["sponge"]["errors"] == 2
    assert "failed to simulate" in evaluation.format_table(report)


def test_the_wilson_interval_brackets_the_rate_and_narrows_with_trials():
    from hybrid_ctrl.trials import wilson_interval
    lo, hi = wilson_interval(75, 80)
    assert lo < 75 / 80 < hi and abs(lo - 0.862) < 1e-3 and abs(hi - 0.973) < 1e-3  # the textbook figures
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] > 0.9999
    assert (lambda a, b: b[1] - b[0] < a[1] - a[0])(wilson_interval(8, 10), wilson_interval(80, 100))
