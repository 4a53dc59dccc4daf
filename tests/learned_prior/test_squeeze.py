"""The offline squeeze figures: the slope of the predicted offset on the label's, in contact,
on the gripping joints, per object; and training reports them per validation object."""
import csv
import json

import numpy as np
import pytest

from learned_prior.preprocess import PreprocessConfig, build_split
from learned_prior.squeeze import squeeze_columns, squeeze_fit
from learned_prior.train import TrainConfig, train

from tests.learned_prior.test_train import SMALL, trials


def _samples(n=40, taxels=8, seed=0):
    rng = np.random.default_rng(seed)
    joints = rng.uniform(0.0, 1.0, (n, 16))
    label = np.zeros((n, 16))
    label[:, :4] = rng.uniform(0.02, 0.06, (n, 4))  # the index finger squeezes; the rest follow
    tactile = np.zeros((n, taxels, 3))
    tactile[n // 2:, :, 2] = 0.5  # the second half in contact: 4 N in all
    return joints, joints + label, tactile


def test_a_squeeze_twenty_percent_deep_has_slope_one_point_two():
    joints, target, tactile = _samples()
    prediction = joints + 1.2 * (target - joints)
    prediction[:20] += 0.5  # out of contact: any error there does not count
    prediction[:, 8] += 0.005  # a joint that does not grip (its label offset is 0): left out
    fit = squeeze_fit(prediction, joints, target, tactile, ["sponge"] * 40)
    lo = (target - joints)[20:, :4]
    assert fit["sponge"]["slope"] == pytest.approx(1.2)
    assert fit["sponge"]["error_rad"] == pytest.approx(0.2 * np.abs(lo).mean())
    assert fit["sponge"]["label_offset_rad"] == pytest.approx(np.abs(lo).mean())
    assert fit["sponge"]["samples"] == 20


def test_objects_are_fitted_apart_and_one_without_contact_is_left_out():
    joints, target, tactile = _samples()
    prediction = joints + (target - joints)
    prediction[30:, :4] = joints[30:, :4]  # the purse's predicted offset is zero
    tactile[:30] = 0.0  # the sponge never touches
    names = ["sponge"] * 30 + ["purse"] * 10
    fit = squeeze_fit(prediction, joints, target, tactile, names)
    assert set(fit) == {"purse"} and fit["purse"]["slope"] == pytest.approx(0.0)
    row = squeeze_columns(fit, ["purse", "sponge"])
    assert row["squeeze_slope:purse"] == pytest.approx(0.0) and np.isnan(row["squeeze_slope:sponge"])


def test_training_writes_the_squeeze_per_validation_object(tmp_path, layout):
    split = build_split(trials(layout.num_taxels, count=10), PreprocessConfig(steps=40))
    objects = sorted(set(split.objects_of(split.validation)))
    assert objects == ["purse", "sponge"]
    summary = train(TrainConfig(model="gcn-compact", out=str(tmp_path), epochs=2, lr=1e-3, batch=16, progress=False,
                                device="cpu", model_overrides=dict(SMALL), preprocess=PreprocessConfig(steps=40)),
                    split, layout, log=lambda *a: None)
    with open(tmp_path / "metrics.csv") as handle:
        rows = list(csv.DictReader(handle))
    for name in objects:
        slopes = [float(r[f"squeeze_slope:{name}"]) for r in rows]
        assert all(np.isfinite(slopes))
        assert summary["squeeze"][name]["samples"] > 0
        assert float(rows[summary["best_epoch"] - 1][f"squeeze_slope:{name}"]) == pytest.approx(
            summary["squeeze"][name]["slope"])


def test_the_squeeze_command_reports_a_checkpoint_on_a_demo_file(tmp_path, layout, capsys):
    from hybrid_ctrl.cli import main
    from learned_prior.demos import Header, write_demos

    data = write_demos(tmp_path / "demos.h5", Header.from_layout(layout), trials(layout.num_taxels, count=10))
    summary = train(TrainConfig(model="gcn-compact", data=str(data), out=str(tmp_path / "run"), epochs=1, lr=1e-3,
                                batch=16, progress=False, device="cpu", model_overrides=dict(SMALL),
                                preprocess=PreprocessConfig(steps=40)), log=lambda *a: None)
    assert main(["squeeze", "--checkpoint", summary["best"], "--data", str(data)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["trials"] == 10 and set(result["objects"]) == {"purse", "sponge"}
    for figures in result["objects"].values():
        assert np.isfinite(figures["slope"]) and figures["error_rad"] >= 0 and figures["samples"] > 0
    assert main(["squeeze", "--checkpoint", str(tmp_path / "none.pt"), "--data", str(data)]) == 2
    assert "none.pt" in capsys.readouterr().err
