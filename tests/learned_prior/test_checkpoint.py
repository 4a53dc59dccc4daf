"""Checkpoints: weights_only round trip with their config; layout, model and corruption errors."""
import pytest
import torch

from plant.skin_layout import load_layout
from learned_prior.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, save_checkpoint
from learned_prior.demos import LABEL_NAMES
from learned_prior.models import build_model


@pytest.fixture
def saved(tmp_path, layout):
    torch.manual_seed(0)
    model = build_model("gcn-compact", layout, fc=(32, 16))
    model.set_normalization(torch.rand(20, 384, 3), torch.rand(20, 16), torch.rand(20, 16))
    path = save_checkpoint(tmp_path / "ckpt.pt", model, layout, {"lr": 1e-3, "betas": (0.9, 0.999),
                                                                 "preprocess": {"steps": 330}},
                           epoch=3, best_val=0.5, best_epoch=2, history=[{"epoch": 1, "val_loss": 0.9}])
    return path, model


def test_round_trip_with_weights_only_carries_the_config(saved, layout):
    path, model = saved
    raw = torch.load(path, weights_only=True)  # plain values and tensors only
    assert raw["model"]["name"] == "gcn-compact" and raw["model"]["fc"] == [32, 16]
    assert raw["model"]["gcn"] == [14, 28, 56, 112, 112, 112] and raw["model"]["node_reduction"] == 8
    assert raw["layout"] == {"name": "paper-384", "fingerprint": layout.fingerprint, "num_taxels": 384}
    assert tuple(raw["label_names"]) == LABEL_NAMES and raw["use_labels"] is True
    assert set(raw["normalization"]) == {"tactile_mean", "tactile_std", "joints_mean", "joints_std",
                                         "target_mean", "target_std"}
    assert raw["training"]["betas"] == [0.9, 0.999] and raw["epoch"] == 3 and raw["project_version"]
    loaded, ckpt = load_checkpoint(path, layout, "gcn-compact")
    assert not loaded.training and ckpt["best_epoch"] == 2
    x = (torch.rand(3, 384, 3), torch.rand(3, 16), torch.rand(3, 6))
    model.eval()
    torch.testing.assert_close(loaded(*x), model(*x), atol=0, rtol=0)
    torch.testing.assert_close(loaded.target_mean, model.target_mean)


def test_a_checkpoint_for_another_layout_names_both(saved):
    path, _ = saved
    xela = load_layout("xela-368")
    with pytest.raises(CheckpointError, match=r"skin layout 'paper-384'.*given layout 'xela-368'") as info:
        load_checkpoint(path, xela)
    assert xela.fingerprint in str(info.value) and "685ba5abd48e0c01" in str(info.value)
    with pytest.raises(CheckpointError, match="fingerprint 0000"):
        load_checkpoint(path, "0000")


def test_a_checkpoint_of_another_model_names_both(saved, layout):
    path, _ = saved
    with pytest.raises(CheckpointError, match=r"holds model 'gcn-compact', not the requested 'model-i'"):
        load_checkpoint(path, layout, "model-i")


def test_corrupt_and_foreign_files_give_clear_errors(saved, tmp_path):
    path, _ = saved
    data = path.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"truncated\.pt: not a readable checkpoint \(truncated or corrupt"):
        read_checkpoint(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all" * 10)
    with pytest.raises(CheckpointError, match="corrupt"):
        read_checkpoint(garbage)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="not a hybrid-ctrl checkpoint"):
        read_checkpoint(other)
    unsafe = tmp_path / "unsafe.pt"
    torch.save({"format": "hybrid-ctrl-checkpoint", "thing": CheckpointError("x")}, unsafe)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):  # weights_only refuses it
        read_checkpoint(unsafe)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        read_checkpoint(tmp_path / "missing.pt")
