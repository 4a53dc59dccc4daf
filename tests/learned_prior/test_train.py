"""Training: a tiny run writes metrics.csv, best.pt and last.pt; resume continues exactly.

Synthetic trials (a joint ramp with touch that follows it), shrunken models, short trials."""
import csv
import json
import math

import numpy as np
import pytest
import torch

from plant.skin_layout import SkinLayout, Taxel
from learned_prior.checkpoint import CheckpointError, load_checkpoint, read_checkpoint
from learned_prior.demos import Header, Trial, trial_id, write_demos
from learned_prior.registry import build_model
from learned_prior.preprocess import PreprocessConfig, build_split
from learned_prior.train import TrainConfig, train



SMALL = {"gcn": (4, 8), "fc": (16,)}
LABELS = {"sponge": [1.0, 0, 0, 1, 1, 0], "purse": [0.0, 1, 1, 0, 1, 0]}


def synthetic_trial(obj, k, n_taxels, T=120, seed=0):
    rng = np.random.default_rng(seed)
    ramp = np.clip((np.arange(T) - 10) / (T - 30), 0, 1)
    q = 0.1 + ramp[:, None] * rng.uniform(0.3, 1.0, 16)[None] * (1.2 if obj == "purse" else 1.0)
    tactile = np.zeros((T, n_taxels, 3))
    touched = rng.choice(n_taxels, size=max(1, n_taxels // 8), replace=False)
    tactile[:, touched, 2] = np.clip(ramp - 0.5, 0, None)[:, None] * rng.uniform(0.5, 2.0, len(touched))
    tactile[:, touched, 0] = 0.1 * tactile[:, touched, 2]
    return Trial(trial_id(obj, k), np.arange(T) * 0.01, q, q, tactile.astype(np.float32), np.array(LABELS[obj]),
                 np.tile([1.0, 0, 0, 0, 0, 0, 0], (T, 1)), np.zeros((T, 5)), {"object": obj, "success": True})


def trials(n_taxels, count=4):
    return [synthetic_trial(("sponge", "purse")[i % 2], i // 2, n_taxels, seed=i) for i in range(count)]


@pytest.fixture(scope="module")
def split(layout):
    return build_split(trials(layout.num_taxels), PreprocessConfig(steps=40))


def _rows(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def _config(out, **kw):
    base = dict(model="gcn-compact", out=str(out), epochs=2, lr=1e-3, batch=16, progress=False, device="cpu",
                model_overrides=dict(SMALL), preprocess=PreprocessConfig(steps=40))
    base.update(kw)
    return TrainConfig(**base)


def test_tiny_run_writes_csv_best_and_last_and_resume_continues_exactly(tmp_path, split, layout):
    straight = train(_config(tmp_path / "straight", epochs=3), split, layout, log=lambda *a: None)
    assert straight["epochs_run"] == 3

    out = tmp_path / "run"
    first = train(_config(out, epochs=2), split, layout, log=lambda *a: None)
    assert first["epochs_run"] == 2 and first["train_samples"] == 3 * 30 and first["validation_samples"] == 30
    rows = _rows(out / "metrics.csv")
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    objects = sorted(set(split.objects_of(split.validation)))
    assert set(rows[0]) == {"epoch", "train_loss", "val_loss", "val_rmse_rad", "lr", "seconds"} | {
        f"squeeze_{k}:{name}" for name in objects for k in ("slope", "error_rad")}
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()
    best = read_checkpoint(out / "best.pt")
    assert best["epoch"] == best["best_epoch"] == first["best_epoch"]
    assert best["optimizer"] is None and read_checkpoint(out / "last.pt")["optimizer"] is not None
    assert best["training"]["lr"] == 1e-3 and best["training"]["train_trials"] == list(split.train_trials)

    resumed = train(_config(out, epochs=3, resume=True), split, layout, log=lambda *a: None)
    assert resumed["epochs_run"] == 1 and resumed["last_epoch"] == 3
    rows = _rows(out / "metrics.csv")
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    a, b = read_checkpoint(tmp_path / "straight" / "last.pt"), read_checkpoint(out / "last.pt")
    for key, value in a["state_dict"].items():  # the same weights as the uninterrupted run
        torch.testing.assert_close(b["state_dict"][key], value, atol=1e-6, rtol=1e-5)
    straight_rows = _rows(tmp_path / "straight" / "metrics.csv")
    assert float(rows[2]["val_loss"]) == pytest.approx(float(straight_rows[2]["val_loss"]), rel=1e-5)
    # nothing left to do
    assert train(_config(out, epochs=3, resume=True), split, layout, log=lambda *a: None)["epochs_run"] == 0


def test_loss_falls_with_a_larger_learning_rate_and_normalisation_comes_from_training(tmp_path, split, layout):
    out = tmp_path / "fit"
    train(_config(out, epochs=6, lr=1e-2), split, layout, log=lambda *a: None)
    rows = _rows(out / "metrics.csv")
    assert float(rows[-1]["train_loss"]) < 0.7 * float(rows[0]["train_loss"])
    model, _ = load_checkpoint(out / "best.pt", layout)
    train_joints = torch.as_tensor(split.train.joints, dtype=torch.float32)
    torch.testing.assert_close(model.joints_mean, train_joints.mean(0), atol=1e-5, rtol=1e-5)


def test_no_labels_and_resume_mismatch(tmp_path, split, layout):
    out = tmp_path / "blind"
    train(_config(out, epochs=1, use_labels=False), split, layout, log=lambda *a: None)
    ckpt = read_checkpoint(out / "best.pt")
    assert ckpt["use_labels"] is False and ckpt["model"]["use_labels"] is False
    with pytest.raises(CheckpointError, match=r"use_labels False \(requested True\)"):
        train(_config(out, epochs=2, resume=True), split, layout, log=lambda *a: None)
    with pytest.raises(CheckpointError, match=r"model 'gcn-compact' \(requested 'model-iv'\)"):
        train(_config(out, epochs=2, resume=True, use_labels=False, model="model-iv"), split, layout,
              log=lambda *a: None)


def subset_layout(base, patches, name):
    keep = [t for t in base.taxels if t.patch in patches]
    return SkinLayout(name=name, taxels=[Taxel(i, t.body, t.position, t.normal, t.tangent, t.patch, t.finger,
                                               t.segment) for i, t in enumerate(keep)])


def test_cli_train_resume_and_analyze_features_on_a_users_layout(tmp_path, layout, capsys):
    from hybrid_ctrl.cli import main

    mine = subset_layout(layout, {"index_DP", "index_MP", "thumb_DP", "thumb_PP1", "palm_0", "palm_3"}, "my-kit")
    data = write_demos(tmp_path / "demos.h5", Header.from_layout(mine), trials(mine.num_taxels, 4))
    out = tmp_path / "run"
    common = ["--model", "gcn-compact", "--data", str(data), "--out", str(out), "--lr", "1e-3", "--batch", "200",
              "--no-progress", "--device", "cpu"]
    assert main(["train", *common, "--epochs", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["layout"]["name"] == "my-kit" and summary["epochs_run"] == 1
    assert main(["train", *common, "--epochs", "2", "--resume"]) == 0
    capsys.readouterr()
    assert [int(r["epoch"]) for r in _rows(out / "metrics.csv")] == [1, 2]

    features = tmp_path / "features"
    assert main(["analyze-features", "--checkpoint", str(out / "best.pt"), "--data", str(data),
                 "--out", str(features), "--trials", "all"]) == 0
    brief = json.loads(capsys.readouterr().out)
    assert brief["trials"] == 4 and brief["samples"] == 4 * 45 and brief["filters"] == 112
    result = json.loads((features / "pca.json").read_text())
    assert len(result["nodes"]) == mine.num_taxels and {"pc1", "pc2", "finger", "segment"} <= set(result["nodes"][0])
    assert (features / "pca.png").stat().st_size > 1000
    assert 0 <= result["separation"]["finger"] <= 1

    assert main(["train", *common, "--model", "model-v", "--epochs", "1"]) == 2
    assert "no model named 'model-v'" in capsys.readouterr().err


def test_several_files_are_pooled_with_their_ids_kept_apart(tmp_path, layout):
    from learned_prior.train import load_split

    a = write_demos(tmp_path / "clean.h5", Header.from_layout(layout), trials(layout.num_taxels, 4))
    b = write_demos(tmp_path / "noisy.h5", Header.from_layout(layout), trials(layout.num_taxels, 4))
    split, got = load_split([a, b], PreprocessConfig(steps=40))
    assert got.fingerprint == layout.fingerprint
    assert len(split.trial_ids) == 8 and len(set(split.trial_ids)) == 8  # same ids in both files
    assert split.trial_ids == sorted(split.trial_ids)  # as one merged file lists them
    assert {int(t.split("/")[1]) // 1000 for t in split.trial_ids} == {0, 1}  # file 1's slots + 1000
    assert not set(split.train_trials) & set(split.validation_trials)
    single, _ = load_split(a, PreprocessConfig(steps=40))
    assert len(split.train) + len(split.validation) == 2 * (len(single.train) + len(single.validation))

    other = subset_layout(layout, {"index_DP", "thumb_DP", "palm_0"}, "other")
    c = write_demos(tmp_path / "other.h5", Header.from_layout(other), trials(other.num_taxels, 2))
    with pytest.raises(ValueError, match="pooled files need one layout"):
        load_split([a, c], PreprocessConfig(steps=40))


def test_cli_fc_widths_replace_the_models_head(tmp_path, layout, capsys):
    from hybrid_ctrl.cli import main

    mine = subset_layout(layout, {"index_DP", "thumb_DP", "palm_0"}, "tiny")
    data = write_demos(tmp_path / "demos.h5", Header.from_layout(mine), trials(mine.num_taxels, 4))
    common = ["--data", str(data), "--lr", "1e-3", "--batch", "200", "--no-progress", "--device", "cpu",
              "--epochs", "1"]
    assert main(["train", "--model", "model-iii", "--fc", "8,4", "--out", str(tmp_path / "run"), *common]) == 0
    capsys.readouterr()
    ckpt = read_checkpoint(tmp_path / "run" / "last.pt")
    assert list(ckpt["model"]["fc"]) == [8, 4] and list(ckpt["model"]["gcn"]) == [14, 28, 56]
    with pytest.raises(SystemExit) as info:
        main(["train", "--model", "model-iii", "--fc", "8,x", "--out", str(tmp_path / "bad"), *common])
    assert info.value.code == 2 and "argument --fc: expected comma-separated integers >= 1, got '8,x'" in \
        capsys.readouterr().err


@pytest.mark.parametrize("conv, options", [("GraphConv", {}), ("ChebConv", {"K": 2})])
def test_a_gcn_with_a_pyg_convolution_by_name_trains_and_reloads(tmp_path, split, layout, conv, options):
    out = tmp_path / conv
    summary = train(_config(out, epochs=1, model_overrides={**SMALL, "conv": conv, "conv_options": options}),
                    split, layout, log=lambda *a: None)
    assert summary["epochs_run"] == 1
    ckpt = read_checkpoint(out / "last.pt")
    assert ckpt["model"]["conv"] == conv and ckpt["model"]["conv_options"] == options
    model, _ = load_checkpoint(out / "last.pt", layout)
    assert [type(c.conv).__name__ for c in model.convs] == [conv, conv]
    torch.manual_seed(0)  # the run's seed: the same initial weights
    rebuilt = build_model("gcn-compact", layout, **SMALL, conv=conv, conv_options=options)
    first = [k for k in ckpt["state_dict"] if k.startswith("convs.0.conv.")]
    assert first and not all(torch.equal(rebuilt.state_dict()[k], ckpt["state_dict"][k]) for k in first)  # trained
    rebuilt.load_state_dict(ckpt["state_dict"])
    x = (torch.as_tensor(split.validation.tactile[:5], dtype=torch.float32),
         torch.as_tensor(split.validation.joints[:5], dtype=torch.float32),
         torch.as_tensor(split.validation.labels[:5], dtype=torch.float32))
    torch.testing.assert_close(model(*x), rebuilt.eval()(*x), atol=0, rtol=0)
    assert math.isfinite(float(_rows(out / "metrics.csv")[0]["val_loss"]))


PLUGIN_MODEL = '''
from dataclasses import dataclass

import torch
from torch import nn

from learned_prior.models import NormalizedModel
from learned_prior.registry import register_model


@dataclass(frozen=True)
class PooledConfig:  # no defaults needed for the three fields the builder sets
    name: str
    num_taxels: int
    use_labels: bool
    hidden: int = 8


@register_model("cli-pooled", PooledConfig)
class Pooled(NormalizedModel):
    def __init__(self, config, graph=None):
        super().__init__()
        self.config = config
        self.net = nn.Sequential(nn.Linear(3 + 16 + 6, config.hidden), nn.ReLU(), nn.Linear(config.hidden, 16))

    def forward(self, tactile, joints, labels):
        x = torch.cat([tactile.mean(1), (joints - self.joints_mean) / self.joints_std, labels], 1)
        return self.net(x) * self.target_std + self.target_mean
'''


def test_cli_trains_a_plugin_files_model_and_a_conv_by_name(tmp_path, layout, capsys):
    from hybrid_ctrl.cli import main

    mine = subset_layout(layout, {"index_DP", "thumb_DP", "palm_0"}, "tiny")
    data = write_demos(tmp_path / "demos.h5", Header.from_layout(mine), trials(mine.num_taxels, 4))
    plugin = tmp_path / "cli_models.py"
    plugin.write_text(PLUGIN_MODEL)
    common = ["--data", str(data), "--lr", "1e-3", "--batch", "200", "--no-progress", "--device", "cpu",
              "--epochs", "1"]
    assert main(["train", "--plugin", str(plugin), "--model", "cli-pooled", "--out", str(tmp_path / "mine"),
                 *common]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "cli-pooled"
    ckpt = read_checkpoint(tmp_path / "mine" / "last.pt")
    assert ckpt["model"] == {"name": "cli-pooled", "num_taxels": mine.num_taxels, "use_labels": True, "hidden": 8}
    assert ckpt["training"]["plugins"] == [str(plugin)]
    assert main(["train", "--model", "gcn-compact", "--conv", "ChebConv", "--conv-option", "K=2", "--fc", "8",
                 "--out", str(tmp_path / "cheb"), *common]) == 0
    capsys.readouterr()
    model = read_checkpoint(tmp_path / "cheb" / "last.pt")["model"]
    assert model["conv"] == "ChebConv" and model["conv_options"] == {"K": 2}
    assert main(["train", "--plugin", str(tmp_path / "missing.py"), "--out", str(tmp_path / "bad"), *common]) == 2
    assert "missing.py': no such file" in capsys.readouterr().err
    assert main(["train", "--conv", "NoSuchConv", "--out", str(tmp_path / "bad"), *common]) == 2
    assert "unknown graph convolution 'NoSuchConv'" in capsys.readouterr().err


@pytest.fixture
def tiny_data(tmp_path, layout):
    mine = subset_layout(layout, {"index_DP", "thumb_DP", "palm_0"}, "tiny")
    return write_demos(tmp_path / "demos.h5", Header.from_layout(mine), trials(mine.num_taxels, 4))


def _cli(tmp_path, data, *extra):
    return ["train", "--data", str(data), "--out", str(tmp_path / "run"), "--lr", "1e-3", "--batch", "200",
            "--fc", "8", "--no-progress", "--device", "cpu", *extra]


def _strict_json(text):
    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=refuse)


def test_cli_train_refuses_an_earlier_runs_files_unless_resume_or_force(tmp_path, tiny_data, capsys):
    from hybrid_ctrl.cli import main

    out = tmp_path / "run"
    assert main(_cli(tmp_path, tiny_data, "--epochs", "1")) == 0
    capsys.readouterr()
    before = {name: (out / name).read_bytes() for name in ("best.pt", "last.pt", "metrics.csv")}
    assert main(_cli(tmp_path, tiny_data, "--epochs", "2")) == 2
    assert f"error: train: --out: '{out}' holds an earlier run's best.pt, last.pt, metrics.csv: pass --resume " \
           f"to continue it, --force to replace it" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in before} == before  # untouched
    assert main(_cli(tmp_path, tiny_data, "--epochs", "1", "--seed", "3", "--force")) == 0
    assert _strict_json(capsys.readouterr().out)["epochs_run"] == 1
    assert [int(r["epoch"]) for r in _rows(out / "metrics.csv")] == [1]
    assert read_checkpoint(out / "last.pt")["training"]["seed"] == 3  # the new run's
    with pytest.raises(SystemExit) as info:
        main(_cli(tmp_path, tiny_data, "--resume", "--force"))
    assert info.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    (out / "last.pt").unlink()
    assert main(_cli(tmp_path, tiny_data, "--epochs", "2", "--resume")) == 2
    assert "holds an earlier run's best.pt but no last.pt to continue" in capsys.readouterr().err


@pytest.mark.parametrize("flag, value, message", [
    ("--epochs", "0", "expected an integer >= 1, got '0'"),
    ("--batch", "0", "expected an integer >= 1, got '0'"),
    ("--lr", "nan", "expected a finite number in (0, inf], got 'nan'"),
    ("--lr", "0", "expected a finite number in (0, inf], got '0'"),
    ("--threads", "0", "expected an integer in [1, 4096], got '0'"),
    ("--seed", "-1", "expected an integer in [0, 4294967295], got '-1'"),
    ("--fc", "8,0", "expected comma-separated integers >= 1, got '8,0'"),
    ("--conv-option", "K", "expected KEY=VALUE, got 'K'"),
    ("--conv-option", "K=[", "expected KEY=VALUE with a YAML value, got 'K=['"),
])
def test_cli_train_numbers_are_checked_as_parsed(tmp_path, tiny_data, capsys, flag, value, message):
    from hybrid_ctrl.cli import main

    with pytest.raises(SystemExit) as info:
        main(_cli(tmp_path, tiny_data, flag, value))
    assert info.value.code == 2 and f"argument {flag}: {message}" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("field, value, message", [
    ("epochs", 0, "train: epochs: expected an integer >= 1, got 0"),
    ("batch", 0, "train: batch: expected an integer >= 1, got 0"),
    ("lr", float("inf"), "train: lr: expected a finite number in (0, inf], got inf"),
    ("betas", (0.9, 1.0), "train: betas[1]: expected a number in [0, 1), got 1.0"),
    ("resume", True, "train: force: --resume continues the earlier run and --force replaces it"),
])
def test_train_settings_are_checked_before_anything_is_written(tmp_path, split, layout, field, value, message):
    from plant.config import ConfigError

    cfg = _config(tmp_path / "run", force=True, **{field: value}) if field == "resume" else \
        _config(tmp_path / "run", **{field: value})
    with pytest.raises(ConfigError) as info:
        train(cfg, split, layout, log=lambda *a: None)
    assert str(info.value).startswith(message)
    assert not (tmp_path / "run").exists()


def test_a_run_that_writes_no_best_pt_reports_none_and_strict_json(tmp_path, tiny_data, capsys):
    """lr 1e30 diverges in the first step: no validation loss improves on inf, so no best.pt."""
    from hybrid_ctrl.cli import main

    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "run"), "--lr", "1e30", "--batch", "8",
                 "--fc", "8", "--no-progress", "--device", "cpu", "--epochs", "1"]) == 0
    summary = _strict_json(capsys.readouterr().out)
    assert not (tmp_path / "run" / "best.pt").exists()
    assert summary["best"] is None and summary["best_val"] is None and summary["best_epoch"] is None
    assert summary["last"] == str(tmp_path / "run" / "last.pt")


def test_cli_train_other_bad_inputs_are_errors_not_tracebacks(tmp_path, tiny_data, capsys):
    from hybrid_ctrl.cli import main

    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(_cli(tmp_path, tiny_data, "--epochs", "1", "--out", str(afile))) == 2
    assert f"error: train: --out: expected a folder, got the file '{afile}'" in capsys.readouterr().err
    assert main(_cli(tmp_path, tiny_data, "--epochs", "1", "--fc", "200000,200000")) == 2
    err = capsys.readouterr().err
    assert "error: train: model: gcn-compact with fc=(200000, 200000) holds 4.01e+10 values (160 GB in fp32" in err
    assert not (tmp_path / "run" / "last.pt").exists()

    run = tmp_path / "run"
    assert main(_cli(tmp_path, tiny_data, "--epochs", "1")) == 0
    capsys.readouterr()
    assert main(_cli(tmp_path, tiny_data, "--epochs", "2", "--resume", "--fc", "4")) == 2  # another head
    assert f"error: {run / 'last.pt'}: cannot resume: it holds fc [8] (requested [4])" in capsys.readouterr().err
    (run / "best.pt").replace(run / "last.pt")  # a best.pt holds no optimizer state
    assert main(_cli(tmp_path, tiny_data, "--epochs", "2", "--resume")) == 2
    assert "cannot resume: optimizer is None, expected a dict" in capsys.readouterr().err


def test_cli_analyze_features_refuses_an_earlier_pca_json_unless_force(tmp_path, tiny_data, capsys):
    from hybrid_ctrl.cli import main

    assert main(_cli(tmp_path, tiny_data, "--epochs", "1")) == 0
    out = tmp_path / "features"
    command = ["analyze-features", "--checkpoint", str(tmp_path / "run" / "last.pt"), "--data", str(tiny_data),
               "--out", str(out), "--trials", "all", "--last-steps", "5"]
    assert main(command) == 0
    capsys.readouterr()
    before = (out / "pca.json").read_bytes()
    _strict_json(before.decode())
    assert main(command + ["--last-steps", "6"]) == 2
    assert f"error: analyze-features: out: '{out}' holds an earlier pca.json: pass force (--force)" in \
        capsys.readouterr().err
    assert (out / "pca.json").read_bytes() == before
    assert main(command + ["--last-steps", "6", "--force"]) == 0
    assert _strict_json(capsys.readouterr().out)["last_steps"] == 6


def test_fine_tuning_starts_from_the_checkpoint_and_keeps_its_normalisation(tmp_path, split, layout):
    base = train(_config(tmp_path / "base", epochs=2), split, layout, log=lambda *a: None)
    start = read_checkpoint(base["best"])
    other = build_split(trials(layout.num_taxels, count=6)[2:], PreprocessConfig(steps=40))  # other statistics
    tuned = train(_config(tmp_path / "tuned", epochs=1, model="model-i", model_overrides={}, init_from=base["best"]),
                  other, layout, log=lambda *a: None)
    end = read_checkpoint(tuned["last"])
    assert end["model"] == start["model"]  # the checkpoint's model and config, whatever --model says
    stats = [k for k in start["state_dict"] if k.endswith(("_mean", "_std"))]
    assert len(stats) == 6
    for key in stats:  # the inputs keep the scale the weights were trained on
        torch.testing.assert_close(end["state_dict"][key], start["state_dict"][key])
    moved = [k for k in start["state_dict"] if k not in stats and not torch.equal(start["state_dict"][k],
                                                                                 end["state_dict"][k])]
    assert moved  # and the weights were trained further
    still = train(_config(tmp_path / "still", epochs=1, lr=1e-12, init_from=base["best"]), split, layout,
                  log=lambda *a: None)
    assert still["best_val"] == pytest.approx(base["best_val"], rel=1e-5)  # it starts where the checkpoint left off


def test_fine_tuning_refuses_a_checkpoint_with_another_label_setting(tmp_path, split, layout):
    base = train(_config(tmp_path / "base", epochs=1), split, layout, log=lambda *a: None)
    with pytest.raises(CheckpointError, match="use_labels"):
        train(_config(tmp_path / "tuned", epochs=1, init_from=base["best"], use_labels=False), split, layout,
              log=lambda *a: None)


def test_the_contact_weight_weighs_in_contact_samples_and_keeps_the_mean_weight_one():
    """w_i = c_i / mean(c) over the training split: an error only on in-contact samples costs
    contact_weight / mean(c) times its plain mean; 1 is the plain mean."""
    from learned_prior.preprocess import Samples
    from learned_prior.train import _Loss, _Tensors, check_settings
    from plant.config import ConfigError

    n, taxels = 10, 4
    tactile = np.zeros((n, taxels, 3), np.float32)
    tactile[:4, :, 2] = 1.0  # 4 of 10 in contact (4 N)
    target = np.zeros((n, 16))
    target[:, 0] = np.linspace(-1, 1, n)  # a target with spread (its std normalises the loss)
    data = _Tensors(Samples(tactile, np.zeros((n, 16)), np.zeros((n, 6)), target, np.zeros(n, int)), "cpu")

    class Fixed(torch.nn.Module):  # predicts the target, off by 1 rad on joint 1 of the in-contact samples
        def forward(self, t, j, l):
            out = data.target.clone()
            out[:4, 1] += 1.0
            return out

    plain, weighted = _Loss(data), _Loss(data, contact_weight=5.0)
    args = (Fixed(), data.tactile, data.joints, data.labels, data.target)
    mean_c = (4 * 5.0 + 6 * 1.0) / 10
    assert float(weighted(*args)) == pytest.approx(float(plain(*args)) * 5.0 / mean_c, rel=1e-5)
    with pytest.raises(ConfigError, match="contact_weight"):
        check_settings(TrainConfig(contact_weight=0.5))
