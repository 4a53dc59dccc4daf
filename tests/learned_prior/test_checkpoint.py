"""Checkpoints: weights_only round trip with their config; layout, model and corruption errors."""
import pytest
import torch

from plant.skin_layout import load_layout
from learned_prior.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, save_checkpoint
from learned_prior.demos import LABEL_NAMES
from learned_prior.registry import build_model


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


def _flip_inside_the_largest_member(path, out, count=64):
    """``path`` with ``count`` bytes inverted in the middle of its largest zip member (the weights)."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as archive:
        member = max(archive.infolist(), key=lambda info: info.file_size)
    data = bytearray(path.read_bytes())
    name_length, extra_length = struct.unpack("<HH", data[member.header_offset + 26:member.header_offset + 30])
    start = member.header_offset + 30 + name_length + extra_length + member.file_size // 2
    data[start:start + count] = bytes(b ^ 0xFF for b in data[start:start + count])
    out.write_bytes(bytes(data))
    return member.filename


def test_flipped_bytes_inside_the_weights_are_a_crc_error(saved, tmp_path, layout):
    path, _ = saved
    flipped = tmp_path / "flipped.pt"
    member = _flip_inside_the_largest_member(path, flipped)
    torch.load(flipped, weights_only=True)  # torch itself does not notice
    with pytest.raises(CheckpointError, match=r"flipped\.pt: corrupt: CRC mismatch in member '" + member):
        load_checkpoint(flipped, layout)


def _with(path, tmp_path, edit, name="edited.pt"):
    ckpt = torch.load(path, weights_only=True)
    edit(ckpt)
    out = tmp_path / name
    torch.save(ckpt, out)
    return out


def test_a_stored_config_that_does_not_fit_the_weights_fails_before_allocating(saved, tmp_path, layout,
                                                                               monkeypatch):
    """fc [200000, 200000] would be a 160 GB head: the shapes are compared on the meta device."""
    import learned_prior.checkpoint as checkpoint

    path, _ = saved
    huge = _with(path, tmp_path, lambda c: c["model"].__setitem__("fc", [200000, 200000]))
    built = []
    real = checkpoint.build_from_config
    monkeypatch.setattr(checkpoint, "build_from_config",
                        lambda config, graph=None, device=None: built.append(device) or real(config, graph, device))
    with pytest.raises(CheckpointError, match=r"edited\.pt: state_dict\['head\.0\.weight'\]: stored shape "
                                              r"\[32, 3094\], but the stored model config gives \[200000, 3094\]"):
        load_checkpoint(huge, layout)
    assert built == ["meta"]  # the real model was never built


@pytest.mark.parametrize("edit, message", [
    (lambda c: c["state_dict"].pop("head.0.bias"),
     r"state_dict lacks 1 key\(s\) of model 'gcn-compact', first 'head\.0\.bias' \(shape \[32\]\)"),
    (lambda c: c["state_dict"].__setitem__("extra.weight", torch.zeros(2)),
     r"state_dict has 1 key\(s\) that model 'gcn-compact' lacks, first 'extra\.weight' \(stored shape \[2\]\)"),
    (lambda c: c["state_dict"].__setitem__("head.0.bias", [1.0]),
     r"state_dict\['head\.0\.bias'\]: expected a tensor, got \[1\.0\]"),
    (lambda c: c.__setitem__("layout", {"name": "paper-384"}),
     r"layout: expected a dict with name, fingerprint and num_taxels, got \{'name': 'paper-384'\}"),
    (lambda c: c.__setitem__("model", ["gcn-compact"]), r"model: expected a dict with a string 'name'"),
    (lambda c: c["model"].__setitem__("fc", ["wide"]), r"model: the stored config of 'gcn-compact' is invalid"),
])
def test_a_damaged_state_or_config_names_file_key_and_value(saved, tmp_path, layout, edit, message):
    path, _ = saved
    with pytest.raises(CheckpointError, match=r"edited\.pt: " + message):
        load_checkpoint(_with(path, tmp_path, edit), layout)


def test_the_shipped_checkpoint_passes_its_checks_and_predicts_as_its_weights_say(layout):
    from learned_prior.config import DEFAULT_CHECKPOINT
    from learned_prior.registry import build_from_config, config_from_dict

    model, ckpt = load_checkpoint(DEFAULT_CHECKPOINT, layout, "gcn-compact")
    raw = torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    plain = build_from_config(config_from_dict(raw["model"]))
    plain.load_state_dict(raw["state_dict"])
    torch.manual_seed(1)
    x = (torch.rand(4, 384, 3), torch.rand(4, 16), torch.rand(4, 6))
    with torch.no_grad():
        torch.testing.assert_close(model(*x), plain.eval()(*x), atol=0, rtol=0)


def test_scenario_validation_names_a_checkpoint_whose_config_does_not_fit(saved, tmp_path):
    from learned_prior.config import PolicyConfig, validate_policy
    from plant.config import ConfigError

    path, _ = saved
    huge = _with(path, tmp_path, lambda c: c["model"].__setitem__("fc", [200000, 200000]))
    with pytest.raises(ConfigError, match=r"my\.yaml: policy\.checkpoint: .*edited\.pt: state_dict\['head\.0\.weight'\]"):
        validate_policy(PolicyConfig(checkpoint=str(huge)), "paper-384", "my.yaml")
    flipped = tmp_path / "flipped.pt"
    _flip_inside_the_largest_member(path, flipped)
    with pytest.raises(ConfigError, match=r"policy\.checkpoint: .*flipped\.pt: corrupt: CRC mismatch"):
        validate_policy(PolicyConfig(checkpoint=str(flipped)), "paper-384", "my.yaml")


def test_a_cached_read_is_kept_while_the_file_is_unchanged(saved, tmp_path, layout):
    from learned_prior.checkpoint import clear_checkpoint_cache, write_checkpoint

    path, _ = saved
    first = read_checkpoint(path, cached=True)
    assert read_checkpoint(path, cached=True) is first and read_checkpoint(path) is not first
    model, ckpt = load_checkpoint(path, layout, cached=True)
    assert ckpt is first and model.head[0].weight.data_ptr() != first["state_dict"]["head.0.weight"].data_ptr()
    other = write_checkpoint(tmp_path / "other.pt", first)
    assert read_checkpoint(other, cached=True) is not first  # one file kept: the other one now
    assert read_checkpoint(path, cached=True) is not first
    kept = read_checkpoint(path, cached=True)
    clear_checkpoint_cache()
    assert read_checkpoint(path, cached=True) is not kept
    (tmp_path / "bad.pt").write_bytes(b"not a zip")
    for _ in range(2):  # a file that fails its checks is not kept: the error every time
        with pytest.raises(CheckpointError, match="bad.pt: not a readable checkpoint"):
            read_checkpoint(tmp_path / "bad.pt", cached=True)
