"""Finite but impossible values in demonstrations and normalisation statistics are refused."""
import h5py
import numpy as np
import pytest
import torch

from learned_prior.demos import DemoFormatError, Header, Trial, load_demos, trial_id, write_demos
from learned_prior.preprocess import PreprocessConfig, build_split
from learned_prior.train import TrainConfig, check_normalization, train
from plant.config import ConfigError


def synthetic(obj, k, n, T=120, seed=0):
    rng = np.random.default_rng(seed)
    ramp = np.clip((np.arange(T) - 10) / (T - 30), 0, 1)
    q = 0.1 + ramp[:, None] * rng.uniform(0.3, 1.0, 16)[None]
    tactile = np.zeros((T, n, 3), np.float32)
    tactile[:, :8, 2] = np.clip(ramp - 0.5, 0, None)[:, None]
    labels = [1.0, 0, 0, 1, 1, 0] if obj == "sponge" else [0.0, 1, 1, 0, 1, 0]
    return Trial(trial_id(obj, k), np.arange(T) * 0.01, q, q.copy(), tactile, np.array(labels),
                 np.tile([1.0, 0, 0, 0, 0, 0, 0], (T, 1)), np.zeros((T, 5)), {"object": obj, "success": True})


def trials(n, count=4):
    return [synthetic(("sponge", "purse")[i % 2], i // 2, n, seed=i) for i in range(count)]


def test_a_file_with_tactile_1e30_is_refused_naming_trial_array_and_index(tmp_path, layout):
    path = write_demos(tmp_path / "demos.h5", Header.from_layout(layout), trials(layout.num_taxels))
    assert len(load_demos(path)) == 4
    with h5py.File(path, "r+") as f:
        f["trials/purse/0000/tactile"][50, 17, 2] = 1e30
    with pytest.raises(DemoFormatError) as caught:
        load_demos(path)
    message = str(caught.value)
    assert "trial purse/0000" in message and "tactile" in message and "[50, 17, 2]" in message
    assert "1e+30" in message


def test_a_joint_angle_of_50_rad_is_refused_and_none_is_written(tmp_path, layout):
    bad = trials(layout.num_taxels, 2)
    bad[1].q_measured[7, 4] = 50.0
    with pytest.raises(DemoFormatError, match=r"trial purse/0000.*q_measured: implausible value 50 at index \[7, 4\]"):
        write_demos(tmp_path / "demos.h5", Header.from_layout(layout), bad[::-1])
    assert not (tmp_path / "demos.h5").exists()


def test_normalisation_statistics_that_are_not_finite_or_implausible_are_refused():
    good = {"tactile_mean": torch.zeros(384, 3), "tactile_std": torch.ones(384, 3),
            "joints_mean": torch.full((16,), 0.5), "joints_std": torch.full((16,), 0.3),
            "target_mean": torch.full((16,), 0.5), "target_std": torch.full((16,), 0.3)}
    check_normalization(good, "demos.h5")
    for name, index, value in (("tactile_mean", (3, 2), 1e30), ("joints_std", (2,), float("nan")),
                               ("target_mean", (0,), 40.0)):
        stats = {k: v.clone() for k, v in good.items()}
        stats[name][index] = value
        with pytest.raises(ConfigError, match=rf"demos\.h5: normalization\.{name}\[{', '.join(map(str, index))}\]"):
            check_normalization(stats, "demos.h5")


def test_training_on_implausible_tactile_values_stops_before_the_first_epoch(tmp_path, layout):
    data = trials(layout.num_taxels)
    for t in data:
        t.tactile[:, :8, 2] *= 1e30  # what a corrupt file held; load_demos would refuse it first
    split = build_split(data, PreprocessConfig(steps=40))
    cfg = TrainConfig(model="gcn-compact", out=str(tmp_path / "run"), epochs=1, batch=16, progress=False,
                      device="cpu", model_overrides={"gcn": (4, 8), "fc": (16,)},
                      preprocess=PreprocessConfig(steps=40))
    with pytest.raises(ConfigError, match=r"normalization\.tactile_(mean|std)"):
        train(cfg, split, layout, log=lambda *a: None)
    assert not (tmp_path / "run" / "best.pt").exists()
