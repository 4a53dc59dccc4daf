"""Training in 2 DDP processes (gloo, CPU) takes the steps of one process at the same global batch."""
import pytest
import torch
from test_train import _config, _rows, trials

from learned_prior import distributed
from learned_prior.checkpoint import read_checkpoint
from learned_prior.preprocess import PreprocessConfig, build_split
from learned_prior.train import train

# Two processes sum a batch's squared errors in two parts and all-reduce the gradients; one
# process sums them in one pass. Only float32 rounding differs (~1e-7 relative per step), and
# Adam's g / sqrt(v) can grow it where a gradient is near zero. Measured on this test's data:
# weights within 2.5e-8 (absolute) after 12 steps and 3.8e-7 after 60; losses within 6e-8
# (relative). The bounds below leave a margin of 10x or more for the 18 steps run here.
WEIGHT_RTOL, WEIGHT_ATOL, LOSS_RTOL = 1e-4, 1e-6, 1e-6


@pytest.fixture(scope="module")
def samples(layout):
    """4 synthetic trials, 40 steps each: 90 training samples."""
    return build_split(trials(layout.num_taxels), PreprocessConfig(steps=40))


def _assert_same_run(a_dir, b_dir):
    a, b = read_checkpoint(a_dir / "last.pt"), read_checkpoint(b_dir / "last.pt")
    for key, value in a["state_dict"].items():
        torch.testing.assert_close(b["state_dict"][key], value, rtol=WEIGHT_RTOL, atol=WEIGHT_ATOL, msg=key)
    for row_a, row_b in zip(_rows(a_dir / "metrics.csv"), _rows(b_dir / "metrics.csv"), strict=True):
        for key in ("train_loss", "val_loss", "val_rmse_rad"):
            assert float(row_b[key]) == pytest.approx(float(row_a[key]), rel=LOSS_RTOL), key


def test_the_global_batch_is_split_by_stride_and_an_empty_share_weighs_nothing():
    batch = torch.arange(10, 15)
    assert distributed.share(batch, distributed.Group()) == (batch, None)
    mine, weight = distributed.share(batch, distributed.Group(1, 2))
    assert mine.tolist() == [11, 13] and weight == pytest.approx(2 / 5)
    mine, weight = distributed.share(batch[:1], distributed.Group(1, 2))
    assert len(mine) == 1 and weight == 0.0


def test_two_processes_match_one_and_resume(tmp_path, samples, layout):
    """90 samples in global batches of 17 (the last one 5: shares of 3 and 2), 2 epochs, then
    a resumed third: the same weights and losses as one process, checkpoints by rank 0 only."""
    quiet = dict(log=lambda *a: None)
    settings = dict(batch=17, seed=3)
    train(_config(tmp_path / "one", epochs=2, **settings), samples, layout, **quiet)
    summary = distributed.spawn(2, train, _config(tmp_path / "two", epochs=2, **settings), samples, layout, threads=1)
    assert summary["processes"] == 2 and summary["epochs_run"] == 2 and summary["train_samples"] == 90
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == ["best.pt", "last.pt", "metrics.csv"]
    assert read_checkpoint(tmp_path / "two" / "last.pt")["training"]["processes"] == 2
    _assert_same_run(tmp_path / "one", tmp_path / "two")

    train(_config(tmp_path / "one", epochs=3, resume=True, **settings), samples, layout, **quiet)
    resumed = distributed.spawn(2, train, _config(tmp_path / "two", epochs=3, resume=True, **settings), samples, layout,
                                threads=1)
    assert resumed["epochs_run"] == 1 and resumed["last_epoch"] == 3
    assert [int(r["epoch"]) for r in _rows(tmp_path / "two" / "metrics.csv")] == [1, 2, 3]
    _assert_same_run(tmp_path / "one", tmp_path / "two")


def test_an_error_in_the_processes_reaches_the_caller(tmp_path, samples, layout):
    bad = _config(tmp_path / "bad", model="no-such-model")
    with pytest.raises(KeyError, match="no-such-model"):
        distributed.spawn(2, train, bad, samples, layout, threads=1)
