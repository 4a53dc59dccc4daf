"""The models (Table I) and features (Fig. 10) experiments and their shared training cache:
tiny real runs (2 objects, 1 trial, 1 epoch, 1 s episodes) and reruns that reuse everything."""
import json

import numpy as np
import pytest

from hybrid_ctrl.experiments import base, features, models, training
from hybrid_ctrl.experiments.features import silhouette, silhouette_samples

TINY_OBJECTS = "potato_chip_cylinder,sponge"


def test_silhouette_matches_hand_computed_cases():
    # two groups on a line: a = 1 for every point; b = 4.5, 3.5, 3.5, 4.5
    assert silhouette([[0.0], [1.0], [4.0], [5.0]], ["a", "a", "b", "b"]) == pytest.approx((7 / 9 + 5 / 7) / 2)
    # a point alone in its group scores 0; (1: a = 1, b = 1) -> 0; (2: a = 1, b = 2) -> 0.5
    assert silhouette_samples([[0.0], [1.0], [2.0]], ["x", "y", "y"]) == pytest.approx([0.0, 0.0, 0.5])
    # 2-D: a right triangle's legs of 3 and 4 against a far point
    points = [[0, 0], [3, 0], [0, 4], [20, 0]]
    s = silhouette_samples(points, [0, 0, 0, 1])
    a0, b0 = (3 + 4) / 2, 20.0
    a1, b1 = (3 + 5) / 2, 17.0
    a2, b2 = (4 + 5) / 2, np.hypot(20, 4)
    assert s == pytest.approx([(b0 - a0) / b0, (b1 - a1) / b1, (b2 - a2) / b2, 0.0])
    # groups by any label type; separate tight clusters -> near 1, interleaved -> negative
    tight = np.r_[np.zeros((5, 2)), np.full((5, 2), 10.0)] + np.random.default_rng(0).normal(0, 0.01, (10, 2))
    assert silhouette(tight, [1] * 5 + [2] * 5) > 0.99
    assert silhouette([[0.0], [1.0], [2.0], [3.0]], ["a", "b", "a", "b"]) < 0
    with pytest.raises(ValueError, match="2 groups"):
        silhouette([[0.0], [1.0]], ["a", "a"])
    with pytest.raises(ValueError, match="labels"):
        silhouette([[0.0], [1.0]], ["a"])


@pytest.fixture
def tiny(monkeypatch, tmp_path):
    """Sizes cut down: 2 objects x 1 demonstration of 1 s (kept though it fails), 1 epoch,
    1 trial per batch, 1 s closed-loop episodes, in this process."""
    monkeypatch.setattr(training, "DEMO_OBJECTS", TINY_OBJECTS)
    monkeypatch.setattr(training, "DEMO_TRIALS", (1, 1))
    monkeypatch.setattr(training, "DEMO_DURATION", 1.0)
    monkeypatch.setattr(training, "DEMO_MAX_ATTEMPTS", 1)
    monkeypatch.setattr(training, "DEMO_KEEP_FAILED", True)
    monkeypatch.setattr(training, "EPOCHS", (1, 1))
    monkeypatch.setattr(models, "MODELS", ("model-i", "model-iv"))
    monkeypatch.setattr(models, "OBJECTS", TINY_OBJECTS)
    monkeypatch.setattr(models, "CHIP_TRIALS", (1, 1))
    monkeypatch.setattr(models, "OBJECT_TRIALS", (1, 1))
    shipped = base.controller_scenario

    def short(name, catalog=None):
        scenario = shipped(name, catalog)
        scenario.duration = 1.0
        return scenario

    monkeypatch.setattr(base, "controller_scenario", short)
    return base.ExperimentRun(tmp_path / "out", quick=True, backend=1, progress=False)


def _forbid_work(monkeypatch):
    """A rerun must collect, train and simulate nothing."""
    import hybrid_ctrl.demos.collect
    import hybrid_ctrl.trials
    import learned_prior.train

    def refuse(*args, **kwargs):
        raise AssertionError("a rerun did work that is cached")

    monkeypatch.setattr(hybrid_ctrl.demos.collect, "run_slot", refuse)
    monkeypatch.setattr(learned_prior.train, "train", refuse)
    monkeypatch.setattr(hybrid_ctrl.trials, "run_trial", refuse)


def _without_wall(value):
    return {k: v for k, v in value.items() if k != "wall_s"}


def test_models_experiment_tiny_run_and_cached_rerun(tiny, monkeypatch):
    value = models.run(tiny)
    assert value["name"] == "models" and value["quick"] is True
    table_1, per_object = value["tables"]
    assert table_1["paper"] == "table_1" and table_1["verdict"].endswith("on the chip cylinder.")
    assert [r[0] for r in table_1["rows"]] == ["Model I (CPU head: FC 500-120-50)", "Model IV (paper size)",
                                               "shipped checkpoint (gcn-compact, reference)"]
    assert table_1["rows"][0][1] == "21.6 M" and table_1["rows"][0][7] == "5/5"
    assert table_1["rows"][1][8] == "5 +- 0 cm, 0 +- 0 deg"
    assert per_object["columns"] == ["model", "potato_chip_cylinder", "sponge", "all"]
    numbers = value["numbers"]
    for key in ("model-i", "model-iv", "shipped"):
        cell = numbers[key]
        assert cell["chip"]["trials"] == 1 and cell["all_objects"]["trials"] == 2
        assert cell["height_error_cm"]["n"] == 1 and cell["orientation_error_deg"]["n"] == 1
    assert numbers["model-i"]["training"]["epochs"] == 1 and numbers["model-i"]["training"]["epoch_seconds"] > 0
    assert numbers["shipped"]["training"] is None and numbers["shipped"]["parameters"] > 1e6
    folder = tiny.out / "models"
    assert (folder / "success.png").stat().st_size > 1000 and value["figures"] == ["success.png"]
    assert json.loads((folder / "result.json").read_text())["numbers"] == numbers
    assert (tiny.out / "data" / "demos-quick.h5").is_file()  # a quick run's own files
    assert (tiny.out / "models-quick" / "model-i" / "best.pt").is_file()
    assert not (tiny.out / "models-quick" / "model-i" / "last.pt").exists()  # removed once finished
    assert len(list((folder / "trials").glob("*.jsonl"))) == 6  # 3 checkpoints x (chip, others)

    _forbid_work(monkeypatch)
    again = models.run(tiny)
    assert _without_wall(again) == _without_wall(value)


def test_features_experiment_tiny_run_and_cached_rerun(tiny, monkeypatch):
    value = features.run(tiny)
    (table,) = value["tables"]
    assert [r[0] for r in table["rows"]] == ["Model I (CPU head: FC 500-120-50), trained",
                                             "Model I (CPU head: FC 500-120-50), untrained"]
    assert table["rows"][0][1] == "2 x 45 x 112" and table["verdict"].startswith("Silhouette of the trained")
    for key in ("trained", "untrained"):
        got = value["numbers"][key]
        assert got["samples"] == 2 * 45 and got["dimensions"] == 2 * 45 * 112
        for grouping in ("finger", "segment"):
            assert -1 <= got[grouping]["silhouette"] <= 1 and 0 <= got[grouping]["separation"] <= 1
        assert (tiny.out / "features" / f"{key}" / "pca.png").is_file()
    assert value["figures"] == ["trained/pca.png", "untrained/pca.png"]
    # (1 s episodes touch nothing: every node's features are equal and both maps collapse to a point)

    _forbid_work(monkeypatch)
    again = features.run(tiny)
    assert _without_wall(again) == _without_wall(value)


def test_trained_checkpoint_resumes_an_interrupted_run_and_retrains_a_changed_recipe(tiny, monkeypatch):
    from learned_prior.train import train

    data = training.demonstrations(tiny)
    folder = training.model_folder(tiny, "model-iv")
    train(training.train_config(tiny, "model-iv", True, data, folder))  # 1 epoch, then "interrupted"
    assert (folder / "last.pt").is_file() and not (folder / training.INFO_FILE).exists()
    monkeypatch.setattr(training, "EPOCHS", (2, 2))
    best = training.trained_checkpoint(tiny, "model-iv")
    info = training.training_info(tiny, "model-iv")
    assert best == folder / "best.pt" and info["resumed"] is True and info["epochs"] == 2
    assert info["summary"]["epochs_run"] == 1  # only the missing epoch ran
    assert training.trained_checkpoint(tiny, "model-iv") == best  # finished: nothing runs

    monkeypatch.setattr(training, "LR", 5e-4)  # another recipe: trained again from scratch
    training.trained_checkpoint(tiny, "model-iv")
    info = training.training_info(tiny, "model-iv")
    assert info["resumed"] is False and info["summary"]["epochs_run"] == 2 and info["recipe"]["lr"] == 5e-4
    no_labels = training.trained_checkpoint(tiny, "model-iv", use_labels=False)
    assert no_labels.parent.name == "model-iv-no-labels"
    assert training.model_title("model-iv", False) == "Model IV (paper size), no labels"


def test_labels_experiment_tiny_run_its_figures_and_cached_rerun(tiny, monkeypatch):
    from hybrid_ctrl.experiments import labels
    value = labels.run(tiny)
    table = value["tables"][0]
    assert [row[1] for row in table["rows"]] == [c.title for c in labels.CONDITIONS] * 2
    assert [row[0] for row in table["rows"]][::4] == [base.CONTROLLER_NAMES["policy"], base.CONTROLLER_NAMES["hybrid"]]
    wrong = tiny.out / "labels" / "trials" / "policy-wrong.jsonl"
    row = json.loads(wrong.read_text().splitlines()[0])["row"]
    assert len(row["traces"]["total_normal_force"]) == 10  # 1 s at 10 Hz
    assert value["figures"] == ["fig8_force.png", "fig9_compression.png"]
    assert "Policy alone: wrong labels press" in table["verdict"]
    assert set(value["numbers"]) == {f"{c}/{k.key}" for c in ("policy", "hybrid") for k in labels.CONDITIONS}
    _forbid_work(monkeypatch)
    again = labels.run(tiny)
    assert again["numbers"] == value["numbers"]
